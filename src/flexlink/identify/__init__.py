"""Commissioning a rig: identify the arm and motor from a recorded identification run (``flexlink
identify``). :mod:`.record` reads what the rig measured and applied, :mod:`.fit` fits the project's model to
it, :mod:`.report` says what came out (table, JSON, report with figures, a parameter file the graphs load).
The names below load on first use (PEP 562)."""

from __future__ import annotations

from flexlink._lazy import exports

_FROM = {
    "flexlink.identify.record": ("IdentifyError", "Record", "from_status", "read_record"),
    "flexlink.identify.fit": ("FREE", "Identification", "identify", "linear_system", "respond"),
}
__all__, __getattr__ = exports("flexlink.identify", _FROM)

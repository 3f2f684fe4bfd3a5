"""Observer and control laws of the robust ADRC (Fareh et al. 2019, Section 3): discrete ESO, robust ADRC,
linear ADRC baseline, computed torque, and the paper's parameter presets.

The names below load on first use (PEP 562): `from flexlink.control.presets import PRESETS` costs the
presets alone, not scipy (the ESO's), which keeps the `flexlink` command quick to start."""

from __future__ import annotations

from flexlink._lazy import exports

_FROM = {
    "flexlink.control.eso": ("ESO", "ESO_PARAMS", "continuous_eso_rhs"),
    "flexlink.control.laws": (
        "COMPUTED_TORQUE_PARAMS",
        "LADRC",
        "LADRC_PARAMS",
        "LAW_NAMES",
        "ROBUST_ADRC_PARAMS",
        "TORQUE_LIMIT",
        "ComputedTorque",
        "ControlOutput",
        "HubDynamics",
        "Law",
        "RobustADRC",
        "b_hat",
        "beta",
        "eq26_min_Ks",
        "make_law",
        "satisfies_a2",
    ),
    "flexlink.control.presets": ("DEFAULT", "PAPER", "PAPER_EXPERIMENT", "PRESETS"),
}
__all__, __getattr__ = exports("flexlink.control", _FROM)

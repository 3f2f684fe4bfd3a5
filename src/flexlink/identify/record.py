"""One identification record: what the rig measured and applied at every board sample of a run.

Read from the ``hardware_bridge/status`` topic of a recorded rig (or virtual rig) run, published every
board sample (``publish_every: 1``): for sample k its encoder count and gauge volts, and the motor voltage
applied from k on (held until the next sample, as the board's DAC holds it). A sample the bridge was too
late to read (``missed_samples`` grew) still ran on the rig with the voltage held: it is kept as a sample
without measurements, so the record is on the board's own clock and the model is integrated over it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexlink.analysis.errors import AnalysisError
from flexlink.errors import InputError

STATUS_ROLE = "hardware_bridge/status"
STATUS_TYPE = "flexlink_msgs/msg/BridgeStatus"


class IdentifyError(InputError):
    """A record that cannot be identified from, with the reason."""


@dataclass(frozen=True)
class Record:
    """Board samples 0..N-1 at period ``h``: ``volts[k]`` the motor voltage applied over [k, k+1) [V],
    ``counts[k]`` and ``gauge[k]`` the measurements at k (``measured[k]`` False where the sample was
    missed: NaN there), ``saturated`` the samples whose command was clipped."""

    name: str
    h: float
    volts: np.ndarray
    counts: np.ndarray
    gauge: np.ndarray
    measured: np.ndarray
    saturated: int

    @property
    def duration(self) -> float:
        return self.volts.size * self.h


def from_status(name: str, h: float, cols: dict[str, np.ndarray]) -> Record:
    """A Record from the status columns (``_ns``, ``encoder_counts``, ``gauge_volts``,
    ``voltage_applied``, ``saturated``, ``missed_samples``), checking that they are one per board sample."""
    ns = cols["_ns"]
    if ns.size < 2:
        raise IdentifyError(f"{name}: {ns.size} status message(s); a record needs many seconds of samples")
    spacing = float(np.median(np.diff(ns))) / 1e9
    if not 0.5 * h <= spacing <= 1.5 * h:
        raise IdentifyError(
            f"{name}: the status comes every {1e3 * spacing:.3g} ms, the board period h is {1e3 * h:g} ms: "
            f"record a run at publish_every 1 (every board sample), or give the board's h=")
    missed = cols["missed_samples"].astype(np.int64)
    index = np.arange(ns.size) + (missed - missed[0])  # board sample of each status
    if np.any(np.diff(index) < 1):
        raise IdentifyError(f"{name}: missed_samples decreases: not one bridge's run")
    n = int(index[-1]) + 1
    measured = np.zeros(n, bool)
    measured[index] = True
    counts, gauge = np.full(n, np.nan), np.full(n, np.nan)
    counts[index] = cols["encoder_counts"]
    gauge[index] = cols["gauge_volts"]
    applied = cols["voltage_applied"].astype(float)
    if not np.all(np.isfinite(applied)):
        raise IdentifyError(f"{name}: non-finite voltage_applied in the status")
    # a missed sample ran with the voltage of the last one read (the board holds its output)
    volts = applied[np.searchsorted(index, np.arange(n), side="right") - 1]
    return Record(name, h, volts, counts, gauge, measured, int(np.count_nonzero(cols["saturated"])))


def read_record(bag: Path | str, h: float, namespace: str | None = None) -> Record:
    """The Record of a recorded rig run (see the module docstring)."""
    from flexlink.analysis.load import load_topic

    if not (math.isfinite(h) and h > 0):
        raise IdentifyError(f"h: the board period must be a positive number of seconds, got {h!r}")
    try:
        cols, topic = load_topic(bag, STATUS_ROLE, STATUS_TYPE, namespace)
    except AnalysisError as exc:
        raise IdentifyError(
            f"{exc}. Identification needs a rig's recording: {STATUS_ROLE} with the encoder counts, gauge "
            f"volts and applied voltage of every board sample (a simulated plant's bag has none)") from None
    return from_status(f"{bag}", h, cols)

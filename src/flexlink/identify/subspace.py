"""An independent cross-check of a fit: the link's modes from a subspace identification of the same record.

N4SID (Van Overschee and De Moor 1994; the ``nfoursid`` package, pinned, imported here only) fits a
black-box state-space model from the applied voltage to the gauge, knowing nothing of the arm: its
oscillatory pole pairs are the link's modes as the record shows them (the hub free on its motor, whose
back-EMF damps the first one heavily, zeta 0.45 on a FLEXGAGE: the linearised rig's modes, not the
clamped ones). The grey-box fit's model has the same poles if both
describe the record; the report lays the two side by side.

The record is low-pass filtered and decimated by :data:`DECIMATE` first, input and output alike (a common
linear filter leaves the input-output relation of a linear system as it is), so that the modes do not
crowd at z = 1. The voltage is computed by the loop from past measurements (closed loop), which biases a
subspace fit with the noise fed back; with the gauge's noise a thousandth of its signal the bias is small,
which is why this is a cross-check and not the estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexlink.identify.record import Record

DECIMATE = 5
ORDER = 5  # hub speed (through the motor's damping) and two modes, as the gauge sees them
BLOCK_ROWS = 20


@dataclass(frozen=True)
class Mode:
    """An oscillatory pole pair: natural frequency [Hz] and damping ratio."""

    frequency: float
    zeta: float


def modes_of(A: NDArray, h: float, zeta_max: float = 0.9) -> list[Mode]:
    """The pole pairs of the discrete A (sampled every h s) damped below ``zeta_max``, by frequency."""
    out = []
    for z in np.linalg.eigvals(A):
        if z.imag <= 0 or abs(z) <= 0:
            continue
        s = np.log(z) / h
        wn = abs(s)
        zeta = -s.real / wn
        if zeta < zeta_max:
            out.append(Mode(float(wn / (2 * math.pi)), float(zeta)))
    return sorted(out, key=lambda m: m.frequency)


def subspace_modes(record: Record) -> list[Mode]:
    """The modes of an N4SID model (voltage -> gauge) of ``record``."""
    import pandas as pd
    import scipy.signal
    from nfoursid.nfoursid import NFourSID

    gauge = record.gauge.copy()
    missing = ~record.measured
    if missing.any():  # a missed sample: the neighbours' mean (a handful in a run)
        k = np.arange(gauge.size)
        gauge[missing] = np.interp(k[missing], k[~missing], gauge[~missing])
    u = scipy.signal.decimate(record.volts - record.volts.mean(), DECIMATE, ftype="fir", zero_phase=True)
    y = scipy.signal.decimate(gauge - gauge.mean(), DECIMATE, ftype="fir", zero_phase=True)
    frame = pd.DataFrame({"u": u, "y": y})
    fit = NFourSID(frame, output_columns=["y"], input_columns=["u"], num_block_rows=BLOCK_ROWS)
    fit.subspace_identification()
    model, _ = fit.system_identification(rank=ORDER)
    return modes_of(model.a, record.h * DECIMATE)

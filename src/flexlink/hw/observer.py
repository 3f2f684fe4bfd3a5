"""Modal observer: q_r, q_f1, q_f2 and their rates from the encoder and the root strain gauge.

A steady-state Kalman filter on the assumed-modes model linearised at rest (q_f = 0, dq = 0; the terms
dropped are products of deflections and rates, small at FLEXGAGE speeds), with the motor in it:

    M0 ddq + D dq + K q = e1 (C1 V - (C2 + Beq) dq_r) + e1 w,    x = [q, dq]

(M0 = M(q_f = 0) of eq. (1), K = diag(0, K_ff), D = diag(0, D_ff)), input the motor voltage V held over the
period, process noise w a white hub-torque disturbance of intensity ``torque_std``^2 h (friction, cogging,
model error) plus ``modal_std``^2 h on each mode's acceleration. Measurements: y = [theta, d_g] with
d_g = c . q_f the gauge's equivalent tip deflection (flexlink.hw.rig), noise variances step^2 / 12 for
the encoder quantisation and ``gauge_std``^2. One gauge sees one combination of the modes; the pair
(A, C) is observable because the modes are coupled to the hub through M0 (checked at construction).

Discretisation: exact zero-order hold (matrix exponential) and Van Loan's method for the process noise;
the filter is flexlink.model.kalman.SteadyKalman (current-estimator gain, spans over skipped samples).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flexlink.errors import ControlError, ParameterError
from flexlink.hw.rig import Conversions, gauge_row
from flexlink.model.arm import ArmModel, zoh
from flexlink.model.kalman import SteadyKalman, arm_process_noise
from flexlink.params import ParamSpec

OBSERVER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "torque_std",
        0.005,
        "observer: hub-torque disturbance the filter expects (larger: faster, noisier)",
        "N m",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "modal_std",
        0.2,
        "observer: modal-acceleration uncertainty (model error in the modes)",
        "m/s^2",
        low=0.0,
    ),
    ParamSpec(
        "gauge_std", 2e-3, "observer: strain-gauge noise, as volts at the ADC", "V", low=0.0, low_open=True
    ),
)


class ModalObserver(SteadyKalman):
    """``update(theta, d_g, volts)``: the estimate [q, dq] at this sample, ``volts`` the motor voltage
    held over the period that ended at it."""

    def __init__(
        self,
        model: ArmModel,
        conv: Conversions,
        h: float = 1e-3,
        Beq: float = 0.004,
        torque_std: float = 0.005,
        modal_std: float = 0.2,
        gauge_std: float = 2e-3,
    ) -> None:
        if not (math.isfinite(h) and h > 0):
            raise ParameterError(f"h: must be a positive number of seconds, got {h!r}")
        n = model.n
        A, G = model.linear_at_rest(hub_damping=conv.C2 + Beq)  # the motor's back-EMF acts as damping
        Ad, Bd = zoh(A, G[:, 0] * conv.C1, h)
        C = np.zeros((2, 2 * n))
        C[0, 0] = 1.0
        C[1, 1:n] = gauge_row(model)
        step = 2.0 * math.pi / conv.counts_per_rev
        R = np.diag([step**2 / 12.0, (gauge_std * abs(conv.gauge_m_per_volt)) ** 2])
        Qd = arm_process_noise(model, A, G, h, torque_std, modal_std)
        super().__init__(Ad, Bd, C, Qd, R, "modal observer (encoder and gauge)")
        self.n = n
        self._started = False

    def update(self, theta: float, d_g: float, volts: float, periods: int = 1) -> NDArray[np.float64]:
        """``periods`` > 1 when the reader was late and the board skipped samples: the prediction then
        spans them all with ``volts`` held (SteadyKalman.correct)."""
        if not (math.isfinite(theta) and math.isfinite(d_g) and math.isfinite(volts)):
            raise ControlError(f"modal observer: non-finite input theta={theta!r}, d_g={d_g!r}, V={volts!r}")
        if not self._started:  # at rest at start: the first sample sets the position estimate
            self.x[0], self._started = theta, True
            return self.x.copy()
        return self.correct(np.array([theta, d_g]), volts, periods)

    @property
    def q(self) -> NDArray[np.float64]:
        return self.x[: self.n]

    @property
    def dq(self) -> NDArray[np.float64]:
        return self.x[self.n :]

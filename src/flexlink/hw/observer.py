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
the gain is the current-estimator gain L = P C^T (C P C^T + R)^-1 of the discrete algebraic Riccati
equation's a-priori covariance P, so the estimate at t_k uses y_k (no extra period of delay).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm, solve_discrete_are

from flexlink.errors import ControlError, ModelError, ParameterError
from flexlink.hw.rig import Conversions, gauge_row
from flexlink.model.arm import ArmModel, zoh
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


class ModalObserver:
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
        self.Ad, self.Bd = zoh(A, G[:, 0] * conv.C1, h)
        # Van Loan: expm([[-A, Qc], [0, A^T]] h) gives Qd = F22^T F12
        W = np.diag([torque_std**2] + [modal_std**2] * (n - 1))
        W_force = W.copy()
        M0 = model.mass_matrix(np.zeros(n))
        W_force[1:, 1:] = M0[1:, 1:] @ W[1:, 1:] @ M0[1:, 1:]  # modal accelerations as forces
        Qc = G @ W_force @ G.T
        vl = expm(np.block([[-A, Qc], [np.zeros_like(A), A.T]]) * h)
        Qd = vl[2 * n :, 2 * n :].T @ vl[: 2 * n, 2 * n :]
        Qd = 0.5 * (Qd + Qd.T)
        self.C = np.zeros((2, 2 * n))
        self.C[0, 0] = 1.0
        self.C[1, 1:n] = gauge_row(model)
        step = 2.0 * math.pi / conv.counts_per_rev
        R = np.diag([step**2 / 12.0, (gauge_std * abs(conv.gauge_m_per_volt)) ** 2])
        obs = np.vstack([self.C @ np.linalg.matrix_power(self.Ad, i) for i in range(2 * n)])
        if np.linalg.matrix_rank(obs) < 2 * n:
            raise ModelError("modal observer: the model is not observable from the encoder and the gauge")
        P = solve_discrete_are(self.Ad.T, self.C.T, Qd, R)
        self.Qd, self.R, self.P = Qd, R, P  # process noise, measurement noise, steady a-priori covariance
        self.L = self._gain(P, R)
        self.n = n
        self.x = np.zeros(2 * n)
        self._started = False
        # m-period spans after skipped samples: (Ad^m, sum_{i<m} Ad^i Bd, a-priori covariance, gain)
        self._spans = {1: (self.Ad, self.Bd, P, self.L)}

    def update(self, theta: float, d_g: float, volts: float, periods: int = 1) -> NDArray[np.float64]:
        """``periods`` > 1 when the reader was late and the board skipped samples: the prediction then
        spans them all with ``volts`` held, and the correction uses the Kalman gain of that m-period
        prediction from the steady state (the 1-period gain after a gap of tens of periods made the
        filter diverge)."""
        if not (math.isfinite(theta) and math.isfinite(d_g) and math.isfinite(volts)):
            raise ControlError(f"modal observer: non-finite input theta={theta!r}, d_g={d_g!r}, V={volts!r}")
        if isinstance(periods, bool) or not isinstance(periods, int) or periods < 1:
            raise ControlError(f"modal observer: periods must be an integer >= 1, got {periods!r}")
        y = np.array([theta, d_g])
        if not self._started:  # at rest at start: the first sample sets the position estimate
            self.x[0], self._started = theta, True
            return self.x.copy()
        Ad, Bd, _, L = self._span(periods)
        pred = Ad @ self.x + Bd * volts
        self.x = pred + L @ (y - self.C @ pred)
        return self.x.copy()

    def _gain(self, P: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.float64]:
        return P @ self.C.T @ np.linalg.inv(self.C @ P @ self.C.T + R)

    def _span(self, periods: int) -> tuple[NDArray[np.float64], ...]:
        """(Ad^m, sum_{i<m} Ad^i Bd, P_m, L_m) over m periods, cached: P_1 is the steady a-priori
        covariance, P_m+1 = Ad P_m Ad^T + Qd, L_m its Kalman gain."""
        m = max(k for k in self._spans if k <= periods)
        Ad, Bd, P, _ = self._spans[m]
        while m < periods:
            m += 1
            Ad, Bd = self.Ad @ Ad, self.Ad @ Bd + self.Bd
            P = self.Ad @ P @ self.Ad.T + self.Qd
            self._spans[m] = (Ad, Bd, P, self._gain(P, self.R))
        return self._spans[m]

    @property
    def q(self) -> NDArray[np.float64]:
        return self.x[: self.n]

    @property
    def dq(self) -> NDArray[np.float64]:
        return self.x[self.n :]

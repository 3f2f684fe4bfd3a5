"""Steady-state Kalman filters on the arm linearised at rest: the shared machinery of the bridge's modal
observer (encoder and strain gauge, flexlink.hw.observer) and computed torque's state observer (hub angle
alone, flexlink.control.state_observer).

The model is x_k+1 = Ad x_k + Bd u_k + w_k, y_k = C x_k + v_k with w, v white of covariances Qd, R; the gain
is the current-estimator gain L = P C^T (C P C^T + R)^-1 of the discrete algebraic Riccati equation's
a-priori covariance P, so the estimate at t_k uses y_k (no extra period of delay).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import expm, solve_discrete_are

from flexlink.errors import ControlError, ModelError
from flexlink.model.arm import ArmModel

Array = NDArray[np.float64]


def arm_process_noise(model: ArmModel, A: Array, G: Array, h: float, torque_std: float,
                      modal_std: float) -> Array:
    """Qd of a white hub-torque disturbance of intensity ``torque_std``^2 [N^2 m^2 s] and a white
    acceleration of each mode of intensity ``modal_std``^2, for dx/dt = A x + G f at rest (x = [q, dq]).

    The modal accelerations become forces through the modal block of M0 = M(q_f = 0); Van Loan's method
    discretises the intensity: expm([[-A, Qc], [0, A^T]] h) gives Qd = F22^T F12 (symmetrised)."""
    n = model.n
    W = np.diag([torque_std**2] + [modal_std**2] * (n - 1))
    M0 = model.mass_matrix(np.zeros(n))
    W[1:, 1:] = M0[1:, 1:] @ W[1:, 1:] @ M0[1:, 1:]
    Qc = G @ W @ G.T
    vl = expm(np.block([[-A, Qc], [np.zeros_like(A), A.T]]) * h)
    Qd = vl[2 * n :, 2 * n :].T @ vl[: 2 * n, 2 * n :]
    return 0.5 * (Qd + Qd.T)


class SteadyKalman:
    """Current-estimator Kalman filter in steady state, with the gains of m-period spans after skipped
    samples. ``correct(y, u, periods)`` returns the estimate at this sample, ``u`` held over the span."""

    def __init__(self, Ad: Array, Bd: Array, C: Array, Qd: Array, R: Array, what: str) -> None:
        nx = len(Ad)
        obs = np.vstack([C @ np.linalg.matrix_power(Ad, i) for i in range(nx)])
        if np.linalg.matrix_rank(obs) < nx:
            raise ModelError(f"{what}: the model is not observable from its measurements")
        self.Ad, self.Bd, self.C, self.Qd, self.R = Ad, Bd, C, Qd, R
        self.what = what
        self.P = solve_discrete_are(Ad.T, C.T, Qd, R)  # steady a-priori covariance
        self.L = self._gain(self.P)
        self.x = np.zeros(nx)
        # m-period spans: (Ad^m, sum_{i<m} Ad^i Bd, a-priori covariance, gain)
        self._spans = {1: (Ad, Bd, self.P, self.L)}

    def correct(self, y: Array, u: float, periods: int = 1) -> Array:
        """Predict over ``periods`` periods with ``u`` held, correct with ``y``; the new estimate (a copy).

        After skipped samples (periods > 1) the correction uses the Kalman gain of that m-period
        prediction from the steady state: the 1-period gain after a gap of tens of periods diverged."""
        if isinstance(periods, bool) or not isinstance(periods, int) or periods < 1:
            raise ControlError(f"{self.what}: periods must be an integer >= 1, got {periods!r}")
        Ad, Bd, _, L = self._span(periods)
        pred = Ad @ self.x + Bd * u
        self.x = pred + L @ (y - self.C @ pred)
        return self.x.copy()

    def estimator_map(self) -> tuple[Array, Array, Array]:
        """(Ao, Ly, Bu) with x_k = Ao x_k-1 + Ly y_k + Bu u_k-1 over one period (the stability certificate's
        view of the filter): Ao = (I - L C) Ad, Ly = L, Bu = (I - L C) Bd."""
        correct = np.eye(len(self.Ad)) - self.L @ self.C
        return correct @ self.Ad, self.L, correct @ self.Bd

    def _gain(self, P: Array) -> Array:
        return P @ self.C.T @ np.linalg.inv(self.C @ P @ self.C.T + self.R)

    def _span(self, periods: int) -> tuple[Array, ...]:
        """(Ad^m, sum_{i<m} Ad^i Bd, P_m, L_m) over m periods, cached: P_1 is the steady a-priori
        covariance, P_m+1 = Ad P_m Ad^T + Qd, L_m its Kalman gain."""
        if len(self._spans) > 64:  # gaps of many lengths: keep the cache bounded
            self._spans = {1: self._spans[1]}
        m = max(k for k in self._spans if k <= periods)
        Ad, Bd, P, _ = self._spans[m]
        while m < periods:
            m += 1
            Ad, Bd = self.Ad @ Ad, self.Ad @ Bd + self.Bd
            P = self.Ad @ P @ self.Ad.T + self.Qd
            self._spans[m] = (Ad, Bd, P, self._gain(P))
        return self._spans[m]

"""Computed torque's own state estimate: q = [q_r, q_f], dq from the measured hub angle alone.

Computed torque (eq. 28) needs q_f and every rate; the paper feeds it the true state, which a rig does not
measure. Every law must act on what the rig measures (issue 9), so computed torque runs on this estimate:
a steady-state Kalman filter (flexlink.model.kalman.SteadyKalman) on the arm linearised at rest, input the
commanded hub torque held over the period, measurement the hub angle with the noise of the SRV02 encoder's
quantisation (step^2/12, 4096 counts per revolution) plus ``angle_std``^2; process noise a white hub torque of
``torque_std`` and a white modal acceleration of ``modal_std`` (model error, payload changes). The modes are
observable from the hub angle because the link is coupled to the hub through M0 (checked at construction).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flexlink.errors import ControlError, ParameterError
from flexlink.model.arm import ArmModel, zoh
from flexlink.model.kalman import SteadyKalman, arm_process_noise

SRV02_COUNTS = 4096  # encoder counts per revolution (quadrature, SRV02)
# white-noise intensities (per-sample std = value / sqrt(h)), chosen on the 4096-count encoder: computed
# torque's default move then tracks with RMSE 1.2 mrad and a torque change of 0.018 N m RMS per sample;
# 5x faster (0.05, 0.5) gives 0.81 mrad but 0.155 N m, the filter following the quantisation
TORQUE_STD = 0.01  # N m sqrt(s): hub-torque disturbance expected (friction, model error)
MODAL_STD = 0.05  # m/s^2 sqrt(s): modal-acceleration uncertainty
ANGLE_STD = 0.0  # rad: measurement noise beyond the quantisation


class StateObserver(SteadyKalman):
    """``update(q_r, tau)``: the estimate (q, dq) at this sample from the measured hub angle ``q_r`` [rad]
    and the torque ``tau`` [N m] applied over the period that ended at it."""

    def __init__(self, model: ArmModel, h: float = 1e-3, torque_std: float = TORQUE_STD,
                 modal_std: float = MODAL_STD, angle_std: float = ANGLE_STD,
                 counts: int = SRV02_COUNTS) -> None:
        if not (math.isfinite(h) and h > 0):
            raise ParameterError(f"h: must be a positive number of seconds, got {h!r}")
        n = model.n
        A, G = model.linear_at_rest()
        Ad, Bd = zoh(A, G[:, 0], h)
        C = np.zeros((1, 2 * n))
        C[0, 0] = 1.0
        step = 2.0 * math.pi / counts
        R = np.array([[step**2 / 12.0 + angle_std**2]])
        Qd = arm_process_noise(model, A, G, h, torque_std, modal_std)
        super().__init__(Ad, Bd, C, Qd, R, "state observer (hub angle)")
        self.n = n
        self._settings = (h, torque_std, modal_std, angle_std, counts)
        self._started = False

    def for_model(self, model: ArmModel) -> StateObserver:
        """The same observer on ``model`` (a payload change), continuing from the current estimate."""
        new = StateObserver(model, *self._settings)
        new.x[:], new._started = self.x, self._started
        return new

    def update(self, q_r: float, tau: float, periods: int = 1) -> tuple[NDArray[np.float64],
                                                                          NDArray[np.float64]]:
        """(q, dq) at this sample; ``periods`` > 1 after skipped samples. The first call sets q_r (the arm
        starts at rest). Non-finite inputs raise ControlError and change nothing."""
        if not (math.isfinite(q_r) and math.isfinite(tau)):
            raise ControlError(f"state observer: non-finite input q_r={q_r!r}, tau={tau!r}")
        if not self._started:
            self.x[0], self._started = q_r, True
        else:
            self.correct(np.array([q_r]), tau, periods)
        return self.x[: self.n].copy(), self.x[self.n :].copy()

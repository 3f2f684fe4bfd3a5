"""The simulated plant: arm state, zero-order-hold torque input, sub-stepped integration, payload changes.

Shared by the batch closed loop (:mod:`flexlink.sim`) and the ``plant`` node, so offline and online runs
integrate identically.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from flexlink.errors import ModelError, ParameterError
from flexlink.model.arm import ArmModel, ArmParameters

#: Largest omega * dt per RK4 sub-step. Classical RK4 loses energy like (omega dt)^6 / 72 per step; at 0.05
#: that is 2e-10, so a 10 s run at 1 kHz drifts by well under 1e-6 (tests/unit/test_model.py).
MAX_OMEGA_DT = 0.05


def default_substeps(model: ArmModel, h: float) -> int:
    """Sub-steps per control period h [s] that keep omega_max * dt <= MAX_OMEGA_DT."""
    return max(1, math.ceil(float(np.max(model.omega_free)) * h / MAX_OMEGA_DT))


class Plant:
    """Hub + flexible link integrated over control periods of ``h`` seconds with the torque held; with
    ``hub_damping`` the hub torque is the held one minus hub_damping dq_r, integrated with the arm."""

    def __init__(
        self,
        params: ArmParameters,
        h: float = 1e-3,
        substeps: int | None = None,
        x0: NDArray[np.float64] | None = None,
        hub_damping: float = 0.0,
    ) -> None:
        if not (math.isfinite(h) and h > 0):
            raise ParameterError(f"h: the control period must be a positive number of seconds, got {h!r}")
        if not (math.isfinite(hub_damping) and hub_damping >= 0):
            raise ParameterError(f"hub_damping: must be >= 0 N m s/rad, got {hub_damping!r}")
        self._basis = params
        self.h = h
        self.hub_damping = float(hub_damping)
        self._use(ArmModel(params), substeps)
        self.x = np.zeros(2 * self.model.n) if x0 is None else np.array(x0, dtype=float)
        self.t = 0.0
        self.steps = 0
        self.rejected_torques = 0
        self.hub_acceleration = 0.0  # ddq_r at the start of the last period [rad/s^2]

    @property
    def q(self) -> NDArray[np.float64]:
        return self.x[: self.model.n]

    @property
    def dq(self) -> NDArray[np.float64]:
        return self.x[self.model.n :]

    def advance(self, tau: float, disturbance: float = 0.0) -> bool:
        """Integrate one period with hub torque ``tau + disturbance`` [N m] held.

        A non-finite ``tau`` is never integrated: zero torque is applied instead, the event is counted in
        ``rejected_torques`` and False is returned.
        """
        ok = math.isfinite(tau)
        if not ok:
            self.rejected_torques += 1
            tau = 0.0
        ddq_r = self._stepper(self.x, tau + disturbance)  # x in place, unchanged if it would be NaN
        if ddq_r != ddq_r:
            raise ModelError(
                f"plant state became non-finite at t = {self.t:g} s (tau = {tau!r}, "
                f"disturbance = {disturbance!r}); the deflection left the model's range"
            )
        self.hub_acceleration = ddq_r
        self.steps += 1
        self.t = self.steps * self.h
        return ok

    def set_payload(self, **payload: float) -> None:
        """Change Mc, Ic and/or rc now; the state carries over (same mode basis, see ArmModel)."""
        unknown = set(payload) - {"Mc", "Ic", "rc"}
        if unknown:
            raise ParameterError(
                f"set_payload: only Mc, Ic and rc can change at run time, not {sorted(unknown)}"
            )
        self._use(ArmModel(self.model.params.replace(**payload), basis=self._basis), self.substeps)

    def _use(self, model: ArmModel, substeps: int | None) -> None:
        self.model = model
        self.substeps = substeps or default_substeps(model, self.h)
        self._stepper = model.stepper(self.h, self.substeps, self.hub_damping)

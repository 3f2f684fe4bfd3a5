"""The arm as drawn by the live view and the report's scene: hub, bent beam, payload and the desired angle.

The beam's shape at a state (q_r, q_f) is the assumed-modes field of the model (paper eq. 3-4): a point at
distance x from the hub along the undeformed link is deflected sideways by

    w(x, t) = sum_i phi_i(x) q_fi(t),

with the tip-normalised clamped-mass shape functions of flexlink.model.beam (phi_i(L) = 1, so q_fi is the
tip deflection of mode i [m]). The link frame turns with the hub by q_r about z, so in the world frame

    p(x) = (x cos q_r - m w(x) sin q_r,  x sin q_r + m w(x) cos q_r,  0),

where m is a drawing magnification of the deflection (1 = true scale; the FLEXGAGE's deflections are a few
millimetres on a 1 m link). The payload's centre sits rc beyond the tip along the beam's tangent there,
w'(L). The desired hub angle q_d is drawn as a ghost: the undeformed link at q_d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from flexlink.model.arm import ArmModel, ArmParameters

BEAM_POINTS = 41  # points along the drawn beam: the second mode's shape is smooth at this spacing


@dataclass(frozen=True)
class ArmScene:
    """Geometry of one arm: the shape functions sampled at ``x`` once, so a frame costs one product."""

    L: float
    rc: float
    x: NDArray[np.float64]  # (P,) stations along the link [m]
    phi: NDArray[np.float64]  # (n_modes, P) shape functions at x
    dphi_L: NDArray[np.float64]  # (n_modes,) slopes at the tip [1/m]

    @classmethod
    def of(cls, params: ArmParameters, points: int = BEAM_POINTS) -> ArmScene:
        shapes = ArmModel(params).shapes
        x = np.linspace(0.0, params.L, points)
        return cls(params.L, params.rc, x, shapes(x), shapes(np.array([params.L]), 1)[:, 0])

    @property
    def modes(self) -> int:
        return self.phi.shape[0]

    def beam(self, q_r: float, q_f: NDArray[np.float64], magnification: float = 1.0) -> NDArray[np.float64]:
        """(P, 3) world points of the beam's centre line at hub angle q_r [rad], modal coordinates q_f [m]."""
        w = magnification * (np.asarray(q_f, dtype=float) @ self.phi)
        c, s = math.cos(q_r), math.sin(q_r)
        return np.column_stack((self.x * c - w * s, self.x * s + w * c, np.zeros_like(self.x)))

    def payload(
        self, q_r: float, q_f: NDArray[np.float64], magnification: float = 1.0
    ) -> NDArray[np.float64]:
        """(3,) world position of the payload's centre: rc beyond the drawn tip along its tangent."""
        tip = self.beam(q_r, q_f, magnification)[-1]
        slope = magnification * float(np.asarray(q_f, dtype=float) @ self.dphi_L)
        heading = q_r + math.atan(slope)
        return tip + self.rc * np.array([math.cos(heading), math.sin(heading), 0.0])

    def ghost(self, q_d: float) -> NDArray[np.float64]:
        """(2, 3) ends of the undeformed link at the desired hub angle q_d [rad]."""
        return np.array([[0.0, 0.0, 0.0], [self.L * math.cos(q_d), self.L * math.sin(q_d), 0.0]])

"""The sampled loop's stationary response to the hub encoder's quantisation, linearised at rest (the
stability certificate's encoder figures, :func:`flexlink.control.stability.certify`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

if TYPE_CHECKING:
    from flexlink.control.stability import Loop


@dataclass(frozen=True)
class EncoderNoise:
    """The loop's stationary response to the encoder (:func:`encoder_noise`): RMS of the commanded torque
    [N m], of its change per sample [N m] and of the hub angle [rad], for ``counts`` per revolution."""

    counts: int
    torque_rms: float
    torque_change_rms: float
    hub_rms: float


def encoder_noise(loop: Loop, delay: int, counts: int, g: float | None = None) -> EncoderNoise:
    """The stable loop's response to white noise v_k of variance step^2/12 (step = 2 pi/counts) added to the
    measured hub angle: the quantisation error of a hub that crosses counts between samples (at rest it is
    constant, and slow motion makes it a sawtooth: there the figures bound the noise from above).

    With S_k+1 = A S_k + E v_k (:meth:`Loop.matrix`; v_k enters z_k through Ly, hence c_k through Kz.Ly and,
    without delay, x_k+1 through Bd), the stationary covariance solves Sigma = A Sigma A^T + var E E^T, and
    c_k = a.S_k + E_c v_k (a: the row of c_k), c_k - c_k-1 = (a - e_c).S_k + E_c v_k, q_r,k = S_k[0]."""
    nx, nz = 2 * loop.n, len(loop.observer[0])
    A = loop.matrix(delay, 1.0, g)
    ly = loop.measured()[:, 0]  # the noise is on the measured hub angle
    kz, _ = loop.law.gains(g)
    E = np.zeros(len(A))
    E[nx : nx + nz] = ly
    E[nx + nz] = float(kz @ ly)
    if delay == 0:  # the command acts at once: the noise reaches the plant in the same sample
        E[:nx] = loop.Bd * E[nx + nz]
    var = (2.0 * math.pi / counts) ** 2 / 12.0
    sigma = scipy.linalg.solve_discrete_lyapunov(A, var * np.outer(E, E))
    row = A[nx + nz]
    change = row - np.eye(len(A))[nx + nz]
    direct = E[nx + nz] ** 2 * var
    return EncoderNoise(
        counts=counts,
        torque_rms=math.sqrt(float(row @ sigma @ row) + direct),
        torque_change_rms=math.sqrt(float(change @ sigma @ change) + direct),
        hub_rms=math.sqrt(float(sigma[0, 0])),
    )

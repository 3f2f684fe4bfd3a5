"""Clamped Euler-Bernoulli beam with a tip payload: frequency equation, shape functions, modal integrals.

The link is clamped to the hub at x = 0 and carries a payload (mass Mc, inertia Ic about its centre,
centre a distance rc beyond the tip, on the beam axis) at x = L. Its assumed modes are the clamped-mass
eigenfunctions (paper eq. 4)

    phi(x) = A (cos(lam x/L) - cosh(lam x/L)) + B (sin(lam x/L) - sinh(lam x/L)),

which satisfy phi(0) = phi'(0) = 0 for any A, B. The roots lam come from the two tip boundary
conditions, derived here from Hamilton's principle because the printed eq. (5) fails the basic check
(with all mu = 0 it does not reduce to 1 + cos(lam) cosh(lam) = 0):

    shear:   EI phi'''(L) = -omega^2 Mc (phi(L) + rc phi'(L))
    moment:  EI phi''(L)  =  omega^2 (Mc rc phi(L) + (Ic + Mc rc^2) phi'(L))

With omega^2 = EI lam^4 / (rho L^4) and xi = x/L these become, in the paper's mass ratios
mu1 = Ic/(rho L^3), mu2 = Mc/(rho L), mu4 = Mc rc/(rho L^2), mu5 = Mc rc^2/(rho L^3),

    phi'''(1) + lam^4 (mu2 phi(1) + mu4 phi'(1)) = 0
    phi''(1)  - lam^4 (mu4 phi(1) + (mu1 + mu5) phi'(1)) = 0          (derivatives in xi)

a 2x2 homogeneous system in (A, B) whose determinant is the frequency equation
(:func:`frequency_determinant`).
For mu = 0 it is -2 (1 + cos lam cosh lam); for mu2 = mu only it is
-2 [1 + cos lam cosh lam - mu lam (sin lam cosh lam - cos lam sinh lam)], the textbook tip-mass equation.

Normalisation: every shape function has unit tip deflection, phi_i(L) = 1, so q_fi is the tip deflection
[m] contributed by mode i. Because the eigenfunctions include the payload in their boundary conditions, they
are orthogonal with respect to the full mass operator (beam + payload) and the bending stiffness.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from flexlink.errors import ModelError

#: Gauss-Legendre nodes used for every modal integral; the integrands are entire functions whose
#: polynomial approximation converges geometrically, so 96 nodes reach machine precision for lam < 30.
QUADRATURE_NODES = 96
_SCAN_STEP = 0.01


@dataclass(frozen=True)
class MassRatios:
    """The paper's dimensionless payload ratios (eq. 5): mu1 = Ic/(rho L^3), mu2 = Mc/(rho L),
    mu4 = Mc rc/(rho L^2), mu5 = Mc rc^2/(rho L^3)."""

    mu1: float = 0.0
    mu2: float = 0.0
    mu4: float = 0.0
    mu5: float = 0.0

    @classmethod
    def of(cls, L: float, rho: float, Mc: float, Ic: float, rc: float) -> MassRatios:
        return cls(Ic / (rho * L**3), Mc / (rho * L), Mc * rc / (rho * L**2), Mc * rc**2 / (rho * L**3))


def _boundary_matrix(lam: float, mu: MassRatios) -> NDArray[np.float64]:
    """Rows: shear and moment conditions at the tip (divided by lam^3, lam^2 and by cosh lam to keep
    entries O(1)); columns: coefficients A, B of the shape function."""
    c, s = np.cos(lam), np.sin(lam)
    ch, sh = np.cosh(lam), np.sinh(lam)
    m15 = mu.mu1 + mu.mu5
    a11 = (s - sh) + lam * mu.mu2 * (c - ch) - lam**2 * mu.mu4 * (s + sh)
    a12 = -(c + ch) + lam * mu.mu2 * (s - sh) + lam**2 * mu.mu4 * (c - ch)
    a21 = -(c + ch) - lam**2 * mu.mu4 * (c - ch) + lam**3 * m15 * (s + sh)
    a22 = -(s + sh) - lam**2 * mu.mu4 * (s - sh) - lam**3 * m15 * (c - ch)
    return np.array([[a11, a12], [a21, a22]]) / ch


def frequency_determinant(lam: float, mu: MassRatios) -> float:
    """Frequency equation det(A(lam)) / cosh(lam)^2; its zeros are the clamped-mass eigenvalues lam = beta L.

    Corrected eq. (5); see the module docstring for the derivation.
    """
    a = _boundary_matrix(lam, mu)
    return float(a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0])


def eigenvalues(n: int, mu: MassRatios) -> NDArray[np.float64]:
    """First ``n`` positive roots lam_i of the frequency equation, ascending.

    Roots are bracketed by a sign scan in steps of 0.01 (consecutive roots are about pi apart) and refined
    with Brent's method to machine precision.
    """
    if n < 1:
        raise ModelError(f"modes: need at least one mode, got {n}")
    roots: list[float] = []
    lo = _SCAN_STEP
    f_lo = frequency_determinant(lo, mu)
    while len(roots) < n:
        hi = lo + _SCAN_STEP
        f_hi = frequency_determinant(hi, mu)
        if f_lo == 0.0:
            roots.append(lo)
        elif f_lo * f_hi < 0.0:
            roots.append(brentq(frequency_determinant, lo, hi, args=(mu,), xtol=1e-15, rtol=1e-15))
        lo, f_lo = hi, f_hi
        if lo > 50.0 + 4.0 * n:
            raise ModelError(f"frequency equation: found only {len(roots)} of {n} roots below lam = {lo:.0f}")
    return np.array(roots)


@dataclass(frozen=True)
class ShapeFunctions:
    """Tip-normalised clamped-mass mode shapes phi_i(x) on [0, L] (eq. 4), with x-derivatives."""

    L: float
    lam: NDArray[np.float64]
    A: NDArray[np.float64]
    B: NDArray[np.float64]

    @classmethod
    def build(cls, L: float, lam: NDArray[np.float64], mu: MassRatios) -> ShapeFunctions:
        A = np.empty_like(lam)
        B = np.empty_like(lam)
        for i, li in enumerate(lam):
            a = _boundary_matrix(float(li), mu)
            row = a[int(np.argmax(np.abs(a).sum(axis=1)))]
            ai, bi = row[1], -row[0]  # null vector of the better-conditioned row
            tip = ai * (np.cos(li) - np.cosh(li)) + bi * (np.sin(li) - np.sinh(li))
            A[i], B[i] = ai / tip, bi / tip
        return cls(L, lam, A, B)

    def __call__(self, x: NDArray[np.float64], derivative: int = 0) -> NDArray[np.float64]:
        """phi^(derivative)(x), shape (n_modes, len(x)); derivative in 0..3, with respect to x [m]."""
        z = np.outer(self.lam, np.atleast_1d(x)) / self.L
        c, s, ch, sh = np.cos(z), np.sin(z), np.cosh(z), np.sinh(z)
        # d/dz of (cos - cosh, sin - sinh) cycles through these pairs
        pairs = [(c - ch, s - sh), (-s - sh, c - ch), (-c - ch, -s - sh), (s - sh, -c - ch)]
        p, r = pairs[derivative]
        scale = (self.lam / self.L) ** derivative
        return (scale * self.A)[:, None] * p + (scale * self.B)[:, None] * r


@dataclass(frozen=True)
class ModalIntegrals:
    """Beam integrals over [0, L] that enter eq. (3), for shape functions ``phi`` (n modes).

    Attributes (per unit rho or EI where noted):
      x_phi       int x phi dx                         (n,)    coupling with the hub, times rho
      phi_phi     int phi phi^T dx                     (n, n)  modal mass, times rho
      dphi_dphi   int phi' phi'^T dx                   (n, n)  tip foreshortening u_L = q^T dphi_dphi q / 2
      stiffening  int phi' phi'^T (L^2 - x^2)/2 dx     (n, n)  centrifugal stiffening, times rho;
                  equals int x int_0^x phi' phi'^T ds dx (the double integral of the paper's C_rr)
      curvature   int phi'' phi''^T dx                 (n, n)  bending stiffness, times EI
      phi_L, dphi_L  tip deflection and slope          (n,)
    """

    x_phi: NDArray[np.float64]
    phi_phi: NDArray[np.float64]
    dphi_dphi: NDArray[np.float64]
    stiffening: NDArray[np.float64]
    curvature: NDArray[np.float64]
    phi_L: NDArray[np.float64]
    dphi_L: NDArray[np.float64]

    @classmethod
    def of(cls, phi: ShapeFunctions) -> ModalIntegrals:
        nodes, weights = _gauss_legendre()
        L = phi.L
        x = 0.5 * L * (nodes + 1.0)
        w = 0.5 * L * weights
        p0, p1, p2 = phi(x, 0), phi(x, 1), phi(x, 2)
        tip0, tip1 = phi(np.array([L]), 0)[:, 0], phi(np.array([L]), 1)[:, 0]
        return cls(
            x_phi=p0 @ (w * x),
            phi_phi=(p0 * w) @ p0.T,
            dphi_dphi=(p1 * w) @ p1.T,
            stiffening=(p1 * (w * 0.5 * (L**2 - x**2))) @ p1.T,
            curvature=(p2 * w) @ p2.T,
            phi_L=tip0,
            dphi_L=tip1,
        )


@cache
def _gauss_legendre() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Legendre nodes and weights on [-1, 1], computed once (an eigenvalue problem of 96: 17 ms, most
    of the set-up of a model, which every payload change and batch run builds)."""
    nodes, weights = np.polynomial.legendre.leggauss(QUADRATURE_NODES)
    nodes.flags.writeable = weights.flags.writeable = False
    return nodes, weights


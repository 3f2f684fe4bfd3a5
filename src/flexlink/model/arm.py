"""Single flexible link on a rigid hub: a consistent assumed-modes Lagrangian model (corrects eqs. 1-3).

Generalised coordinates q = [q_r, q_f1 .. q_fn]: hub angle [rad] and tip-normalised modal amplitudes [m]
(:mod:`flexlink.model.beam`). A beam point at x has, in the frame turning with the hub, the position
(x - u(x), w(x)) with deflection w = phi^T q_f and foreshortening u = 1/2 int_0^x w'^2 ds. Keeping the
kinetic energy to second order in (q_f, dq_f), for any hub rate dq_r, gives the Lagrangian

    L = 1/2 J(q_f) dq_r^2 + dq_r M_rf^T dq_f + 1/2 dq_f^T M_ff dq_f - 1/2 q_f^T K_ff q_f,
    J(q_f) = I_t + q_f^T C_rr q_f,

with I_t, M_rf, M_ff, K_ff as printed under eq. (3), and C_rr as printed too, whose double integral
(times rho) is the foreshortening / geometric-stiffening term. Euler-Lagrange equations:

    J(q_f) ddq_r + M_rf^T ddq_f + 2 dq_r q_f^T C_rr dq_f = tau
    M_rf ddq_r + M_ff ddq_f - dq_r^2 C_rr q_f + D_ff dq_f + K_ff q_f = 0

These are eq. (3) except that the printed model keeps M_rr = I_t constant; then its Coriolis term 2 dq_r
q_f^T C_rr dq_f is not matched by d/dt(J) dq_r and energy is not conserved. Here M_rr = J(q_f). Because C_rr
includes the stiffening integral it is negative definite for this link, so K_ff - dq_r^2 C_rr stays positive
and a steady spin above the clamped frequencies is stable (a linear-strain C_rr would make it unstable).
D_ff = diag(2 zeta omega_i m_i) is optional modal damping (the paper has none; FLEXGAGE: zeta ~ 0.03).
With tau = 0 and zeta = 0 the energy 1/2 dq^T M(q) dq + 1/2 q_f^T K_ff q_f and the angular momentum
J dq_r + M_rf^T dq_f are conserved.

Eliminating ddq_f gives the reduced hub equation (10): M_r*(q_f) ddq_r + h_r(q, dq) = tau, with
M_r* = J - M_rf^T M_ff^-1 M_rf and the ADRC gain b = 1/M_r* (eq. 12), reported at q_f = 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from typing import Any

import numba
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from flexlink.errors import ModelError
from flexlink.model.beam import MassRatios, ModalIntegrals, ShapeFunctions, eigenvalues
from flexlink.params import ParamSpec, validate

ARM_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("I_M", 0.02, "hub (motor) inertia", "kg m^2", low=0.0, low_open=True),
    ParamSpec("L", 1.0, "beam length", "m", low=0.0, low_open=True),
    ParamSpec("rho", 0.62, "beam linear density", "kg/m", low=0.0, low_open=True),
    ParamSpec("EI", 12.85, "beam flexural rigidity", "N m^2", low=0.0, low_open=True),
    ParamSpec("Mc", 0.3, "payload mass", "kg", low=0.0),
    ParamSpec("Ic", 0.0, "payload inertia about its centre of mass", "kg m^2", low=0.0),
    ParamSpec("rc", 0.0, "payload centre of mass beyond the tip, on the beam axis", "m", low=0.0),
    ParamSpec("modes", 2, "number of assumed modes", low=1, high=6),
    ParamSpec(
        "zeta", 0.0, "modal damping ratio of every clamped mode (paper: 0)", low=0.0, high=1.0, high_open=True
    ),
)


def model_params(whose: str) -> tuple[ParamSpec, ...]:
    """ARM_PARAMS as ``model.*``: the arm model a control node believes (``whose``: "controller's"),
    which the true arm may not be."""
    return tuple(replace(s, name=f"model.{s.name}", description=f"{whose} arm model: {s.description}")
                 for s in ARM_PARAMS)


def model_of(values: Mapping[str, Any]) -> ArmParameters:
    """The ArmParameters of a node's ``model.*`` values (:func:`model_params`)."""
    return ArmParameters.from_values(**{s.name: values[f"model.{s.name}"] for s in ARM_PARAMS})


@dataclass(frozen=True)
class ArmParameters:
    """Physical parameters of the arm; defaults are the paper's Table I (no damping, two modes)."""

    I_M: float = 0.02
    L: float = 1.0
    rho: float = 0.62
    EI: float = 12.85
    Mc: float = 0.3
    Ic: float = 0.0
    rc: float = 0.0
    modes: int = 2
    zeta: float = 0.0

    def __post_init__(self) -> None:
        validate(ARM_PARAMS, asdict(self))

    @classmethod
    def from_values(cls, **values: float) -> ArmParameters:
        """Build from NAME=VALUE pairs; unknown names and non-physical values raise ParameterError."""
        return cls(**validate(ARM_PARAMS, values))

    def replace(self, **values: float) -> ArmParameters:
        return ArmParameters.from_values(**{**asdict(self), **values})


TABLE_I = ArmParameters()


@dataclass(frozen=True)
class ArmModel:
    """Matrices of the consistent model and the functions that integrate it; see the module docstring.

    ``basis`` selects whose clamped-mass eigenfunctions serve as assumed modes (default: ``params``').
    A payload change at run time keeps the basis, so the coordinates keep their meaning and the state
    carries over; the modes are then admissible but no longer exactly orthogonal, and the modal damping
    stays diagonal in them.
    """

    params: ArmParameters
    basis: ArmParameters | None = None
    lam: NDArray[np.float64] = field(init=False)
    shapes: ShapeFunctions = field(init=False)
    I_t: float = field(init=False)
    M_rf: NDArray[np.float64] = field(init=False)
    M_ff: NDArray[np.float64] = field(init=False)
    C_rr: NDArray[np.float64] = field(init=False)
    K_ff: NDArray[np.float64] = field(init=False)
    D_ff: NDArray[np.float64] = field(init=False)
    _terms: tuple = field(init=False, repr=False)
    _packed: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = self.params
        ref = self.basis or p
        if (ref.L, ref.modes) != (p.L, p.modes):
            raise ModelError("basis: a mode basis must have the same beam length and number of modes")
        mu = MassRatios.of(ref.L, ref.rho, ref.Mc, ref.Ic, ref.rc)
        lam = eigenvalues(p.modes, mu)
        shapes = ShapeFunctions.build(p.L, lam, mu)
        s = ModalIntegrals.of(shapes)
        phi, dphi = s.phi_L, s.dphi_L
        arm = p.L + p.rc
        I_t = p.I_M + p.rho * p.L**3 / 3.0 + p.Ic + p.Mc * arm**2
        M_rf = p.rho * s.x_phi + p.Mc * arm * phi + (p.Ic + p.Mc * p.rc * arm) * dphi
        M_ff = (
            p.rho * s.phi_phi
            + p.Mc * np.outer(phi, phi)
            + (p.Ic + p.Mc * p.rc**2) * np.outer(dphi, dphi)
            + p.Mc * p.rc * (np.outer(dphi, phi) + np.outer(phi, dphi))
        )
        tip = phi + p.rc * dphi  # deflection of the payload centre per unit q_f
        C_rr = (
            p.rho * s.phi_phi
            - p.rho * s.stiffening
            + p.Mc * np.outer(tip, tip)
            - p.Mc * arm * s.dphi_dphi
            - p.Mc * arm * p.rc * np.outer(dphi, dphi)
        )
        K_ff = p.EI * s.curvature
        # modes are orthogonal in M_ff and K_ff, so modal damping is diagonal in q_f
        D_ff = np.diag(2.0 * p.zeta * np.sqrt(np.diag(K_ff) * np.diag(M_ff)))
        M_ff_inv = np.linalg.inv(M_ff)
        w = M_ff_inv @ M_rf
        set_ = object.__setattr__
        for name, value in dict(
            lam=lam, shapes=shapes, I_t=I_t, M_rf=M_rf, M_ff=M_ff, C_rr=C_rr, K_ff=K_ff, D_ff=D_ff
        ).items():
            set_(self, name, value)
        set_(self, "_terms", (I_t, C_rr, M_ff_inv, w, float(M_rf @ w), K_ff, D_ff))
        # the stepper's matrices in one array: a jitted call costs per array argument (_advance)
        set_(self, "_packed", np.concatenate([a.ravel() for a in (C_rr, K_ff, D_ff, M_ff_inv, w)]))

    # --- modal data -------------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of generalised coordinates (hub + modes)."""
        return 1 + self.params.modes

    @property
    def omega_clamped(self) -> NDArray[np.float64]:
        """Natural frequencies of the link clamped at the hub [rad/s]: lam^2 sqrt(EI / (rho L^4))."""
        p = self.params
        return self.lam**2 * math.sqrt(p.EI / (p.rho * p.L**4))

    @property
    def omega_free(self) -> NDArray[np.float64]:
        """Natural frequencies of the n-mode model with a free hub [rad/s] (the rigid mode at 0 omitted)."""
        M = self.mass_matrix(np.zeros(self.n))
        K = np.zeros((self.n, self.n))
        K[1:, 1:] = self.K_ff
        eig = np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real)
        return np.sqrt(np.clip(eig[1:], 0.0, None))

    @property
    def M_r_star(self) -> float:
        """Reduced hub inertia M_r* at q_f = 0 [kg m^2] (eq. 10)."""
        return self.I_t - self._terms[4]

    @property
    def b(self) -> float:
        """Control gain b = 1/M_r* of the ADRC model (eq. 12) at q_f = 0 [1/(kg m^2)]."""
        return 1.0 / self.M_r_star

    def mass_matrix(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """M(q) of eq. (1) with M_rr = J(q_f)."""
        qf = np.asarray(q, dtype=float)[1:]
        M = np.empty((self.n, self.n))
        M[0, 0] = self.I_t + qf @ self.C_rr @ qf
        M[0, 1:] = M[1:, 0] = self.M_rf
        M[1:, 1:] = self.M_ff
        return M

    # --- dynamics ---------------------------------------------------------------------------------
    def derivative(self, x: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
        """dx/dt for the state x = [q, dq] under hub torque tau [N m]."""
        return _derivative(np.asarray(x, dtype=float), float(tau), *self._terms)

    def stepper(
        self, h: float, substeps: int, hub_damping: float = 0.0
    ) -> Callable[[NDArray[np.float64], float], float]:
        """A fast ``advance(x, tau) -> ddq_r at the start`` that integrates x (a float64 array) over h [s]
        in place, with tau held (zero-order hold), in ``substeps`` classical RK4 steps. If the state would
        become non-finite, x is left unchanged and NaN is returned. ``hub_damping`` [N m s/rad] adds the
        hub torque -hub_damping dq_r inside the integration (a motor's back-EMF and viscous friction act
        continuously, not held over the period).

        In place, with scratch space allocated once: a jitted call that returns a new array costs more
        than the integration of the two-mode arm."""
        I_t, c = self._terms[0], self._terms[4]
        work = np.empty(_work_size(self.params.modes))
        return partial(_advance, h / substeps, substeps, float(hub_damping), I_t, c, self._packed, work)

    def respond(self, x0: NDArray[np.float64], tau: NDArray[np.float64], h: float, substeps: int,
                hub_damping: float = 0.0) -> NDArray[np.float64]:
        """States x_k (rows) at the start of each period k of an open-loop run from x0 with tau[k] held
        over period k (the stepper's integration, for a whole input sequence at once); non-finite rows
        from where the state left the model's range."""
        I_t, c = self._terms[0], self._terms[4]
        return _respond(h / substeps, substeps, float(hub_damping), I_t, c, self._packed,
                        np.empty(_work_size(self.params.modes)), np.asarray(x0, dtype=float),
                        np.ascontiguousarray(tau, dtype=float))

    def step(self, x: NDArray[np.float64], tau: float, h: float, substeps: int) -> NDArray[np.float64]:
        """x advanced by h [s] with tau held (a new array); raises ModelError if it becomes non-finite."""
        out = np.array(x, dtype=float)
        if math.isnan(self.stepper(h, substeps)(out, float(tau))):
            raise ModelError(f"state became non-finite integrating from x = {x} with tau = {tau}")
        return out

    def linear_at_rest(self, hub_damping: float = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(A, G): dx/dt = A x + G f, the arm linearised at rest for x = [q, dq] and generalised forces f.

        At q_f = dq = 0 the model is M0 ddq + D dq + K q = f with M0 = mass_matrix(0), K = diag(0, K_ff),
        D = diag(hub_damping, D_ff): J(q_f) - I_t, the Coriolis and the centrifugal terms are quadratic and
        drop out. ``hub_damping`` [N m s/rad] is viscous friction at the hub (the SRV02's, on the rig)."""
        n = self.n
        M_inv = np.linalg.inv(self.mass_matrix(np.zeros(n)))
        K = np.zeros((n, n))
        K[1:, 1:] = self.K_ff
        D = np.zeros((n, n))
        D[1:, 1:] = self.D_ff
        D[0, 0] = hub_damping
        A = np.block([[np.zeros((n, n)), np.eye(n)], [-M_inv @ K, -M_inv @ D]])
        return A, np.vstack([np.zeros((n, n)), M_inv])

    @property
    def hub_pull(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(p_q, p_dq): the link's elastic and damping pull on the hub at rest, the hub row of
        :meth:`linear_at_rest`: ddq_r = tau / M_r* + p_q.q_f + p_dq.dq_f [rad/s^2 per m, per m/s]
        (M0^-1 [0, 0] = 1/M_r*, the Schur complement). The ESO's ``observer_modes`` takes it as known."""
        A, _ = self.linear_at_rest()
        n = self.n
        return tuple(float(v) for v in A[n, 1:n]), tuple(float(v) for v in A[n, n + 1 :])

    @property
    def coupling(self) -> tuple[float, ...]:
        """m_hat = M_rf / I_t [rad per unit of q_f]: the hub angle that carries the link's modal momentum
        (M_rf dq_f = I_t m_hat . dq_f), at rest; the modal damping of the laws acts along it."""
        return tuple(float(v) for v in self.M_rf / self.I_t)

    def hub_dynamics(self, q: NDArray[np.float64], dq: NDArray[np.float64]) -> tuple[float, float]:
        """(M_r*(q_f), h_r(q, dq)) of the reduced hub equation M_r* ddq_r + h_r = tau (eqs. 9-10)."""
        return _hub_dynamics(np.asarray(q, dtype=float), np.asarray(dq, dtype=float), *self._terms)

    def energy(self, x: NDArray[np.float64]) -> float:
        """Kinetic plus elastic energy [J]."""
        q, dq = np.split(np.asarray(x, dtype=float), 2)
        return 0.5 * float(dq @ self.mass_matrix(q) @ dq + q[1:] @ self.K_ff @ q[1:])

    def angular_momentum(self, x: NDArray[np.float64]) -> float:
        """Angular momentum of hub, link and payload about the hub axis [kg m^2/s]: dL/d(dq_r)."""
        q, dq = np.split(np.asarray(x, dtype=float), 2)
        return float(self.mass_matrix(q)[0] @ dq)


@numba.njit(cache=True)
def _forces(x, tau, d_r, C_rr, K_ff, D_ff, w, c, I_t, r_f):  # pragma: no cover - jitted
    """Fill r_f (modal right-hand side of M(q) ddq = r) and return (r_r - w^T r_f, M_r*(q)); the hub
    torque is tau - d_r dq_r.

    Explicit loops: for a handful of modes they beat BLAS calls and allocate nothing.
    """
    n = C_rr.shape[0]
    dqr = x[1 + n]
    J = I_t
    coriolis = 0.0
    reduced = tau - d_r * dqr
    for i in range(n):
        cq = 0.0
        kq = 0.0
        ddq = 0.0
        for j in range(n):
            cq += C_rr[i, j] * x[1 + j]
            kq += K_ff[i, j] * x[1 + j]
            ddq += D_ff[i, j] * x[2 + n + j]
        J += x[1 + i] * cq
        coriolis += cq * x[2 + n + i]
        r_f[i] = dqr * dqr * cq - kq - ddq
        reduced -= w[i] * r_f[i]
    reduced -= 2.0 * dqr * coriolis
    M_r_star = J - c
    if M_r_star <= 0.0:
        M_r_star = np.nan  # deflection far outside the second-order model: poison the state, caught by step()
    return reduced, M_r_star


@numba.njit(cache=True)
def _derivative_into(x, tau, d_r, C_rr, K_ff, D_ff, M_ff_inv, w, c, I_t, r_f, out):  # pragma: no cover
    n = C_rr.shape[0]
    reduced, M_r_star = _forces(x, tau, d_r, C_rr, K_ff, D_ff, w, c, I_t, r_f)
    ddqr = reduced / M_r_star
    for i in range(1 + n):
        out[i] = x[1 + n + i]
    out[1 + n] = ddqr
    for i in range(n):
        acc = -w[i] * ddqr
        for j in range(n):
            acc += M_ff_inv[i, j] * r_f[j]
        out[2 + n + i] = acc


@numba.njit(cache=True)
def _derivative(x, tau, I_t, C_rr, M_ff_inv, w, c, K_ff, D_ff):  # pragma: no cover - jitted
    out = np.empty_like(x)
    _derivative_into(x, tau, 0.0, C_rr, K_ff, D_ff, M_ff_inv, w, c, I_t, np.empty(C_rr.shape[0]), out)
    return out


def _work_size(modes: int) -> int:
    """Scratch floats of :func:`_advance` for an arm of ``modes`` modes: r_f, k1..k4, y, x_next."""
    return modes + 6 * 2 * (1 + modes)


@numba.njit(cache=True)
def _advance(dt, substeps, d_r, I_t, c, packed, work, x, tau):  # pragma: no cover - jitted
    """Classical RK4, ``substeps`` steps of dt with tau held and the hub damping d_r, from x into x.

    ``packed`` holds C_rr, K_ff, D_ff, M_ff_inv (raveled) and w (ArmModel._packed); ``work`` is scratch of
    _work_size(modes). Returns the hub acceleration at the start (the first stage's ddq_r, for free); NaN,
    with x unchanged, if any entry of the result is not finite."""
    m = x.shape[0]
    nf = m // 2 - 1
    sq = nf * nf
    C_rr = packed[0:sq].reshape((nf, nf))
    K_ff = packed[sq:2 * sq].reshape((nf, nf))
    D_ff = packed[2 * sq:3 * sq].reshape((nf, nf))
    M_ff_inv = packed[3 * sq:4 * sq].reshape((nf, nf))
    w = packed[4 * sq:4 * sq + nf]
    r_f = work[0:nf]
    k1, k2, k3 = work[nf:nf + m], work[nf + m:nf + 2 * m], work[nf + 2 * m:nf + 3 * m]
    k4, y, xn = work[nf + 3 * m:nf + 4 * m], work[nf + 4 * m:nf + 5 * m], work[nf + 5 * m:nf + 6 * m]
    for i in range(m):
        xn[i] = x[i]
    ddq_r0 = 0.0
    for step in range(substeps):
        _derivative_into(xn, tau, d_r, C_rr, K_ff, D_ff, M_ff_inv, w, c, I_t, r_f, k1)
        if step == 0:
            ddq_r0 = k1[m // 2]
        for i in range(m):
            y[i] = xn[i] + 0.5 * dt * k1[i]
        _derivative_into(y, tau, d_r, C_rr, K_ff, D_ff, M_ff_inv, w, c, I_t, r_f, k2)
        for i in range(m):
            y[i] = xn[i] + 0.5 * dt * k2[i]
        _derivative_into(y, tau, d_r, C_rr, K_ff, D_ff, M_ff_inv, w, c, I_t, r_f, k3)
        for i in range(m):
            y[i] = xn[i] + dt * k3[i]
        _derivative_into(y, tau, d_r, C_rr, K_ff, D_ff, M_ff_inv, w, c, I_t, r_f, k4)
        for i in range(m):
            xn[i] += (dt / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    for i in range(m):
        if not np.isfinite(xn[i]):
            return np.nan
    for i in range(m):
        x[i] = xn[i]
    return ddq_r0


@numba.njit(cache=True)
def _respond(dt, substeps, d_r, I_t, c, packed, work, x0, tau):  # pragma: no cover - jitted
    out = np.full((tau.size, x0.size), np.nan)
    x = x0.copy()
    for k in range(tau.size):
        out[k] = x
        if np.isnan(_advance(dt, substeps, d_r, I_t, c, packed, work, x, tau[k])):
            break
    return out


@numba.njit(cache=True)
def _hub_dynamics(q, dq, I_t, C_rr, M_ff_inv, w, c, K_ff, D_ff):  # pragma: no cover - jitted
    reduced, M_r_star = _forces(
        np.concatenate((q, dq)), 0.0, 0.0, C_rr, K_ff, D_ff, w, c, I_t, np.empty(C_rr.shape[0])
    )
    return M_r_star, -reduced


def zoh(A: NDArray[np.float64], B: NDArray[np.float64], h: float
        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(Ad, Bd) of dx/dt = A x + B u with u held over h [s] (zero-order hold), exactly: Van Loan, one
    expm of [[A, B], [0, 0]] h = [[Ad, Bd], [0, I]]. ``B`` is a vector (one input) or a matrix."""
    B2 = B.reshape(len(A), -1)
    m = B2.shape[1]
    aug = np.zeros((len(A) + m, len(A) + m))
    aug[: len(A), : len(A)], aug[: len(A), len(A) :] = A, B2
    E = scipy.linalg.expm(aug * h)
    Bd = E[: len(A), len(A) :]
    return E[: len(A), : len(A)], Bd.reshape(B.shape)

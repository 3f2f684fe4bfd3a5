"""Hub control laws on the ESO estimates: robust (sliding-mode) ADRC, linear ADRC, computed torque.

All laws share one interface (:class:`Law`): ``compute(ref, est, q, dq)`` returns a :class:`ControlOutput`
with the torque saturated at ``torque_limit``; parameters are validated all-or-nothing by
``set_params``. The per-sample ``compute`` is plain float arithmetic (no numpy), cheap enough for 1 kHz
inside a ROS callback. Signs: e = x1_hat - q_rd, de = x2_hat - dq_rd (the paper's q~_r = q_r - q_rd).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from flexlink.control.presets import DEFAULT
from flexlink.errors import ControlError, ParameterError
from flexlink.params import ParamSpec, validate
from flexlink.trajectory import RefSample

# the name users, ROS and the CLI know a law parameter by, where the core's differs: DESIGN.md's lambda is a
# Python keyword, so the core's keyword argument is lam
PUBLIC_NAMES = {"lam": "lambda"}
CORE_NAMES = {v: k for k, v in PUBLIC_NAMES.items()}


def public_name(name: str) -> str:
    """The name users and ROS know the law parameter ``name`` by (lam -> lambda)."""
    return PUBLIC_NAMES.get(name, name)

HubDynamics = Callable[[Sequence[float], Sequence[float]], tuple[float, float]]
"""(q, dq) -> (M_r*, h_r) of the reduced hub equation M_r* ddq_r + h_r = tau
(eq. 10: h_r = C_r* + K_f* q_f)."""

KF = ParamSpec("kf", DEFAULT["kf"], "active damping of the flexible modes: the law adds kf m.dq_f to the hub "
               "acceleration and takes kf m.q_f out of its error variable, m = M_rf/I_t the link's coupling "
               "(ModalDamping; 0 = the paper's hub-only law)", "1/s", low=0.0)


class ModalDamping:
    """The modal term shared by robust ADRC and LADRC (parameter ``kf``, the corrected laws' extension).

    The ESO lumps the link's reaction into f and the laws cancel it, so the hub follows the commanded
    acceleration a = ddq_r like a clamp and the modes obey M_ff ddq_f + D_ff dq_f + K_ff q_f = -M_fr a
    (eq. 3 at rest): nothing damps them (zeta = 0 in the paper's model) and the tracking slowly pumps them.
    With the coupling m = M_rf / I_t (:attr:`flexlink.model.arm.ArmModel.coupling`), the laws command
        a = a_0 + kf m.dq_f          and track the composite error variable   s_c = s - kf m.q_f,
    where a_0, s are the hub-only law's. Passivity: the modal energy E_f = dq_f' M_ff dq_f / 2 +
    q_f' K_ff q_f / 2 changes at dE_f/dt = -dq_f' D_ff dq_f - (M_fr' dq_f) a, so the added term removes
    kf I_t (m.dq_f)^2 >= 0 per second: it dissipates along the direction in which the hub exchanges
    momentum with the link. The error variable takes the matching integral: with a = a_0 + kf m.dq_f,
    d s_c/dt = ds/dt - kf m.dq_f is the hub-only law's, so the reaching argument (RobustADRC, eqs. 25-27;
    LADRC's double pole) holds for s_c unchanged. On s_c = 0 the hub error obeys de + lam e = kf m.q_f:
    the hub yields to the link's deflection (a stiffness kf lam m m' I_t adds to K_ff in E_f) instead of
    clamping it. What it needs from the observer: q_f and dq_f (joint_states: the plant's, or on the rig
    the bridge's modal observer), their errors entering s_c and a scaled by kf |m|; the closed loop with a
    given observer, delay and payload is checked by `flexlink stability` (flexlink.control.stability).
    """

    __slots__ = ("kf", "m", "_indexed")

    def __init__(self, kf: float, coupling: Sequence[float]) -> None:
        self.kf, self.m = kf, tuple(coupling)
        self._indexed = tuple(enumerate(self.m, 1))  # (i, m_i): q[i] is mode i's coordinate
        if kf > 0.0 and not self.m:
            raise ParameterError("kf > 0 needs the link's coupling m = M_rf/I_t (the arm model); none given")

    def terms(self, law: str, q: Sequence[float] | None, dq: Sequence[float] | None) -> tuple[float, float]:
        """(kf m.q_f, kf m.dq_f) from the measured or estimated coordinates; (0, 0) for kf = 0."""
        if self.kf == 0.0:
            return 0.0, 0.0
        n = len(self.m) + 1
        if q is None or dq is None or len(q) != n or len(dq) != n:
            raise ControlError(f"{law}: kf > 0 needs q and dq with {n} coordinates (hub and "
                               f"{n - 1} modes), got {None if q is None else len(q)}")
        mq = mdq = 0.0
        for i, m_i in self._indexed:  # an indexed loop: a third of sum(map(mul, m, q[1:])) per sample
            mq += m_i * q[i]
            mdq += m_i * dq[i]
        if not math.isfinite(mq + mdq):
            raise ControlError(f"{law}: non-finite modal coordinates q_f={list(q[1:])}, dq_f={list(dq[1:])}")
        return self.kf * mq, self.kf * mdq


# Not frozen: a frozen dataclass's __init__ goes through object.__setattr__ and costs ~0.6 us more per
# sample than the whole law; treat instances as read-only records.
@dataclass(slots=True)
class ControlOutput:
    """One control sample, as published on ``controller/status``.

    law: law name; s: sliding/error variable [rad/s] (defined per law); u0: the law's auxiliary
    (acceleration) term [rad/s^2]; tau_unsaturated, tau: torque before/after the limit [N m];
    saturated: |tau_unsaturated| > torque_limit; lyapunov: V = s^2/2 [rad^2/s^2] (eq. 25).
    """

    law: str
    s: float
    u0: float
    tau_unsaturated: float
    tau: float
    saturated: bool
    lyapunov: float


class Law(Protocol):
    """A hub control law. ``est`` = (x1_hat, x2_hat, f_hat) from the ESO; ``q``, ``dq`` = the measured
    generalized coordinates (q_r, q_f1, ...) and rates, used only by laws that need the model."""

    @property
    def name(self) -> str: ...

    @property
    def params(self) -> dict[str, Any]: ...

    def set_params(self, **changes: Any) -> None: ...

    def compute(self, ref: RefSample, est: tuple[float, float, float], q: Sequence[float] | None = None,
                dq: Sequence[float] | None = None) -> ControlOutput: ...


def b_hat(b_min: float, b_max: float) -> float:
    """Nominal input gain b_hat = sqrt(b_min b_max) (eq. 23; geometric mean, Slotine & Li §7.2)."""
    _check_b_range(b_min, b_max)
    return math.sqrt(b_min * b_max)


def beta(b_min: float, b_max: float) -> float:
    """Gain margin beta = sqrt(b_max / b_min) >= 1 (eq. 23), so that 1/beta <= b/b_hat <= beta on the band."""
    _check_b_range(b_min, b_max)
    return math.sqrt(b_max / b_min)


def satisfies_a2(b: float, b_min: float, b_max: float) -> bool:
    """Assumption A2 (eq. 23): 1/beta <= b/b_hat <= beta. With b_hat, beta as above this is exactly
    b_min <= b <= b_max, which is what is evaluated (no rounding at the band edges)."""
    _check_b_range(b_min, b_max)
    return b_min <= b <= b_max


def _check_b_range(b_min: float, b_max: float) -> None:
    if not (0.0 < b_min <= b_max and math.isfinite(b_max)):
        raise ParameterError(f"need 0 < b_min <= b_max < inf, got b_min={b_min!r}, b_max={b_max!r}")


def eq26_min_Ks(F: float, U: float, b_min: float, b_max: float, b_range: tuple[float, float] | None = None,
                eta: float = 0.0) -> float:
    """Smallest Ks for which the corrected reaching condition (our eq. 26) holds for :class:`RobustADRC`.

    Condition: s ds/dt <= -eta |s| for every true gain b in ``b_range`` (default [b_min, b_max], i.e. A2),
    given |f_tilde| <= F [rad/s^2] and |u_hat| <= U [rad/s^2]. With r = b/b_hat, ds/dt = f_tilde +
    (r - 1) u_hat - r k sign(s) and k = Ks + beta epsilon |f_hat| + (beta - 1)|u_hat| (see RobustADRC), so
    it suffices that r Ks + r (beta - 1)|u_hat| >= F + |r - 1| |u_hat| + eta for all |u_hat| <= U:
        Ks >= max_r [F + eta + U max(0, |r - 1| - r (beta - 1))] / r.
    Conservative: the epsilon term of k is not credited (worst case f_hat = 0), so F bounds |f_tilde|
    itself. Inside A2 the (beta - 1)|u_hat| term covers the gain error and U drops out; outside A2 it
    does not, which is where U matters. As a function of r the bound decreases up to some r* >= 1 and
    is monotone beyond it, so its maximum over ``b_range`` is at one of the two ends.
    """
    bh, bt = b_hat(b_min, b_max), beta(b_min, b_max)
    lo, hi = (b_min, b_max) if b_range is None else b_range
    if not (0.0 < lo <= hi and math.isfinite(hi)):
        raise ParameterError(f"b_range must satisfy 0 < low <= high < inf, got {(lo, hi)!r}")
    if min(F, U, eta) < 0.0:
        raise ParameterError(f"F, U and eta must be >= 0, got F={F!r}, U={U!r}, eta={eta!r}")
    return max((F + eta + U * max(0.0, abs(r - 1.0) - r * (bt - 1.0))) / r for r in (lo / bh, hi / bh))


TORQUE_LIMIT = ParamSpec("torque_limit", 10.0, "symmetric limit on the commanded hub torque (a generous "
                         "software limit for the simulated Table I arm; the SRV02 delivers about 1.3 N m at "
                         "10 V, DESIGN §5)", "N m", low=0.0, low_open=True)

ROBUST_ADRC_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("Ks", DEFAULT["Ks"], "switching gain margin: reaching rate >= Ks/beta (eq. 24; the paper's "
              "Section 4 uses 0.018)", "rad/s^2", low=0.0),
    ParamSpec("lam", DEFAULT["lam"], "sliding-surface slope lambda in s = de + lambda e", "1/s",
              low=0.0, low_open=True),
    ParamSpec("epsilon", DEFAULT["epsilon"], "relative bound on the disturbance estimation error, "
              "|f - f_hat| <= epsilon |f_hat| (A1, eq. 22)", "", low=0.0),
    ParamSpec("b_min", DEFAULT["b_min"], "lower bound of the input gain b = 1/M_r* (A2, eq. 23)",
              "rad/(N m s^2)", low=0.0, low_open=True),
    ParamSpec("b_max", DEFAULT["b_max"], "upper bound of the input gain b = 1/M_r* (A2, eq. 23)",
              "rad/(N m s^2)", low=0.0, low_open=True),
    ParamSpec("phi", DEFAULT["phi"], "boundary-layer width: sat(s/phi) replaces sign(s); 0 = the paper's "
              "sign", "rad/s", low=0.0),
    KF,
    TORQUE_LIMIT,
)

LADRC_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("omega_c", 80.0, "closed-loop bandwidth: double pole at -omega_c (default: omega0/3 of the "
              "paper's ESO at 250, the fast end of Gao's omega0 = 3..5 omega_c; the paper gives none; there "
              "50 rad/s tracks ten times worse and 20-30 excite the link; with the modes' pull the observer "
              "runs at 50 below it, certified stable)", "rad/s", low=0.0, low_open=True),
    ParamSpec("b0", math.sqrt(DEFAULT["b_min"] * DEFAULT["b_max"]), "nominal input gain (default: b_hat = "
              "sqrt(b_min b_max) of the default set)", "rad/(N m s^2)", low=0.0, low_open=True),
    KF,
    TORQUE_LIMIT,
)

COMPUTED_TORQUE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("Kp", 80.0, "position gain K_pc (eq. 28; Section 4 value)", "1/s^2", low=0.0),
    ParamSpec("Kd", 20.0, "velocity gain K_dc (eq. 28; Section 4 value)", "1/s", low=0.0, low_open=True),
    TORQUE_LIMIT,
)


def _check_inputs(law: str, ref: RefSample, est: tuple[float, float, float]) -> None:
    """Raise ControlError naming any non-finite or non-numeric input. One isfinite on the sum is the fast
    path: a NaN or inf anywhere makes the sum non-finite."""
    try:
        if math.isfinite(ref[0] + ref[1] + ref[2] + est[0] + est[1] + est[2]):
            return
    except TypeError:
        pass
    bad = {n: v for n, v in zip(("q_rd", "dq_rd", "ddq_rd", "x1_hat", "x2_hat", "f_hat"), (*ref, *est),
                                strict=True) if not (isinstance(v, (int, float)) and math.isfinite(v))}
    raise ControlError(f"{law}: inputs must be finite numbers, got {bad or {'sum': 'overflow'}}")


class _LawBase:
    """Shared parameter handling and saturation; subclasses define SPECS, _check and _apply."""

    name: ClassVar[str]
    SPECS: ClassVar[tuple[ParamSpec, ...]]
    __slots__ = ("_params", "_limit")

    def _configure(self, values: dict[str, Any]) -> None:
        self._params: dict[str, Any] = {}
        self.set_params(**values)

    @property
    def params(self) -> dict[str, Any]:
        """A copy of the current parameters."""
        return dict(self._params)

    def set_params(self, **changes: Any) -> None:
        """Validate ``changes`` with the current values and apply all of them, or raise ParameterError
        (naming the parameter and the reason) and change nothing."""
        merged = validate(self.SPECS, {**self._params, **changes})
        self._check(merged)
        self._apply(merged)
        self._params = merged

    @staticmethod
    def _check(p: dict[str, Any]) -> None:
        """Cross-parameter rules; raise ParameterError."""

    def _apply(self, p: dict[str, Any]) -> None:
        self._limit = p["torque_limit"]

    def _output(self, s: float, u0: float, tau_u: float) -> ControlOutput:
        lim = self._limit
        tau = lim if tau_u > lim else (-lim if tau_u < -lim else tau_u)
        return ControlOutput(self.name, s, u0, tau_u, tau, tau != tau_u, 0.5 * s * s)


class RobustADRC(_LawBase):
    """Robust (sliding-mode) ADRC: the law eq. (24) should be, satisfying the Lyapunov argument (25)-(27).

    Correction (DESIGN §3). The printed eq. (24) cannot be used: its u0 feeds the desired *velocity*
    dq_rd where the proof of eqs. (25)-(27) needs the desired acceleration ddq_rd, and with beta = 1,
    Ks = 0 its two lambda terms (+lambda de and -beta^-1 lambda de) cancel, leaving a torque with no
    tracking-error feedback at all; for beta > 1 they leave +lambda (1 - 1/beta) de, i.e. positive
    velocity feedback. Its A1 (eq. 22) also bounds |f_tilde| by epsilon f_hat, which is negative when
    f_hat < 0; |f_hat| is meant. This class implements the standard sliding controller for an uncertain
    input gain (Slotine & Li 1991, §7.2, the paper's ref. 27) on the ESO estimates:

        e = x1_hat - q_rd,  de = x2_hat - dq_rd,  s = de + lam e
        u_hat = -f_hat + ddq_rd - lam de                              (equivalent control)
        k = Ks + beta epsilon |f_hat| + (beta - 1) |u_hat|           (switching gain)
        tau = (u_hat - k sat(s/phi)) / b_hat,  sat -> sign(s) for phi = 0,

    with b_hat = sqrt(b_min b_max), beta = sqrt(b_max/b_min) (eq. 23); the result is clipped at
    torque_limit. Reported: u0 = u_hat, lyapunov = V = s^2/2 (eq. 25).

    Derivation (for x1_hat, x2_hat equal to the hub state; observer errors are small for large omega0
    and go into the margin Ks). Plant ddq_r = f + b tau (eq. 12). Let r = b/b_hat. Then
        ds/dt = f + b tau - ddq_rd + lam de = f + r (u_hat - k sign s) - (u_hat + f_hat)
              = f_tilde + (r - 1) u_hat - r k sign(s),     f_tilde = f - f_hat.
    By A1, |f_tilde| <= epsilon |f_hat|; by A2, 1/beta <= r <= beta, hence r beta >= 1 and
    r (beta - 1) >= |r - 1|: for r < 1 this is r beta >= 1; for r >= 1 the difference is
    r (beta - 2) + 1, which is >= 1 if beta >= 2 and otherwise smallest at r = beta, where it is
    (beta - 1)^2 >= 0. So
        r k >= Ks/beta + epsilon |f_hat| + |r - 1| |u_hat|,
        s ds/dt <= |s| (epsilon |f_hat| + |r - 1| |u_hat|) - r k |s| <= -(Ks/beta) |s|,
    i.e. dV/dt <= -(Ks/beta) sqrt(2 V) (eq. 27 with a reaching rate): s reaches 0 in finite time
    t <= beta |s(0)| / Ks and then e decays as exp(-lam t). With phi > 0 the same holds outside the
    boundary layer |s| <= phi. The condition replacing eq. (26) is built into k; when A1/A2 hold only
    with other bounds, :func:`eq26_min_Ks` gives the Ks that restores it.

    Remark 1: with b_min = b_max (beta = 1) and epsilon = 0, k = Ks and the law is eq. (14),
    tau = (-f_hat + u0)/b_hat with u0 = ddq_rd - lam de - Ks sign(s). (With Ks = 0 as well, s is only
    held constant: there is no reaching, so Ks > 0 or phi > 0 is needed for position convergence.)
    """

    name = "robust_adrc"
    SPECS = ROBUST_ADRC_PARAMS
    __slots__ = ("_Ks", "_lam", "_phi", "_beta_eps", "_beta_m1", "_inv_b_hat", "_coupling", "_modal")

    def __init__(self, Ks: float, lam: float, epsilon: float, b_min: float, b_max: float, phi: float = 0.0,
                 kf: float = 0.0, torque_limit: float = TORQUE_LIMIT.default,
                 coupling: Sequence[float] = ()) -> None:
        self._coupling = tuple(coupling)
        self._configure(dict(Ks=Ks, lam=lam, epsilon=epsilon, b_min=b_min, b_max=b_max, phi=phi, kf=kf,
                             torque_limit=torque_limit))

    @staticmethod
    def _check(p: dict[str, Any]) -> None:
        if p["b_min"] > p["b_max"]:
            raise ParameterError(f"b_min must be <= b_max (equal: beta = 1, Remark 1), "
                                 f"got b_min={p['b_min']:g} > b_max={p['b_max']:g}")

    def _apply(self, p: dict[str, Any]) -> None:
        super()._apply(p)
        bt = beta(p["b_min"], p["b_max"])
        self._Ks, self._lam, self._phi = p["Ks"], p["lam"], p["phi"]
        self._beta_eps = bt * p["epsilon"]
        self._beta_m1 = bt - 1.0
        self._inv_b_hat = 1.0 / b_hat(p["b_min"], p["b_max"])
        self._modal = ModalDamping(p["kf"], self._coupling)

    def compute(self, ref: RefSample, est: tuple[float, float, float], q: Sequence[float] | None = None,
                dq: Sequence[float] | None = None) -> ControlOutput:
        """Torque from the reference and the ESO estimates; ``q``, ``dq`` (the modal coordinates) are used
        only with kf > 0 (ModalDamping: s becomes the composite s_c, u_hat gains kf m.dq_f)."""
        _check_inputs(self.name, ref, est)
        q_rd, dq_rd, ddq_rd = ref
        x1, x2, f_hat = est
        lam = self._lam
        mq, mdq = self._modal.terms(self.name, q, dq)
        de = x2 - dq_rd
        s = de + lam * (x1 - q_rd) - mq
        u_hat = ddq_rd - f_hat - lam * de + mdq
        k = self._Ks + self._beta_eps * abs(f_hat) + self._beta_m1 * abs(u_hat)
        phi = self._phi
        if phi > 0.0:
            sw = s / phi
            sw = 1.0 if sw > 1.0 else (-1.0 if sw < -1.0 else sw)
        else:
            sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        return self._output(s, u_hat, (u_hat - k * sw) * self._inv_b_hat)


class LADRC(_LawBase):
    """Linear ADRC (Gao 2003, the paper's ref. 13): the "traditional ADRC" baseline of Table V.

    The printed "traditional" case (Remark 1 of eq. 24) has no error feedback (see RobustADRC), so the
    baseline is Gao's standard law: PD on the ESO states with both closed-loop poles at -omega_c,
        u0 = ddq_rd + omega_c^2 (q_rd - x1_hat) + 2 omega_c (dq_rd - x2_hat)
        tau = (u0 - f_hat) / b0                                       (eq. 14 with b_hat = b0).
    Reported s = de + (omega_c/2) e, because then u0 = ddq_rd - 2 omega_c s (de = x2_hat - dq_rd,
    e = x1_hat - q_rd); lyapunov = s^2/2.
    """

    name = "ladrc"
    SPECS = LADRC_PARAMS
    __slots__ = ("_wc", "_inv_b0", "_coupling", "_modal")

    def __init__(self, omega_c: float, b0: float, kf: float = 0.0, torque_limit: float = TORQUE_LIMIT.default,
                 coupling: Sequence[float] = ()) -> None:
        self._coupling = tuple(coupling)
        self._configure(dict(omega_c=omega_c, b0=b0, kf=kf, torque_limit=torque_limit))

    def _apply(self, p: dict[str, Any]) -> None:
        super()._apply(p)
        self._wc, self._inv_b0 = p["omega_c"], 1.0 / p["b0"]
        self._modal = ModalDamping(p["kf"], self._coupling)

    def compute(self, ref: RefSample, est: tuple[float, float, float], q: Sequence[float] | None = None,
                dq: Sequence[float] | None = None) -> ControlOutput:
        """Torque from the reference and the ESO estimates; ``q``, ``dq`` (the modal coordinates) are used
        only with kf > 0 (ModalDamping: s_c = s - kf m.q_f, u0 gains kf m.dq_f; the double pole at
        -omega_c of (e, s_c) is unchanged)."""
        _check_inputs(self.name, ref, est)
        q_rd, dq_rd, ddq_rd = ref
        x1, x2, f_hat = est
        wc = self._wc
        mq, mdq = self._modal.terms(self.name, q, dq)
        s = (x2 - dq_rd) + 0.5 * wc * (x1 - q_rd) - mq
        u0 = ddq_rd - 2.0 * wc * s + mdq
        return self._output(s, u0, (u0 - f_hat) * self._inv_b0)


class ComputedTorque(_LawBase):
    """Computed torque on the measured hub state, eq. (28) with the stable sign (De Luca & Siciliano 1989,
    the paper's ref. 28).

    Correction (DESIGN §3): eq. (28) prints u = ddq_rd + K_dc dq~ + K_pc q~ with q~ = q_r - q_rd, which
    gives ddq~ = K_dc dq~ + K_pc q~: positive feedback. Implemented:
        u = ddq_rd - Kd (dq_r - dq_rd) - Kp (q_r - q_rd),    tau = M_r*(q) u + h_r(q, dq),
    where ``hub_dynamics(q, dq)`` returns (M_r*, h_r) of the reduced hub equation M_r* ddq_r + h_r = tau
    (eq. 10, h_r = C_r* + K_f* q_f; supplied by the arm model). The error then obeys
    ddq~ + Kd dq~ + Kp q~ = 0. Reported s = dq~ + (Kp/Kd) q~ (so u = ddq_rd - Kd s), u0 = u,
    lyapunov = s^2/2. The ESO estimates are not used.
    """

    name = "computed_torque"
    SPECS = COMPUTED_TORQUE_PARAMS
    __slots__ = ("_hub", "_Kp", "_Kd")

    def __init__(self, hub_dynamics: HubDynamics, Kp: float = 80.0, Kd: float = 20.0,
                 torque_limit: float = TORQUE_LIMIT.default) -> None:
        if not callable(hub_dynamics):
            raise ParameterError(f"hub_dynamics must be callable (q, dq) -> (M_r*, h_r), "
                                 f"got {hub_dynamics!r}")
        self._hub = hub_dynamics
        self._configure(dict(Kp=Kp, Kd=Kd, torque_limit=torque_limit))

    def _apply(self, p: dict[str, Any]) -> None:
        super()._apply(p)
        self._Kp, self._Kd = p["Kp"], p["Kd"]

    def compute(self, ref: RefSample, est: tuple[float, float, float], q: Sequence[float] | None = None,
                dq: Sequence[float] | None = None) -> ControlOutput:
        """Torque from the reference and the measured (q, dq); ControlError if they are absent."""
        if q is None or dq is None:
            raise ControlError("computed_torque needs the measured q and dq (joint_states)")
        q_rd, dq_rd, ddq_rd = ref
        e, de = q[0] - q_rd, dq[0] - dq_rd
        if not math.isfinite(e + de + ddq_rd):
            raise ControlError(f"computed_torque: non-finite input q_r={q[0]!r}, dq_r={dq[0]!r}, ref={ref!r}")
        m_r, h_r = self._hub(q, dq)
        if not (m_r > 0.0 and math.isfinite(m_r) and math.isfinite(h_r)):
            raise ControlError(f"computed_torque: hub_dynamics returned M_r*={m_r!r}, h_r={h_r!r} "
                               "(need finite M_r* > 0)")
        kd = self._Kd
        s = de + (self._Kp / kd) * e
        u = ddq_rd - kd * s
        return self._output(s, u, m_r * u + h_r)


_LAWS: dict[str, type[_LawBase]] = {cls.name: cls for cls in (RobustADRC, LADRC, ComputedTorque)}
LAW_NAMES: tuple[str, ...] = tuple(_LAWS)
LAW_PARAMS: dict[str, tuple[ParamSpec, ...]] = {name: cls.SPECS for name, cls in _LAWS.items()}


def check_law_params(name: str, values: dict[str, Any]) -> dict[str, Any]:
    """Defaults of law ``name`` overlaid with ``values``, validated including cross-parameter rules."""
    cls = _LAWS.get(name)
    if cls is None:
        raise ParameterError(f"law: unknown law {name!r}; known: {', '.join(LAW_NAMES)}")
    full = validate(cls.SPECS, values)
    cls._check(full)
    return full


def make_law(name: str, *, hub_dynamics: HubDynamics | None = None, coupling: Sequence[float] = (),
             **params: Any) -> Law:
    """Build the law ``name`` (robust_adrc, ladrc, computed_torque) from its ParamSpec defaults overlaid
    with ``params``; ``hub_dynamics`` is required by computed_torque only, ``coupling`` (the arm model's
    M_rf/I_t) by robust_adrc and ladrc with kf > 0. Raises ParameterError."""
    full = check_law_params(name, params)
    cls = _LAWS[name]
    if cls is ComputedTorque:
        if hub_dynamics is None:
            raise ParameterError("computed_torque needs hub_dynamics (q, dq) -> (M_r*, h_r) "
                                 "from the arm model")
        return ComputedTorque(hub_dynamics, **full)
    if hub_dynamics is not None:
        raise ParameterError(f"{name} does not use hub_dynamics")
    return cls(**full, coupling=coupling)


class BumplessSwitch:
    """Hand-over from law ``old`` to law ``new`` over ``samples`` control periods (bumpless transfer).

    The laws are memoryless, so switching outright would step the torque by the difference of the two laws
    at that instant. During the hand-over both laws run on the same inputs and the torque is the blend
    tau = (1 - w) tau_old + w tau_new with w rising linearly from 1/samples to 1; afterwards the output is
    exactly the new law's. Everything else reported (name, s, u0, V) is the new law's; ``saturated`` is
    set if either law saturated.
    """

    __slots__ = ("_old", "_new", "_samples", "_k")

    def __init__(self, old: Law, new: Law, samples: int) -> None:
        if samples < 1:
            raise ParameterError(f"a law hand-over needs at least one sample, got {samples!r}")
        self._old, self._new, self._samples, self._k = old, new, samples, 0

    @property
    def name(self) -> str:
        return self._new.name

    @property
    def params(self) -> dict[str, Any]:
        return self._new.params

    @property
    def done(self) -> bool:
        """True once the output is the new law's alone."""
        return self._k >= self._samples

    def set_params(self, **changes: Any) -> None:
        self._new.set_params(**changes)

    def compute(self, ref: RefSample, est: tuple[float, float, float], q: Sequence[float] | None = None,
                dq: Sequence[float] | None = None) -> ControlOutput:
        out = self._new.compute(ref, est, q, dq)
        if self._k >= self._samples:
            return out
        self._k += 1
        w = self._k / self._samples
        old = self._old.compute(ref, est, q, dq)
        return ControlOutput(out.law, out.s, out.u0, (1 - w) * old.tau_unsaturated + w * out.tau_unsaturated,
                             (1 - w) * old.tau + w * out.tau, out.saturated or old.saturated, out.lyapunov)

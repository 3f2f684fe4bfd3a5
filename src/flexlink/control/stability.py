"""Closed-loop stability certificate: the sampled loop of plant, ESO and law, linearised at rest.

The loop is the one :mod:`flexlink.sim` runs, sample by sample (h = control period, delay N >= 0):

    y_k      = q_r(t_k)                                      encoder reading (the plant's own state)
    z_k      = observer update of (z_k-1, y_k, a_k-1)        exact ZOH, current-observer form
    c_k      = law(z_k, q_k, dq_k), reference identically 0  the computed torque
    a_k      = c_k-N                                         applied over [t_k, t_k+1) (N = 0: the sim)
    x_k+1    = Ad x_k + r Bd a_k                             ZOH of the plant linearised at q = 0

The observer is the ESO (eso.py) for the ADRC laws and computed torque's state observer
(state_observer.py; z = the estimate of [q, dq], which the law then uses instead of the state). It is fed
the *applied* torque a_k-1, as the ``eso`` node is (joint_states effort). r scales the
torque entering the plant (the true input gain b = r / M_r*). Saturation, noise and the disturbance are
left out (small signal). The certificate reports every pole of the resulting matrix A_cl, its spectral
radius, the delay margin and the interval of b/b_hat over which the loop stays stable.

Noise: the same matrix, driven by white noise at the measured angle, gives the loop's stationary response
to the hub encoder's quantisation (:func:`flexlink.control.quantisation.encoder_noise`): what the torque
and its change per sample do on a real encoder, next to the poles.

The robust ADRC's switching term -k sat(s/phi) is linear inside the boundary layer: -(Ks/phi) s, because
k - Ks = beta epsilon |f_hat| + (beta - 1)|u_hat| vanishes at rest and enters only at second order. With
phi = 0 (the paper's sign) there is no linearisation; :func:`relay_gain` explains the treatment.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from flexlink.control.eso import ESO, modal_pull
from flexlink.control.laws import b_hat
from flexlink.control.quantisation import EncoderNoise, encoder_noise
from flexlink.control.state_observer import SRV02_COUNTS, StateObserver
from flexlink.errors import ParameterError
from flexlink.model.arm import ArmModel, zoh

if TYPE_CHECKING:
    from flexlink.sim import RunConfig

Array = NDArray[np.float64]

#: A pole counts as on the unit circle when ||z| - 1| <= TOL: at 1 kHz that is a decay rate of 1e-6 1/s
#: (a time constant of eleven days), far below anything physical and far above the eigenvalue round-off
#: (~1e-13 for these matrices), so round-off never decides the verdict.
TOL = 1e-9
DELAY_CAP = 50
"""Largest delay [samples] the delay-margin search tries."""
R_SEARCH = (0.05, 20.0)
"""Interval of the plant input-gain factor r searched for the b/b_hat range."""
_R_STEP = 1.25  # geometric grid from r = 1 outwards; the first failure is refined by bisection
_BISECT_RATIO = 1.0 + 1e-4
_G_MIN = 1e-2  # [1/s] least relay-equivalent gain scanned (phi = 0)
_G_MAX_H = 100.0  # most: 100/h, beyond every sampled loop's limit (s_k+1 ~ (1 - g h) s_k)
_G_PER_DECADE = 10  # gain bands narrower than a factor 10^0.1 = 1.26 can be missed


def linear_plant(model: ArmModel, h: float) -> tuple[Array, Array]:
    """(Ad, Bd): exact ZOH over h [s] of the arm linearised at rest (:meth:`ArmModel.linear_at_rest`), for
    the state x = [q, dq] and the hub torque."""
    A, G = model.linear_at_rest()
    return zoh(A, G[:, 0], h)


def eso_map(eso: ESO, n: int) -> tuple[tuple[Array, Array, Array], Array]:
    """((Ao, Ly, Bu), P): ESO.update(y_k, u_k-1, q_k, dq_k) as z_k = Ao z_k-1 + Ly x_k + Bu u_k-1, and the
    estimate (x1_hat, x2_hat, f_hat) = P z_k, for an arm of n coordinates (x = [q, dq]).

    The update predicts zbar = Phi z + Gamma u and corrects z = zbar + Lc (y - zbar_1), so with C = [1, 0,
    0] Ao = (I - Lc C) Phi, Bu = (I - Lc C) Gamma and Ly = Lc on q_r. With the modes' pull (observer_modes),
    z = [x1, x2, x3, p] with p_k = pull.x_k (Ly's last row) held over the next period like u / b0, and
    f_hat = x3 + p: P = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1]].
    """
    phi, gamma, lc = eso.discrete_model()
    correct = np.eye(3) - np.outer(lc, [1.0, 0.0, 0.0])
    pull = np.asarray(eso.pull)
    nz = 4 if pull.size else 3
    Ao, Ly, Bu, P = np.zeros((nz, nz)), np.zeros((nz, 2 * n)), np.zeros(nz), np.eye(3, nz)
    Ao[:3, :3], Bu[:3], Ly[:3, 0] = correct @ phi, correct @ gamma, lc
    if pull.size:
        Ao[:3, 3] = correct @ gamma / eso.b0
        Ly[3, 1:n], Ly[3, n + 1 :] = pull[: n - 1], pull[n - 1 :]
        P[2, 3] = 1.0
    return (Ao, Ly, Bu), P


@dataclass(frozen=True)
class LinearLaw:
    """The law at rest with zero reference: c = Kz.z + Kx.x + g (Sz.z + Sx.x), x = [q, dq].

    g is the gain of the robust ADRC's switching term (Ks/phi inside the boundary layer; swept for
    phi = 0); Sz, Sx are None for the other laws. ``relay_k`` is Ks when the switching is a relay
    (phi = 0, Ks > 0), ``lam`` the sliding-surface slope the relay treatment needs.
    """

    Kz: Array
    Kx: Array
    Sz: Array | None = None
    Sx: Array | None = None
    g: float = 0.0
    relay_k: float | None = None
    lam: float = 0.0

    def on(self, P: Array) -> LinearLaw:
        """The law on an observer state z whose estimate is (x1_hat, x2_hat, f_hat) = P z."""
        return dataclasses.replace(self, Kz=self.Kz @ P, Sz=None if self.Sz is None else self.Sz @ P)

    def gains(self, g: float | None = None) -> tuple[Array, Array]:
        """(Kz, Kx) with the switching gain g (default: the law's own)."""
        if self.Sz is None or self.Sx is None:
            return self.Kz, self.Kx
        g = self.g if g is None else g
        return self.Kz + g * self.Sz, self.Kx + g * self.Sx


def linear_law(law: str, params: dict[str, Any], model: ArmModel) -> LinearLaw:
    """Linearise :mod:`flexlink.control.laws` ``law`` (validated ``params``) at rest, reference 0.

    With m = ArmModel.coupling (M_rf/I_t) and the measured modal coordinates (ModalDamping):
    robust ADRC  s = x2 + lam x1 - kf m.q_f, u_hat = -x3 - lam x2 + kf m.dq_f, tau = (u_hat - g s)/b_hat;
    LADRC        s = x2 + wc/2 x1 - kf m.q_f, u0 = -2 wc s + kf m.dq_f,      tau = (u0 - x3)/b0;
    computed torque  tau = M_r*(0) (-Kp q_r - Kd dq_r) + h_r, h_r = -w.(K_ff q_f + D_ff dq_f),
    w = M_ff^-1 M_rf: the linear part of ArmModel.hub_dynamics (eq. 10; M_r*(q_f) u is u M_r*(0) to first
    order). The ESO estimates enter only the ADRC laws.
    """
    n = model.n
    m = np.asarray(model.coupling)
    Kz, Kx = np.zeros(3), np.zeros(2 * n)
    if law == "robust_adrc":
        inv_b, lam, kf = 1.0 / b_hat(params["b_min"], params["b_max"]), params["lam"], params["kf"]
        Kz[:] = np.array([0.0, -lam, -1.0]) * inv_b
        Kx[n + 1 :] = kf * m * inv_b
        Sz, Sx = -np.array([lam, 1.0, 0.0]) * inv_b, np.zeros(2 * n)
        Sx[1:n] = kf * m * inv_b
        Ks, phi = params["Ks"], params["phi"]
        if phi > 0.0:
            return LinearLaw(Kz, Kx, Sz, Sx, g=Ks / phi, lam=lam)
        # phi = 0 with Ks = 0: k sign(s) = (beta - 1)|u_hat| sign(s) is homogeneous of degree one, not
        # linearisable; like saturation it is left out, leaving g = 0
        return LinearLaw(Kz, Kx, Sz, Sx, g=0.0, relay_k=Ks if Ks > 0.0 else None, lam=lam)
    if law == "ladrc":
        wc, inv_b, kf = params["omega_c"], 1.0 / params["b0"], params["kf"]
        Kz[:] = np.array([-wc * wc, -2.0 * wc, -1.0]) * inv_b
        Kx[1:n] = 2.0 * wc * kf * m * inv_b
        Kx[n + 1 :] = kf * m * inv_b
        return LinearLaw(Kz, Kx)
    if law == "computed_torque":
        w = np.linalg.solve(model.M_ff, model.M_rf)
        Kx[0], Kx[n] = -model.M_r_star * params["Kp"], -model.M_r_star * params["Kd"]
        Kx[1:n], Kx[n + 1 :] = -w @ model.K_ff, -w @ model.D_ff
        return LinearLaw(Kz, Kx)
    raise ParameterError(f"law: no linearisation for {law!r}")


@dataclass(frozen=True)
class Loop:
    """The pieces of A_cl: linear plant, observer map (:func:`eso_map` or the state observer's; Ly on the
    measured hub angle, or a matrix on the whole measured state x) and law at period h [s]; :meth:`matrix`
    assembles them."""

    Ad: Array
    Bd: Array
    observer: tuple[Array, Array, Array]
    law: LinearLaw
    n: int
    h: float

    def matrix(self, delay: int = 0, r: float = 1.0, g: float | None = None) -> Array:
        """A_cl for the state S_k = [x_k, z_k-1, c_k-1, .., c_k-1-N] (size 2n + nz + N + 1, nz the
        observer's states).

        z_k = Ao z_k-1 + Ly x_k + Bu c_k-1-N; c_k = Kz.z_k + Kx.x_k; x_k+1 = Ad x_k + r Bd c_k-N.
        """
        nx, N = 2 * self.n, delay
        ao, _, bu = self.observer
        ly = self.measured()
        nz = len(ao)
        kz, kx = self.law.gains(g)
        dim = nx + nz + N + 1
        zrow = np.zeros((nz, dim))
        zrow[:, nx : nx + nz] = ao
        zrow[:, nx + nz + N] += bu
        zrow[:, :nx] += ly
        crow = kz @ zrow
        crow[:nx] += kx
        applied = crow if N == 0 else np.eye(dim)[nx + nz + N - 1]
        A = np.zeros((dim, dim))
        A[:nx, :nx] = self.Ad
        A[:nx] += r * np.outer(self.Bd, applied)
        A[nx : nx + nz] = zrow
        A[nx + nz] = crow
        A[nx + nz + 1 :, nx + nz : nx + nz + N] = np.eye(N)
        return A

    def measured(self) -> Array:
        """Ly as a matrix on x (nz x 2n): a vector Ly reads the hub angle, x[0]."""
        ly = np.asarray(self.observer[1], dtype=float)
        if ly.ndim == 2 and ly.shape[1] == 2 * self.n:
            return ly
        full = np.zeros((len(ly), 2 * self.n))
        full[:, 0] = ly.reshape(len(ly))  # a vector or a column (the Kalman gain's)
        return full

    def labels(self, delay: int) -> list[str]:
        """The group of every state of :meth:`matrix`: hub, mode1.., eso, command (c_k-1 .. c_k-1-N).
        Computed torque's estimate of [q, dq] counts with the coordinate it estimates."""
        modes = [f"mode{i}" for i in range(1, self.n)]
        state = ["hub", *modes, "hub", *modes]
        observer = state if len(self.observer[0]) == len(state) else ["eso"] * len(self.observer[0])
        return [*state, *observer] + ["command"] * (delay + 1)


def build_loop(config: RunConfig) -> Loop:
    """The loop of a validated run configuration (arm, law, ESO omega0 and b0, period sim['h'])."""
    truth = ArmModel(config.arm)
    model = config.belief(truth)  # the laws' and observers' (model.*: another arm than the plant's)
    h = config.sim["h"]
    Ad, Bd = linear_plant(truth, h)
    law = linear_law(config.law, config.law_params, model)
    if config.law == "computed_torque":  # on its own estimate of [q, dq]: the gains act on the observer
        observer = StateObserver(model, h).estimator_map()
        return Loop(Ad, Bd, observer, LinearLaw(law.Kx, np.zeros_like(law.Kx)), model.n, h)
    eso = ESO(config.eso["omega0"], config.eso["b0"], h,
              pull=modal_pull(model, config.eso["observer_modes"], config.eso["pull_gain"]))
    observer, P = eso_map(eso, model.n)
    return Loop(Ad, Bd, observer, law.on(P), model.n, h)


def spectral_radius(A: Array) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _bisect(ok: Callable[[float], bool], good: float, bad: float) -> float:
    """The boundary between ``good`` (ok) and ``bad`` (not ok), on a log scale; returns the good side."""
    while max(good, bad) / min(good, bad) > _BISECT_RATIO:
        mid = math.sqrt(good * bad)
        good, bad = (mid, bad) if ok(mid) else (good, mid)
    return good


@dataclass(frozen=True)
class Pole:
    """One closed-loop pole: z, |z|, the equivalent continuous pole s = ln(z)/h as natural frequency
    omega_n = |s| [rad/s] and damping ratio -Re(s)/|s| (None for |z| <= TOL and z = 1), the state group
    with the largest participation factor, and a note (integrator, outside the unit circle, deadbeat)."""

    z: complex
    magnitude: float
    frequency: float | None
    damping: float | None
    dominant: str
    note: str

    def to_json(self) -> dict[str, Any]:
        return {
            "z_real": self.z.real,
            "z_imag": self.z.imag,
            "magnitude": self.magnitude,
            "frequency_rad_s": self.frequency,
            "damping": self.damping,
            "dominant": self.dominant,
            "note": self.note,
        }


def poles(A: Array, h: float, labels: list[str]) -> list[Pole]:
    """Every eigenvalue of A as a :class:`Pole`, largest |z| first.

    Dominant group: participation factors p_ij = |l_ij r_ij| / |l_j . r_j| (left and right eigenvectors),
    dimensionless and independent of the states' units, summed per group of ``labels``.
    """
    z, vl, vr = scipy.linalg.eig(A, left=True, right=True)
    weight = np.abs(vl.conj() * vr)
    weight /= np.maximum(np.abs(np.sum(vl.conj() * vr, axis=0)), 1e-300)
    groups = list(dict.fromkeys(labels))
    index = np.array([groups.index(lab) for lab in labels])
    out = []
    for j in np.argsort(-np.abs(z), kind="stable"):
        zj, mag = complex(z[j]), float(abs(z[j]))
        share = np.bincount(index, weights=weight[:, j], minlength=len(groups))
        freq: float | None = None
        damping: float | None = None
        if abs(zj - 1.0) <= TOL:
            note, freq = "integrator (z = 1)", 0.0
        elif mag <= TOL:
            note = "deadbeat (z = 0)"
        else:
            s = complex(np.log(zj)) / h
            freq, damping = abs(s), -s.real / abs(s)
            note = "UNSTABLE" if mag > 1.0 + TOL else ("on the unit circle" if mag >= 1.0 - TOL else "")
        out.append(Pole(zj, mag, freq, damping, groups[int(np.argmax(share))], note))
    return out


@dataclass(frozen=True)
class Relay:
    """The sign law (phi = 0) through describing functions; see :func:`relay_gain`.

    g_eval: the linear gain the verdict uses [1/s]; chatter_gain g_c: the largest gain the sampled loop
    tolerates [1/s] (None: none); the predicted limit cycle: |s| amplitude [rad/s], frequency [rad/s] and
    the state group of its pole (None if the loop is stable up to the largest gain scanned);
    attraction_amplitude: the describing function says perturbations of |s| up to it decay onto the limit
    cycle (None: every amplitude down to the least gain scanned).
    """

    g_eval: float
    chatter_gain: float | None
    chatter_amplitude: float | None
    chatter_frequency: float | None
    chatter_dominant: str | None
    attraction_amplitude: float | None

    @property
    def vibrates(self) -> bool:
        """True when the limit cycle is a vibration of the link rather than the relay's chatter."""
        return self.chatter_dominant is not None and self.chatter_dominant.startswith("mode")


def relay_gain(loop: Loop, delay: int, r: float) -> Relay:
    """Describing-function treatment of the sign law (phi = 0): the linear gain that stands for the relay.

    A relay of height k (= Ks at rest) driven by a sinusoid of amplitude A acts as the gain
    N(A) = 4k/(pi A), which takes every value in (0, inf); in a sampled loop it cannot be arbitrarily
    high: above some g_c the loop with sign(s) replaced by g s is unstable. The largest stable gain g_c
    (scanned on a log grid over [1e-2, 100/h] 1/s, refined by bisection) predicts the limit cycle where
    N(A) = g_c: |s| amplitude A_c = 4k/(pi g_c) at the frequency of the crossing pole, or exactly k/g_c
    when it crosses at z = -1 (s alternating +-A_c each sample, the relay's gain is k/A_c). It is the
    relay's chatter unless the crossing pole belongs to a flexible mode (then the link vibrates and the
    verdict is unstable). A slow perturbation riding on the chatter sees the incremental (dual-input)
    describing-function gain 2k/(pi A_c) = g_c/2 (Gelb & Vander Velde 1968), so the poles are those at
        g_eval = max(g_c/2, lam),
    never below the balanced boundary layer k/phi = lam (Slotine & Li 1991, §7.2): a loop that cannot
    sustain that gain does not slide, and g_eval = lam then lies above g_c, where the poles show why.
    """
    k, lam = loop.law.relay_k, loop.law.lam
    assert k is not None

    def stable(g: float) -> bool:
        return spectral_radius(loop.matrix(delay, r, g)) < 1.0 - TOL

    g_max = _G_MAX_H / loop.h
    grid = np.geomspace(_G_MIN, g_max, int(round(_G_PER_DECADE * math.log10(g_max / _G_MIN))) + 1)
    flags = [stable(float(g)) for g in grid]
    if not any(flags):
        return Relay(lam, None, None, None, None, None)
    top = max(i for i, f in enumerate(flags) if f)
    amp = freq = dominant = None
    if top == len(grid) - 1:
        g_c = float(grid[-1])
    else:
        g_c = _bisect(stable, float(grid[top]), float(grid[top + 1]))
        crossing = poles(loop.matrix(delay, r, g_c * _BISECT_RATIO**2), loop.h, loop.labels(delay))[0]
        z, dominant = crossing.z, crossing.dominant
        freq = abs(float(np.angle(z))) / loop.h
        amp = k / g_c if z.imag == 0.0 and z.real < 0.0 else 4.0 * k / (math.pi * g_c)
    below = [i for i in range(top) if not flags[i]]
    g_a = _bisect(stable, float(grid[below[-1] + 1]), float(grid[below[-1]])) if below else None
    reach = None if g_a is None else 4.0 * k / (math.pi * g_a)
    return Relay(max(g_c / 2.0, lam), g_c, amp, freq, dominant, reach)


def _assess(loop: Loop, delay: int, r: float) -> tuple[Array, Relay | None, bool]:
    """(A_cl, relay analysis or None, verdict): A_cl at the law's switching gain, or at the relay's g_eval.

    The verdict rule: spectral radius < 1 - TOL, and for the relay a limit cycle that is not a vibration.
    """
    relay = relay_gain(loop, delay, r) if loop.law.relay_k is not None else None
    A = loop.matrix(delay, r, None if relay is None else relay.g_eval)
    return A, relay, spectral_radius(A) < 1.0 - TOL and not (relay is not None and relay.vibrates)


def _edge(ok: Callable[[float], bool], limit: float) -> float:
    """From r = 1 (ok) towards ``limit``: the last r of the connected ok interval (``limit`` if all ok)."""
    step = _R_STEP if limit > 1.0 else 1.0 / _R_STEP
    r = 1.0
    while r != limit:
        nxt = min(r * step, limit) if limit > 1.0 else max(r * step, limit)
        if not ok(nxt):
            return _bisect(ok, r, nxt)
        r = nxt
    return limit


def _verdict(rho: float, pole_list: list[Pole], relay: Relay | None) -> str:
    if rho > 1.0 + TOL:
        out = [p for p in pole_list if p.magnitude > 1.0 + TOL]
        worst = out[0]
        where = "" if worst.frequency is None else f" at {worst.frequency:.4g} rad/s"
        return (
            f"unstable: {len(out)} pole(s) outside the unit circle, worst |z| = {worst.magnitude:.9f} "
            f"({worst.dominant}{where})"
        )
    if rho >= 1.0 - TOL:
        if any(p.note.startswith("integrator") for p in pole_list):
            return (
                "marginal: an integrator at z = 1: the law has no position feedback at rest, "
                "the hub angle is not regulated"
            )
        return "marginal: a pole on the unit circle, not asymptotically stable"
    if relay is not None and relay.vibrates:
        return (
            f"unstable: the relay's limit cycle is a vibration of {relay.chatter_dominant} "
            f"(|s| ~ {relay.chatter_amplitude:.3g} rad/s at {relay.chatter_frequency:.4g} rad/s)"
        )
    if relay is not None:
        return "stable (relay): every pole inside the unit circle at g_eval, the limit cycle is chatter"
    return "stable: every pole inside the unit circle"


@dataclass(frozen=True)
class Certificate:
    """Result of :func:`certify`; ``to_json`` gives the `flexlink stability --json` object."""

    law: str
    preset: str
    parameters: dict[str, Any]
    delay: int
    h: float
    poles: list[Pole]
    spectral_radius: float
    stable: bool
    verdict: str
    delay_margin: int | None
    b_hat: float
    b_model: float
    b_ratio_range: tuple[float, float] | None
    relay: Relay | None
    noise: EncoderNoise | None  # None: not stable, no stationary response

    @property
    def b_ratio_search(self) -> tuple[float, float]:
        """The searched interval of b/b_hat (the model's b/b_hat times R_SEARCH)."""
        nominal = self.b_model / self.b_hat
        return R_SEARCH[0] * nominal, R_SEARCH[1] * nominal

    def to_json(self) -> dict[str, Any]:
        return {
            "law": self.law,
            "preset": self.preset,
            "parameters": self.parameters,
            "delay_samples": self.delay,
            "stable": self.stable,
            "verdict": self.verdict,
            "spectral_radius": self.spectral_radius,
            "delay_margin_samples": self.delay_margin,
            "delay_margin_cap": DELAY_CAP,
            "b_hat": self.b_hat,
            "b_model": self.b_model,
            "b_ratio_range": None if self.b_ratio_range is None else list(self.b_ratio_range),
            "b_ratio_search": list(self.b_ratio_search),
            "relay": None if self.relay is None else asdict(self.relay),
            "encoder_noise": None if self.noise is None else asdict(self.noise),
            "poles": [p.to_json() for p in self.poles],
        }

    def table(self) -> str:
        """The human-readable report: one row per pole (conjugate pairs once, as +-), then the summary."""
        lines = [
            f"{self.law} ({self.preset} set), h = {self.h * 1e3:g} ms, delay {self.delay} sample(s); "
            "linearised at rest, saturation ignored",
            f"{'|z|':>12} {'z':>26} {'rad/s':>10} {'Hz':>8} {'damping':>9}  {'dominant':<8} note",
        ]
        for p in self.poles:
            if p.z.imag < 0.0:
                continue  # printed with its conjugate
            re = p.z.real if abs(p.z.real) >= 5e-7 else 0.0  # no "-0.000000"
            z = f"{re:.6f} +- {p.z.imag:.6f}j" if p.z.imag > 0.0 else f"{re:.6f}"
            freq = "-" if p.frequency is None else f"{p.frequency:.3f}"
            hz = "-" if p.frequency is None else f"{p.frequency / (2 * math.pi):.3f}"
            damping = "-" if p.damping is None else f"{p.damping:.5f}"
            row = f"{p.magnitude:12.9f} {z:>26} {freq:>10} {hz:>8} {damping:>9}  {p.dominant:<8} {p.note}"
            lines.append(row.rstrip())
        if self.relay is not None:
            lines.append(_relay_line(self.relay))
        lines.append(f"spectral radius: {self.spectral_radius:.9f}")
        if self.delay_margin is None:
            lines.append("delay margin: none (not stable without extra delay)")
        else:
            capped = " (the search cap)" if self.delay_margin == DELAY_CAP else ""
            lines.append(
                f"delay margin: {self.delay_margin} samples ({self.delay_margin * self.h * 1e3:g} ms): "
                f"stable for every delay 0..{self.delay_margin}{capped}"
            )
        lo, hi = self.b_ratio_search
        nominal = f"model b = {self.b_model:.6g}, b_hat = {self.b_hat:.6g}"
        if self.b_ratio_range is None:
            lines.append(f"b/b_hat range: none ({nominal})")
        else:
            a, b = self.b_ratio_range
            lines.append(
                f"b/b_hat range: [{a:.4g}, {b:.4g}] around {self.b_model / self.b_hat:.4g} ({nominal}; "
                f"searched [{lo:.3g}, {hi:.3g}])"
            )
        if self.noise is not None:
            n = self.noise
            lines.append(
                f"encoder noise ({n.counts} counts, white, step^2/12): torque RMS {n.torque_rms:.3g} N m, "
                f"change per sample RMS {n.torque_change_rms:.3g} N m, "
                f"hub angle RMS {n.hub_rms * 1e3:.3g} mrad"
            )
        lines.append(f"verdict: {self.verdict}")
        return "\n".join(lines)


def _relay_line(relay: Relay) -> str:
    if relay.chatter_gain is None:
        return f"relay (phi = 0): unstable at every equivalent gain; poles at g = lam = {relay.g_eval:g} 1/s"
    text = (
        f"relay (phi = 0): poles at g_eval = {relay.g_eval:.4g} 1/s; largest stable gain "
        f"g_c = {relay.chatter_gain:.4g} 1/s"
    )
    if relay.chatter_amplitude is not None and relay.chatter_frequency is not None:
        text += (
            f"; limit cycle |s| ~ {relay.chatter_amplitude:.3g} rad/s at {relay.chatter_frequency:.4g} rad/s "
            f"({relay.chatter_dominant})"
        )
    if relay.attraction_amplitude is not None:
        text += f"; it attracts perturbations of |s| up to {relay.attraction_amplitude:.3g} rad/s"
    return text


def certify(config: RunConfig, delay: int = 0) -> Certificate:
    """Stability certificate of the loop of ``config`` with ``delay`` extra samples of computation delay.

    Verdict: stable iff the spectral radius of A_cl is below 1 - TOL (poles within TOL of the unit circle
    are reported as marginal; phi = 0 see :func:`relay_gain`). Delay margin: the largest N <= DELAY_CAP
    such that every delay 0..N is stable (None if delay 0 is not). b/b_hat range: with the torque entering
    the plant scaled by r, the connected interval of stable r around 1 within R_SEARCH, at ``delay``,
    reported as b/b_hat = r b_model/b_hat (b_model = 1/M_r* of the arm, b_hat = the ESO's b0; None if
    r = 1 is not stable). Encoder noise: :func:`encoder_noise` at ``delay`` for the run's encoder_counts
    (the SRV02's 4096 when the run measures exactly). Raises ParameterError for a bad delay.
    """
    if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= 1000:
        raise ParameterError(f"delay: must be an integer number of samples in 0..1000, got {delay!r}")
    loop = build_loop(config)
    A, relay, stable = _assess(loop, delay, 1.0)
    counts = config.sim["encoder_counts"] or SRV02_COUNTS
    noise = encoder_noise(loop, delay, counts, None if relay is None else relay.g_eval) if stable else None
    rho = spectral_radius(A)
    pole_list = poles(A, loop.h, loop.labels(delay))
    margin = None
    for n in range(DELAY_CAP + 1):
        if not _assess(loop, n, 1.0)[2]:
            break
        margin = n
    model_b, b_hat_eso = ArmModel(config.arm).b, config.eso["b0"]
    b_range = None
    if stable:

        def ok(r: float) -> bool:
            return _assess(loop, delay, r)[2]

        nominal = model_b / b_hat_eso
        b_range = (_edge(ok, R_SEARCH[0]) * nominal, _edge(ok, R_SEARCH[1]) * nominal)
    return Certificate(
        law=config.law,
        preset=config.preset,
        parameters={
            "law": config.law_params,
            "eso": {"omega0": config.eso["omega0"], "b0": b_hat_eso},
            "arm": asdict(config.arm),
            "model": dict(config.model),  # model.* the laws and observers believe, where not the arm
            "h": loop.h,
        },
        delay=delay,
        h=loop.h,
        poles=pole_list,
        spectral_radius=rho,
        stable=stable,
        verdict=_verdict(rho, pole_list, relay),
        delay_margin=margin,
        b_hat=b_hat_eso,
        b_model=model_b,
        b_ratio_range=b_range,
        relay=relay,
        noise=noise,
    )

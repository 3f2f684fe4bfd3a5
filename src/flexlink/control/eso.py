"""Linear extended state observer (ESO) of eqs. (15)-(19), discretized exactly for a sampled controller.

Extended hub model (eq. 13 with the DESIGN §3 correction to eq. 15): x1 = q_r, x2 = dq_r, x3 = f (total
disturbance), dx1 = x2, dx2 = x3 + b0 u, dx3 = h. The observer uses the *known* nominal gain b0 (= b_hat);
the printed eq. (15) writes the unknown true b, which the observer cannot know: the mismatch (b - b0) u
is then simply part of the estimated total disturbance.

Beyond the paper (``observer_modes``, issue 19): the link's elastic pull on the hub, p = p_q.q_f + p_dq.dq_f
at rest (:attr:`flexlink.model.arm.ArmModel.hub_pull`), is the large fast part of f. The paper's ESO must
track it in x3, so omega0 must be high, and at 250 rad/s the ESO differentiates the encoder's quantisation:
on the SRV02's 4096 counts the default set's torque changed by 0.5 N m RMS per sample. With the pull of the
lowest ``observer_modes`` modes computed from the measured modal state (joint_states: the plant's, or the
bridge's modal observer) and fed to the prediction as a known acceleration held over the period (exact
ZOH: Gamma / b0, as for u), x3 = d carries only what the model misses (friction, payload and model error,
the other modes) and omega0 can be low; the laws get f_hat = d_hat + p_k, the same total disturbance.
Only the first mode by default: cancelling the second's (77 rad/s on Table I) pull a period late left
that mode undamped for b/b_hat > 1.05 (flexlink stability).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from flexlink.control.presets import DEFAULT
from flexlink.errors import ControlError, ParameterError
from flexlink.params import ParamSpec

if TYPE_CHECKING:
    from flexlink.model.arm import ArmModel

ESO_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("omega0", DEFAULT["omega0"], "observer bandwidth: triple pole at -omega0 (eq. 19); the "
              "default set's, with the modes' pull (the paper's Section 4: 250, without)", "rad/s", low=0.0,
              low_open=True),
    ParamSpec("b0", math.sqrt(DEFAULT["b_min"] * DEFAULT["b_max"]), "nominal input gain b_hat = 1/M_r* used "
              "by the observer; default: b_hat = sqrt(b_min b_max) of the default set",
              "rad/(N m s^2)", low=0.0, low_open=True),
    ParamSpec("h", 1e-3, "sample period (1 kHz control)", "s", low=0.0, low_open=True),
    ParamSpec("observer_modes", DEFAULT["observer_modes"], "modes whose pull on the hub the observer "
              "computes from the measured modal state, with the arm model, instead of estimating it in f (0: "
              "the paper's ESO)", "", low=0, high=4),
    ParamSpec("pull_gain", DEFAULT["pull_gain"], "the modelled pull scaled by this (observer_modes > 0): "
              "above 1 designs it for a link stiffer than its model (the pull is proportional to EI)", "",
              low=0.0, high=3.0),
)
_SPEC = {spec.name: spec for spec in ESO_PARAMS}


def continuous_eso_rhs(z: Sequence[float], y: float, u: float, omega0: float, b0: float) -> np.ndarray:
    """Right-hand side of the continuous linear ESO, eq. (15) with g_i(e1) = alpha_i e1 (eqs. 17, 19).

    e1 = z1 - y (the paper's x1_hat - x1); alpha = [3 omega0, 3 omega0^2, omega0^3]; b0 replaces the
    printed b (DESIGN §3). Returns dz/dt as an array of shape (3,).
    """
    e1 = z[0] - y
    return np.array([
        z[1] - 3.0 * omega0 * e1,
        z[2] - 3.0 * omega0**2 * e1 + b0 * u,
        -(omega0**3) * e1,
    ])


def _discretize(omega0: float, b0: float, h: float) -> tuple[float, float, float, float, float, float, float]:
    """(p01, p02, g0, g1, l0, l1, l2): the entries of Phi and Gamma of the zero-order-hold extended plant
    that are not 0 or 1 (Phi[1, 2] = Phi[0, 1]), and the current-observer gain Lc, for the period ``h``.

    A is the chain of integrators (nilpotent, A^3 = 0), so Phi = expm(A h) = I + A h + A^2 h^2/2, i.e.
    p01 = h, p02 = h^2/2, and Gamma = int_0^h expm(A s) ds B = [b0 h^2/2, b0 h, 0] with B = [0, b0, 0].
    The estimation error obeys e_k+1 = (I - Lc C) Phi e_k, a prediction-observer problem for the pair
    (Phi, H = C Phi); Ackermann's formula with the characteristic polynomial (z - beta)^3, beta =
    exp(-omega0 h) (the exact image of the continuous triple pole -omega0), gives the closed form of
    Miklosovic, Radke & Gao, "Discrete implementation and generalization of the extended state observer",
    ACC 2006: Lc = [1 - beta^3, 3 (1 - beta)^2 (1 + beta) / (2 h), (1 - beta)^3 / h^2].
    tests/unit/test_eso.py derives Phi, Gamma (Van Loan's expm) and Lc (Ackermann) numerically and
    compares. A closed form, not expm: a gap of a new length is discretized inside the loop's sample.
    """
    beta = math.exp(-omega0 * h)
    return (h, 0.5 * h * h, 0.5 * b0 * h * h, b0 * h,
            1.0 - beta**3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / h, (1.0 - beta) ** 3 / (h * h))


def _check_pull(pull: Sequence[float]) -> tuple[float, ...]:
    try:
        values = tuple(float(c) for c in pull)
    except (TypeError, ValueError):
        values = (math.nan,)
    if len(values) % 2 or not all(math.isfinite(c) for c in values):
        raise ParameterError(f"ESO pull: expected finite coefficients over [q_f, dq_f], got {pull!r}")
    return values if any(values) else ()


_Terms = tuple[int, tuple[tuple[bool, int, float], ...]]


def _terms(pull: tuple[float, ...]) -> _Terms:
    """``pull`` as (coordinates per sample, its nonzero coefficients as (of dq, index, coefficient)): the
    per-sample product visits only the modes the observer computes (one of two by default)."""
    m = len(pull) // 2
    return m + 1, tuple((i >= m, 1 + i % m, c) for i, c in enumerate(pull) if c)


def _pull_of(terms: _Terms, q: Sequence[float] | None, dq: Sequence[float] | None) -> float:
    """pull . [q_f, dq_f] of a sample's measured coordinates q and rates dq (q_r first in both)."""
    n, nonzero = terms
    p = math.nan
    try:
        if len(q) == len(dq) == n:
            p = 0.0
            for of_dq, i, c in nonzero:
                p += c * (dq[i] if of_dq else q[i])
        ok = math.isfinite(p + sum(q) + sum(dq))  # a NaN anywhere in the sample, used or not, is refused
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ControlError(f"ESO.update: the modes' pull needs the sample's finite coordinates q and rates "
                           f"dq ({n} each), got q={q!r}, dq={dq!r}")
    return p


def modal_pull(model: ArmModel, modes: int, gain: float = 1.0) -> tuple[float, ...]:
    """The ESO's ``pull`` for ``observer_modes`` = ``modes``: ``gain`` times the hub-pull coefficients of
    the lowest ``modes`` modes of ``model`` (:attr:`~flexlink.model.arm.ArmModel.hub_pull`), zero for the
    others.

    ``gain`` (``pull_gain``): the stiffness part of the pull is proportional to EI (the mode shapes of the
    normalised beam do not depend on it), so a gain g is the pull of a link g times as stiff as the model.
    The loop tolerates a link softer than its model far better than a stiffer one: with the model's own
    pull (g = 1) the quiet observer set loses mode 1 at EI +20 % (it grows at 0.15 1/s) while EI -20 % keeps
    a delay margin of 9 samples; designed for the stiff end (g = 1.2) it is stable from EI -20 % to +20 %
    with a delay margin of 9-10 samples (`flexlink stability`, docs/stability.md)."""
    if not 0 <= modes < model.n:
        raise ParameterError(f"observer_modes: the arm model has {model.n - 1} modes, got {modes}")
    gain = float(_SPEC["pull_gain"].check(gain))
    p_q, p_dq = model.hub_pull
    return tuple(gain * c if i % (model.n - 1) < modes else 0.0 for i, c in enumerate((*p_q, *p_dq)))


class ESO:
    """Discrete linear ESO: zero-order-hold extended plant, current-observer (predict, then correct) form.

    Per sample k: zbar = Phi z + Gamma u_prev (u_prev: the *applied*, saturated torque held over the last
    period), then z = zbar + Lc (y_k - zbar1). The error dynamics (I - Lc C) Phi have a triple eigenvalue
    at exp(-omega0 h), so the observer matches the continuous one of eqs. (15)-(19) as h -> 0 (its gains
    tend to alpha h). ``update`` is plain float arithmetic on the non-trivial entries of Phi, Gamma
    (A is nilpotent, so Phi is unit upper triangular and Gamma[2] = 0): a 3-state numpy product costs
    more in call overhead than the arithmetic itself.

    Parameters: omega0 [rad/s] > 0, b0 [rad/(N m s^2)] > 0, h [s] > 0 (see ESO_PARAMS), x1 the initial
    hub angle [rad] (start at the measured angle to avoid a startup transient), ``pull`` the coefficients of
    the modes' pull on the hub over [q_f, dq_f] (:func:`modal_pull`; empty: the paper's ESO).
    """

    __slots__ = ("_omega0", "_b0", "_h", "_one", "_gaps", "_x1", "_x2", "_x3", "_pull", "_terms", "_p", "_m")

    def __init__(self, omega0: float, b0: float, h: float, x1: float = 0.0,
                 pull: Sequence[float] = ()) -> None:
        self._h = float(_SPEC["h"].check(h))
        self._set_gains(float(_SPEC["omega0"].check(omega0)), float(_SPEC["b0"].check(b0)))
        self._pull = _check_pull(pull)
        self._terms = _terms(self._pull)
        self.reset(x1)

    def _set_gains(self, omega0: float, b0: float) -> None:
        self._omega0, self._b0 = omega0, b0
        self._one = _discretize(omega0, b0, self._h)
        self._gaps: dict[int, tuple[float, ...]] = {}  # periods -> the gap's discretisation

    def update(self, y: float, u_prev: float, periods: int = 1, q: Sequence[float] | None = None,
               dq: Sequence[float] | None = None) -> tuple[float, float, float]:
        """Advance to the new measurement ``y`` = q_r(t_k) [rad], ``periods`` sample periods after the
        last one, with the torque ``u_prev`` [N m] held over them (the plant's zero-order hold). Returns
        (x1_hat, x2_hat, f_hat). Non-finite inputs raise ControlError and leave the state unchanged.
        With a ``pull``, ``q`` and ``dq`` are the measured generalised coordinates and rates of this
        sample (the modal ones are used): the pull p_k enters the next prediction, held, and f_hat =
        x3 + p_k.

        After a gap (periods > 1: samples lost or not published) the gap is one long sample: Phi, Gamma
        and the current-observer gain of ``periods * h``, whose error dynamics have their triple pole at
        exp(-omega0 periods h) (:func:`_discretize`). Predicting over the gap and correcting with the
        one-period gain would not be: (I - Lc C) Phi^n leaves the unit circle for gaps of a few tens of
        periods (the bridge's observer met the same with its Kalman gain)."""
        try:
            ok = math.isfinite(y) and math.isfinite(u_prev)
        except TypeError:
            ok = False
        if not ok:
            raise ControlError(f"ESO.update: y and u_prev must be finite numbers, got y={y!r}, "
                               f"u_prev={u_prev!r}")
        # the paper's ESO only keeps the sample's q, dq (a later pull starts bumplessly from them)
        p = _pull_of(self._terms, q, dq) if self._pull else 0.0
        p01, p02, g0, g1, l0, l1, l2 = self._one if periods == 1 else self._gap(periods)
        x2, x3 = self._x2, self._x3
        # the last sample's pull held over the period as an acceleration: Gamma / b0 (None: just started)
        u = u_prev + (p if self._p is None else self._p) / self._b0
        p1 = self._x1 + p01 * x2 + p02 * x3 + g0 * u
        p2 = x2 + p01 * x3 + g1 * u
        r = y - p1
        self._x1 = x1 = p1 + l0 * r
        self._x2 = x2 = p2 + l1 * r
        self._x3 = x3 = x3 + l2 * r
        self._p = p if self._pull else None
        self._m = (q, dq)
        return x1, x2, x3 + p

    def _gap(self, periods: int) -> tuple[float, ...]:
        if not (isinstance(periods, int) and periods >= 1):
            raise ControlError(f"ESO.update: periods must be an integer >= 1, got {periods!r}")
        gains = self._gaps.get(periods)
        if gains is None:
            if len(self._gaps) > 64:  # gaps of many lengths: keep the cache bounded
                self._gaps.clear()
            gains = self._gaps[periods] = _discretize(self._omega0, self._b0, periods * self._h)
        return gains

    def retune(self, omega0: float | None = None, b0: float | None = None,
               pull: Sequence[float] | None = None) -> None:
        """Change omega0, b0 and/or the pull, keeping the state (bumpless: x1, x2 and f_hat continue; a new
        pull moves its change out of x3). Invalid values raise ParameterError and change nothing."""
        new_omega0 = self._omega0 if omega0 is None else float(_SPEC["omega0"].check(omega0))
        new_b0 = self._b0 if b0 is None else float(_SPEC["b0"].check(b0))
        new_pull = self._pull if pull is None else _check_pull(pull)
        if new_pull != self._pull:  # f_hat = x3 + p continues: the change of p at the last sample to x3
            try:
                new_p = _pull_of(_terms(new_pull), *self._m) if new_pull else None
            except ControlError:  # no sample with modal coordinates yet: the pull starts at the next one
                new_p = None
            self._x3 += (self._p or 0.0) - (new_p or 0.0)
            self._p = new_p
        self._set_gains(new_omega0, new_b0)
        self._pull = new_pull
        self._terms = _terms(new_pull)

    def reset(self, x1: float = 0.0, x2: float = 0.0, x3: float = 0.0) -> None:
        """Set the state to (x1 [rad], x2 [rad/s], x3 [rad/s^2]); non-finite values raise ControlError."""
        try:
            ok = all(math.isfinite(v) for v in (x1, x2, x3))
        except TypeError:
            ok = False
        if not ok:
            raise ControlError(f"ESO.reset: state must be finite numbers, got {(x1, x2, x3)!r}")
        self._x1, self._x2, self._x3 = float(x1), float(x2), float(x3)
        self._p: float | None = None  # the pull of the last sample (f_hat = x3 + p)
        self._m: tuple = (None, None)  # the last sample's measured q, dq

    @property
    def omega0(self) -> float:
        """Observer bandwidth [rad/s]."""
        return self._omega0

    @property
    def b0(self) -> float:
        """Nominal input gain used by the observer [rad/(N m s^2)]."""
        return self._b0

    @property
    def h(self) -> float:
        """Sample period [s]."""
        return self._h

    @property
    def state(self) -> tuple[float, float, float]:
        """Current estimate (x1_hat [rad], x2_hat [rad/s], f_hat [rad/s^2])."""
        return self._x1, self._x2, self._x3 + (self._p or 0.0)

    @property
    def pull(self) -> tuple[float, ...]:
        """The modes' pull coefficients over [q_f, dq_f] (empty: the paper's ESO)."""
        return self._pull

    @property
    def gains(self) -> tuple[float, float, float]:
        """Current-observer gain Lc (dimensionless, 1/s, 1/s^2)."""
        return self._one[4:]

    def discrete_model(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi, Gamma, Lc): the ZOH extended plant and the observer gain (shapes 3x3, 3, 3), new arrays."""
        p01, p02, g0, g1 = self._one[:4]
        phi = np.array([[1.0, p01, p02], [0.0, 1.0, p01], [0.0, 0.0, 1.0]])
        return phi, np.array([g0, g1, 0.0]), np.array(self.gains)

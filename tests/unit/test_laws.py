"""Control laws: corrected robust ADRC (Lyapunov decrease, robustness over A2), Remark 1, the printed
eq. (24) and eq. (28) defects, LADRC, saturation and parameter handling.

Closed-loop tests use an independent plant: ddq = f(t) + b u with a smooth bounded f, integrated with RK4
(four substeps per 1 ms period, torque held), controlled at 1 kHz through the real discrete ESO.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from flexlink.control import (
    ESO,
    LADRC,
    ComputedTorque,
    ControlOutput,
    RobustADRC,
    b_hat,
    beta,
    eq26_min_Ks,
    make_law,
    satisfies_a2,
)
from flexlink.control.eso import ESO_PARAMS
from flexlink.control.presets import DEFAULT, PAPER
from flexlink.errors import ControlError, ParameterError
from flexlink.model.arm import ArmModel, ArmParameters
from flexlink.trajectory import Quintic, RefSample, Sine

COUPLING = ArmModel(ArmParameters.from_values()).coupling  # m = M_rf / I_t of the Table I arm

H = 1e-3
ESO_NAMES = {spec.name for spec in ESO_PARAMS}  # a preset's observer entries, not the law's
B_MIN, B_MAX = 4.0 / 3.0, 3.0  # b_hat = 2, beta = 1.5
B_HAT, BETA = 2.0, 1.5


def disturbance(t: float) -> float:
    """Smooth bounded f(t) [rad/s^2]: |f| <= 3, |df/dt| <= 11."""
    return 2.0 * math.sin(3.0 * t) + math.cos(5.0 * t)


def rk4_step(q: float, dq: float, t: float, u: float, acc: Callable[[float, float, float, float], float],
             n: int = 4) -> tuple[float, float]:
    dt = H / n
    for _ in range(n):
        k1q, k1v = dq, acc(t, q, dq, u)
        k2q, k2v = dq + 0.5 * dt * k1v, acc(t + 0.5 * dt, q + 0.5 * dt * k1q, dq + 0.5 * dt * k1v, u)
        k3q, k3v = dq + 0.5 * dt * k2v, acc(t + 0.5 * dt, q + 0.5 * dt * k2q, dq + 0.5 * dt * k2v, u)
        k4q, k4v = dq + dt * k3v, acc(t + dt, q + dt * k3q, dq + dt * k3v, u)
        q += dt / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        dq += dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        t += dt
    return q, dq


def closed_loop(law, b: float, ref, duration: float, q0: float = 0.0) -> dict[str, np.ndarray]:
    """Run ESO + law on ddq = f(t) + b u; the ESO gets the applied torque of the last period."""
    eso = ESO(250.0, B_HAT, H, x1=q0)
    q, dq, tau = q0, 0.0, 0.0
    rows = []
    for k in range(int(round(duration / H))):
        t = k * H
        r = ref.sample(t)
        est = eso.update(q, tau)
        out = law.compute(r, est, (q,), (dq,))
        rows.append((t, q, r.position, out.s, out.lyapunov, out.u0, out.tau_unsaturated,
                     est[2] - disturbance(t)))
        tau = out.tau
        q, dq = rk4_step(q, dq, t, tau, lambda tt, _q, _dq, u: disturbance(tt) + b * u)
    names = ("t", "q", "q_d", "s", "V", "u0", "tau_u", "f_hat_error")
    return dict(zip(names, np.array(rows).T, strict=True))


def robust(**changes) -> RobustADRC:
    p = dict(Ks=5.0, lam=5.0, epsilon=0.2, b_min=B_MIN, b_max=B_MAX, phi=0.0, torque_limit=1e3) | changes
    return RobustADRC(**p)


def test_b_hat_beta_and_a2_helpers():
    assert b_hat(B_MIN, B_MAX) == pytest.approx(B_HAT) and beta(B_MIN, B_MAX) == pytest.approx(BETA)
    assert b_hat(5e-3, 10.0) == pytest.approx(math.sqrt(0.05))
    assert beta(5e-3, 10.0) == pytest.approx(math.sqrt(2e3))
    for b in np.linspace(0.5, 4.0, 57):
        ratio = b / B_HAT
        if abs(ratio - 1 / BETA) > 1e-9 and abs(ratio - BETA) > 1e-9:
            assert satisfies_a2(b, B_MIN, B_MAX) == (1 / BETA <= ratio <= BETA)
    assert satisfies_a2(B_MIN, B_MIN, B_MAX) and satisfies_a2(B_MAX, B_MIN, B_MAX)
    with pytest.raises(ParameterError):
        beta(2.0, 1.0)


def test_eq26_min_ks_is_the_smallest_gain_satisfying_the_reaching_condition():
    F, U, eta = 0.7, 4.0, 0.3
    for b_range in (None, (1.0, 4.5), (2.5, 6.0)):
        ks = eq26_min_Ks(F, U, B_MIN, B_MAX, b_range, eta)
        lo, hi = (B_MIN, B_MAX) if b_range is None else b_range
        r = np.linspace(lo, hi, 401)[:, None] / B_HAT
        u = np.linspace(0.0, U, 201)[None, :]

        def margin(k_s: float, r: np.ndarray = r, u: np.ndarray = u) -> np.ndarray:
            # r k - |f_tilde| - |r - 1||u_hat| with the worst |f_tilde| = F and f_hat = 0
            return r * (k_s + (BETA - 1) * u) - F - np.abs(r - 1) * u

        assert margin(ks).min() >= eta - 1e-9
        assert margin(ks * 0.99).min() < eta
    # inside A2 with an exact estimate no margin is needed; the gain-error term is covered by k itself
    assert eq26_min_Ks(0.0, 100.0, B_MIN, B_MAX) == pytest.approx(0.0, abs=1e-12)
    assert eq26_min_Ks(0.0, 0.0, B_MIN, B_MAX, eta=1.0) == pytest.approx(BETA)


def test_lyapunov_function_decreases_until_sliding_then_stays_in_chatter_band():
    law = robust()
    run = closed_loop(law, B_HAT, Sine(0.5, 0.5, fade=0.5), 1.0, q0=0.2)
    t, s, V = run["t"], run["s"], run["V"]
    t_a = 0.03  # past the ESO's startup transient (about 6/omega0), where A1 does not hold yet
    a = int(np.argmax(t >= t_a))
    # the (26)-type condition holds: Ks exceeds what the observed estimation error needs (b = b_hat here)
    F, U = np.max(np.abs(run["f_hat_error"][a:])), np.max(np.abs(run["u0"][a:]))
    assert law.params["Ks"] > eq26_min_Ks(F, U, B_MIN, B_MAX, (B_HAT, B_HAT))
    reach = a + int(np.argmax(np.sign(s[a + 1:]) != np.sign(s[a:-1]))) + 1
    assert np.all(np.diff(V[a:reach]) < 0.0)
    # reaching rate at least Ks/beta: t_reach <= beta |s(t_a)| / Ks
    assert t[reach] - t_a <= BETA * abs(s[a]) / law.params["Ks"]
    # after the first crossing |s| stays within the one-period change of the switching term, 2 h r k_max
    k = np.abs(run["u0"] - B_HAT * run["tau_u"])
    assert np.max(np.abs(s[reach:])) <= 2 * H * np.max(k)
    np.testing.assert_allclose(V, 0.5 * s**2)


def test_boundary_layer_keeps_s_inside_once_reached():
    phi = 0.05
    run = closed_loop(robust(phi=phi), B_HAT, Sine(0.5, 0.5, fade=0.5), 1.0, q0=0.2)
    t, s, V = run["t"], run["s"], run["V"]
    a = int(np.argmax(t >= 0.03))
    inside = a + int(np.argmax(np.abs(s[a:]) <= phi))
    assert np.all(np.diff(V[a:inside]) < 0.0)
    assert np.max(np.abs(s[inside:])) <= phi


@pytest.mark.parametrize("ratio", [1 / BETA, 1.0, BETA], ids=["b=b_hat/beta", "b=b_hat", "b=beta*b_hat"])
def test_tracking_holds_across_the_a2_band(ratio):
    assert satisfies_a2(ratio * B_HAT, B_MIN, B_MAX)
    lam = 5.0
    run = closed_loop(robust(lam=lam), ratio * B_HAT, Quintic(0.0, 0.5, 1.0), 3.0, q0=0.1)
    e = run["q"] - run["q_d"]
    late = run["t"] >= 2.0  # initial error decays as exp(-lam t): exp(-10) * 0.1 = 5e-6 rad
    # on the surface e is s filtered by 1/(p + lam): |e| <= max|s| / lam, with |s| in the chatter band
    assert np.max(np.abs(e[late])) <= np.max(np.abs(run["s"][late])) / lam + 1e-5
    assert np.max(np.abs(e[late])) < 5e-3


def test_remark1_reduces_to_eq14():
    ks, lam, b0 = 0.7, 3.0, 0.8
    law = RobustADRC(Ks=ks, lam=lam, epsilon=0.0, b_min=b0, b_max=b0)
    rng = np.random.default_rng(1)
    for _ in range(50):
        ref = RefSample(*rng.normal(size=3))
        x1, x2, f_hat = rng.normal(size=3)
        e, de = x1 - ref.position, x2 - ref.velocity
        u0 = ref.acceleration - lam * de - ks * np.sign(de + lam * e)  # eq. (14)'s auxiliary control
        out = law.compute(ref, (x1, x2, f_hat))
        assert out.tau_unsaturated == pytest.approx((-f_hat + u0) / b0, rel=1e-12, abs=1e-12)


def printed_eq24(ref: RefSample, est, Ks, lam, epsilon, b_min, b_max) -> float:
    """Eq. (24) exactly as printed: tau = (1/b_hat)[-beta^-1 (eps+1) f_hat + u0 + lam dq~ - Ks sign(s)],
    u0 = beta^-1 (dq_rd - lam dq~ + (beta-1) Ks sign(s)), s = dq~ + lam q~, q~ = q_r - q_rd."""
    bh, bt = math.sqrt(b_min * b_max), math.sqrt(b_max / b_min)
    x1, x2, f_hat = est
    qt, dqt = x1 - ref.position, x2 - ref.velocity
    sg = np.sign(dqt + lam * qt)
    u0 = (ref.velocity - lam * dqt + (bt - 1) * Ks * sg) / bt
    return (-(epsilon + 1) * f_hat / bt + u0 + lam * dqt - Ks * sg) / bh


def partials(tau: Callable[[RefSample, tuple[float, float, float]], float], ref: RefSample,
             est: tuple[float, float, float], d: float = 1e-6) -> dict[str, float]:
    """Central differences of tau w.r.t. e (via x1_hat), de (via x2_hat) and the desired vel./acc."""
    x1, x2, f = est
    q, v, a = ref
    return {
        "e": (tau(ref, (x1 + d, x2, f)) - tau(ref, (x1 - d, x2, f))) / (2 * d),
        "de": (tau(ref, (x1, x2 + d, f)) - tau(ref, (x1, x2 - d, f))) / (2 * d),
        "dq_rd": (tau(RefSample(q, v + d, a), est) - tau(RefSample(q, v - d, a), est)) / (2 * d),
        "ddq_rd": (tau(RefSample(q, v, a + d), est) - tau(RefSample(q, v, a - d), est)) / (2 * d),
    }


def test_printed_eq24_loses_error_feedback_and_the_corrected_law_does_not():
    ref, est = RefSample(0.3, 0.2, 0.1), (0.35, 0.1, -0.4)  # s = -0.1 + 0.5 * 0.05 != 0: sign constant
    lam, b0 = 0.5, 0.8
    printed = partials(lambda r, x: printed_eq24(r, x, 0.0, lam, 1.0, b0, b0), ref, est)
    assert printed["e"] == pytest.approx(0.0, abs=1e-9) and printed["de"] == pytest.approx(0.0, abs=1e-9)
    # ...and it feeds the desired *velocity* forward where the proof needs the acceleration
    assert printed["dq_rd"] == pytest.approx(1 / b0) and printed["ddq_rd"] == pytest.approx(0.0, abs=1e-9)

    def corrected(ks: float, phi: float) -> Callable:
        law = RobustADRC(Ks=ks, lam=lam, epsilon=1.0, b_min=b0, b_max=b0, phi=phi)
        return lambda r, x: law.compute(r, x).tau_unsaturated

    fixed = partials(corrected(0.0, 0.0), ref, est)
    assert fixed["de"] == pytest.approx(-lam / b0) and fixed["ddq_rd"] == pytest.approx(1 / b0)
    # position feedback comes from the switching term: linear inside a boundary layer, slope -k lam/(phi b0)
    layer = partials(corrected(0.4, 1.0), ref, est)
    k = 0.4 + 1.0 * abs(est[2])  # Ks + beta epsilon |f_hat| with beta = 1
    assert layer["e"] == pytest.approx(-k * lam / (1.0 * b0))

    # for beta > 1 the printed lambda terms leave +lam (1 - 1/beta) dq~ / b_hat: positive velocity feedback
    wide = partials(lambda r, x: printed_eq24(r, x, 0.0, lam, 1.0, 5e-3, 10.0), ref, est)
    bh, bt = math.sqrt(5e-2), math.sqrt(2e3)
    assert wide["de"] == pytest.approx(lam * (1 - 1 / bt) / bh) and wide["de"] > 0


J, C_VISC = 0.5, 0.3  # rigid stand-in for the reduced hub equation: J ddq + c dq = tau


def rigid_hub(q, dq) -> tuple[float, float]:
    return J, C_VISC * dq[0]


def run_computed_torque(control: Callable[[RefSample, float, float], float], duration: float) -> np.ndarray:
    ref = Quintic(0.0, 0.5, 1.0)
    q, dq, errors = 0.01, 0.0, []
    for k in range(int(round(duration / H))):
        r = ref.sample(k * H)
        tau = control(r, q, dq)
        errors.append(q - r.position)
        q, dq = rk4_step(q, dq, k * H, tau, lambda _t, _q, v, u: (u - C_VISC * v) / J)
    return np.array(errors)


def test_computed_torque_with_stable_sign_tracks_and_printed_sign_diverges():
    law = ComputedTorque(rigid_hub, Kp=80.0, Kd=20.0, torque_limit=1e6)
    e = run_computed_torque(lambda r, q, dq: law.compute(r, (0.0, 0.0, 0.0), (q,), (dq,)).tau, 2.0)
    # poles -10 +- sqrt(20): the 0.01 rad initial error is below 1e-5 rad from t = 1.5 s on
    assert np.max(np.abs(e[1500:])) < 1e-5

    def printed_eq28(r: RefSample, q: float, dq: float) -> float:
        u = r.acceleration + 20.0 * (dq - r.velocity) + 80.0 * (q - r.position)
        return J * u + C_VISC * dq

    assert np.max(np.abs(run_computed_torque(printed_eq28, 0.5))) > 1.0


def test_computed_torque_needs_measurements_and_a_valid_model():
    law = ComputedTorque(rigid_hub)
    ref = RefSample(0.0, 0.0, 0.0)
    with pytest.raises(ControlError, match="q and dq"):
        law.compute(ref, (0.0, 0.0, 0.0))
    bad = ComputedTorque(lambda q, dq: (-1.0, 0.0))
    with pytest.raises(ControlError, match="M_r"):
        bad.compute(ref, (0.0, 0.0, 0.0), (0.0,), (0.0,))
    with pytest.raises(ParameterError):
        ComputedTorque("not callable")  # type: ignore[arg-type]


def test_ladrc_tracks_and_reports_pd_term():
    law = LADRC(omega_c=20.0, b0=B_HAT, torque_limit=1e3)
    run = closed_loop(law, B_HAT, Quintic(0.0, 0.5, 1.0), 2.0, q0=0.05)
    assert np.max(np.abs((run["q"] - run["q_d"])[run["t"] >= 1.0])) < 1e-3
    out = law.compute(RefSample(0.3, 0.2, 0.1), (0.35, 0.1, -0.4))
    u0 = 0.1 + 400.0 * (0.3 - 0.35) + 40.0 * (0.2 - 0.1)
    assert out.u0 == pytest.approx(u0) and out.tau_unsaturated == pytest.approx((u0 + 0.4) / B_HAT)
    assert out.s == pytest.approx((0.1 - 0.2) + 10.0 * (0.35 - 0.3))


@pytest.mark.parametrize("name", ["robust_adrc", "ladrc"])
def test_saturation_clips_and_flags(name):
    law = make_law(name, torque_limit=0.5, kf=0.0)
    far = law.compute(RefSample(100.0, 0.0, 0.0), (0.0, 0.0, 500.0))
    assert abs(far.tau_unsaturated) > 0.5 and far.saturated
    assert far.tau == math.copysign(0.5, far.tau_unsaturated)
    near = law.compute(RefSample(0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert near.tau == near.tau_unsaturated and not near.saturated
    assert isinstance(near, ControlOutput) and near.law == name


def test_set_params_refusal_leaves_params_unchanged():
    law = make_law("robust_adrc", **{k: v for k, v in PAPER.items() if k not in ESO_NAMES})
    before = law.params
    ref, est = RefSample(0.1, 0.0, 0.0), (0.0, 0.0, 0.0)
    out_before = law.compute(ref, est)
    for bad in ({"b_min": 20.0}, {"Ks": -1.0}, {"Ks": 0.5, "lam": 0.0}, {"gain": 1.0}, {"epsilon": "x"},
                {"phi": math.nan}):
        with pytest.raises(ParameterError):
            law.set_params(**bad)
        assert law.params == before
    assert law.compute(ref, est) == out_before
    with pytest.raises(ParameterError, match="b_min"):
        law.set_params(b_min=11.0)


def test_b_min_equal_b_max_is_allowed_as_remark1():
    law = make_law("robust_adrc", b_min=2.0, b_max=2.0, kf=0.0)
    assert law.params["b_min"] == law.params["b_max"] == 2.0


def test_integer_accepted_for_float_param():
    law = make_law("robust_adrc", coupling=COUPLING)
    law.set_params(Ks=1, b_max=60)
    assert law.params["Ks"] == 1.0 and isinstance(law.params["Ks"], float)
    assert isinstance(RobustADRC(1, 2, 0, 1, 4).params["lam"], float)


def test_make_law_defaults_names_and_errors():
    law = make_law("robust_adrc", coupling=COUPLING)
    assert {k: law.params[k] for k in ("Ks", "lam", "epsilon", "b_min", "b_max", "phi", "kf")} == {
        k: v for k, v in DEFAULT.items() if k not in ESO_NAMES}
    assert make_law("ladrc", coupling=COUPLING).name == "ladrc"
    with pytest.raises(ParameterError, match="kf > 0 needs the link's coupling"):
        make_law("ladrc")
    ct = make_law("computed_torque", hub_dynamics=rigid_hub, Kp=10)
    assert ct.params == {"Kp": 10.0, "Kd": 20.0, "torque_limit": 10.0}
    with pytest.raises(ParameterError, match="unknown law 'pid'.*robust_adrc"):
        make_law("pid")
    with pytest.raises(ParameterError, match="hub_dynamics"):
        make_law("computed_torque")
    with pytest.raises(ParameterError, match="unknown parameter"):
        make_law("ladrc", Ks=1.0)


@pytest.mark.parametrize("est", [(math.nan, 0.0, 0.0), (0.0, 0.0, math.inf), (0.0, None, 0.0)])
def test_nonfinite_inputs_raise(est):
    for law in (make_law("robust_adrc", kf=0.0), make_law("ladrc", kf=0.0)):
        with pytest.raises(ControlError):
            law.compute(RefSample(0.0, 0.0, 0.0), est)


def test_bumpless_switch_hands_the_torque_over_linearly_then_is_the_new_law():
    from flexlink.control.laws import BumplessSwitch

    old = make_law("ladrc", omega_c=20.0, b0=B_HAT, torque_limit=1e3, kf=0.0)
    new = make_law("robust_adrc", torque_limit=1e3, kf=0.0)
    ref, est = RefSample(0.3, 0.1, 0.0), (0.25, 0.05, 1.0)
    t_old, t_new = old.compute(ref, est).tau, new.compute(ref, est).tau
    switch = BumplessSwitch(old, new, samples=4)
    taus = [switch.compute(ref, est).tau for _ in range(6)]
    expected = [t_old + (t_new - t_old) * w for w in (0.25, 0.5, 0.75, 1.0)] + [t_new, t_new]
    assert taus == pytest.approx(expected, rel=1e-12)
    assert switch.done and switch.name == "robust_adrc"
    # an outright switch would have stepped the torque by the whole difference
    assert abs(taus[0] - t_old) == pytest.approx(abs(t_new - t_old) / 4)
    with pytest.raises(ParameterError):
        BumplessSwitch(old, new, samples=0)


def test_modal_damping_terms_enter_the_error_variable_and_the_acceleration():
    # ModalDamping: s_c = s - kf m.q_f, u = u_hub_only + kf m.dq_f, for both laws
    q, dq = [0.3, 0.002, -0.0004], [0.2, 0.05, 0.01]
    mq = sum(c * v for c, v in zip(COUPLING, q[1:], strict=True))
    mdq = sum(c * v for c, v in zip(COUPLING, dq[1:], strict=True))
    ref, est = RefSample(0.35, 0.1, 0.1), (0.3, 0.2, -0.4)
    for name in ("robust_adrc", "ladrc"):
        hub = make_law(name, kf=0.0, phi=0.5, torque_limit=1e3) if name == "robust_adrc" else \
            make_law(name, kf=0.0, torque_limit=1e3)
        damped = make_law(name, kf=20.0, coupling=COUPLING, torque_limit=1e3,
                          **({"phi": 0.5} if name == "robust_adrc" else {}))
        a, b = hub.compute(ref, est), damped.compute(ref, est, q, dq)
        assert b.s == pytest.approx(a.s - 20.0 * mq, rel=1e-12)
        if name == "ladrc":  # u0 = ddq_rd - 2 wc s_c + kf m.dq_f
            assert b.u0 == pytest.approx(a.u0 + 2 * 80.0 * 20.0 * mq + 20.0 * mdq, rel=1e-12)
        else:  # u_hat = ddq_rd - f_hat - lam de + kf m.dq_f
            assert b.u0 == pytest.approx(a.u0 + 20.0 * mdq, rel=1e-12)
        with pytest.raises(ControlError, match="kf > 0 needs q and dq with 3 coordinates"):
            damped.compute(ref, est)


def test_modal_damping_removes_energy_from_the_link_along_the_coupling():
    # dE_f/dt = -dq_f' D dq_f - (M_fr' dq_f) a: the added acceleration kf m.dq_f contributes
    # -kf I_t (m.dq_f)^2 <= 0 whatever the modal velocity (eq. 3 at rest, D = 0)
    model = ArmModel(ArmParameters.from_values())
    rng = np.random.default_rng(1)
    for dq_f in rng.standard_normal((20, model.n - 1)):
        a_damp = 20.0 * float(np.dot(COUPLING, dq_f))
        power = -float(model.M_rf @ dq_f) * a_damp
        assert power == pytest.approx(-20.0 * model.I_t * float(np.dot(COUPLING, dq_f)) ** 2, rel=1e-12)
        assert power <= 0.0

"""Discrete ESO (eqs. 15-19, ZOH current-observer form): pole placement, convergence, continuous limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from flexlink.control.eso import ESO, ESO_PARAMS, continuous_eso_rhs
from flexlink.errors import ControlError, ParameterError


def miklosovic_gains(omega0: float, h: float) -> np.ndarray:
    """Closed-form current-ESO gains of Miklosovic, Radke & Gao (ACC 2006) for a third-order ESO."""
    beta = math.exp(-omega0 * h)
    return np.array([1 - beta**3, 1.5 * (1 - beta) ** 2 * (1 + beta) / h, (1 - beta) ** 3 / h**2])


def van_loan_ackermann(omega0: float, b0: float, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi, Gamma and Lc derived numerically, independently of the closed form in flexlink.control.eso:
    Phi, Gamma from one expm of [[A, B], [0, 0]] h (Van Loan), Lc by Ackermann's formula placing the
    prediction-observer pair (Phi, C Phi) at (z - exp(-omega0 h))^3."""
    m = np.zeros((4, 4))
    m[0, 1] = m[1, 2] = 1.0
    m[1, 3] = b0
    e = expm(m * h)
    phi, gamma = e[:3, :3], e[:3, 3]
    hrow = np.array([1.0, 0.0, 0.0]) @ phi
    obs = np.vstack([hrow, hrow @ phi, hrow @ phi @ phi])
    shifted = phi - math.exp(-omega0 * h) * np.eye(3)
    return phi, gamma, shifted @ shifted @ shifted @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0]))


def update_map(eso: ESO) -> np.ndarray:
    """The homogeneous part of ``update`` (y = u = 0), read off the hot path on the basis states."""
    cols = []
    for i in range(3):
        eso.reset(*np.eye(3)[i])
        cols.append(eso.update(0.0, 0.0))
    return np.array(cols).T


def zoh_double_integrator(x: float, v: float, acc: float, h: float) -> tuple[float, float]:
    """Exact one-period step of dx = v, dv = acc with acc constant over the period."""
    return x + h * v + 0.5 * h * h * acc, v + h * acc


def test_default_params_are_the_default_sets_observer_and_b_hat_and_the_paper_keeps_its_eso():
    from flexlink.control.presets import DEFAULT, PAPER, PAPER_EXPERIMENT

    specs = {s.name: s for s in ESO_PARAMS}
    assert (specs["omega0"].default, specs["observer_modes"].default, specs["pull_gain"].default) == (
        DEFAULT["omega0"], DEFAULT["observer_modes"], DEFAULT["pull_gain"]) == (50.0, 1, 1.2)
    for paper in (PAPER, PAPER_EXPERIMENT):  # Section 4, Tables II-III; the paper's ESO, no modes' pull
        assert (paper["omega0"], paper["observer_modes"]) == (250.0, 0)
    assert specs["b0"].default == pytest.approx(math.sqrt(40.0 * 55.0))  # b_hat of presets.DEFAULT
    assert specs["h"].default == 1e-3


@pytest.mark.parametrize(("omega0", "h"), [(250.0, 1e-3), (50.0, 1e-2), (1000.0, 1e-4), (250.0, 4e-3)])
def test_error_dynamics_have_triple_eigenvalue_at_exp_minus_omega0_h(omega0, h):
    eso = ESO(omega0, 0.3, h)
    m = update_map(eso)
    beta = math.exp(-omega0 * h)
    # A triple eigenvalue is ill-conditioned for eig(); its characteristic polynomial is not.
    np.testing.assert_allclose(np.poly(m), [1.0, -3 * beta, 3 * beta**2, -(beta**3)], rtol=1e-9, atol=1e-12)
    phi, _, lc = eso.discrete_model()
    np.testing.assert_allclose((np.eye(3) - np.outer(lc, [1.0, 0.0, 0.0])) @ phi, m, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(("omega0", "h"), [(250.0, 1e-3), (50.0, 1e-2), (1000.0, 1e-4)])
def test_gains_match_miklosovic_closed_form(omega0, h):
    np.testing.assert_allclose(ESO(omega0, 0.3, h).gains, miklosovic_gains(omega0, h), rtol=1e-10)


def test_discretization_is_exact_zoh_of_the_extended_plant():
    # A is nilpotent (A^3 = 0), so the series of expm(A h) and of its integral terminate.
    h, b0 = 2e-3, 0.7
    phi, gamma, _ = ESO(250.0, b0, h).discrete_model()
    np.testing.assert_allclose(phi, [[1, h, h * h / 2], [0, 1, h], [0, 0, 1]], rtol=1e-14, atol=0)
    np.testing.assert_allclose(gamma, [b0 * h * h / 2, b0 * h, 0.0], rtol=1e-14, atol=0)


def test_update_matches_matrix_form_of_the_current_observer():
    eso = ESO(250.0, 0.4, 1e-3)
    phi, gamma, lc = eso.discrete_model()
    z = np.array([0.1, -0.3, 2.0])
    eso.reset(*z)
    zbar = phi @ z + gamma * 0.8
    expected = zbar + lc * (0.15 - zbar[0])
    np.testing.assert_allclose(eso.update(0.15, 0.8), expected, rtol=1e-13)


def test_eso_converges_to_constant_disturbance():
    h, b0, d = 1e-3, 0.5, -1.7
    eso = ESO(250.0, b0, h)
    x, v, u = 0.2, 0.0, 0.0
    for k in range(300):
        x1, x2, f_hat = eso.update(x, u)
        x_sample, v_sample = x, v
        u = math.sin(0.05 * k)  # arbitrary applied torque: the observer must not care
        x, v = zoh_double_integrator(x, v, d + b0 * u, h)
    assert f_hat == pytest.approx(d, abs=1e-6)
    assert x2 == pytest.approx(v_sample, abs=1e-8)
    assert x1 == pytest.approx(x_sample, abs=1e-10)


def test_f_hat_absorbs_input_gain_mismatch():
    # Plant dx2 = d + b u with b != b0: the ESO's total disturbance is d + (b - b0) u.
    h, b0, b, d, u = 1e-3, 0.5, 1.25, 0.4, 2.0
    eso = ESO(250.0, b0, h)
    x, v = 0.0, 0.0
    for _ in range(300):
        _, x2, f_hat = eso.update(x, u)
        v_sample = v
        x, v = zoh_double_integrator(x, v, d + b * u, h)
    assert f_hat == pytest.approx(d + (b - b0) * u, abs=1e-6)
    assert f_hat != pytest.approx(d, abs=0.1)
    assert x2 == pytest.approx(v_sample, abs=1e-8)


def test_discrete_observer_approaches_continuous_observer_as_h_shrinks():
    omega0, b0, horizon = 250.0, 0.5, 0.1

    def y(t):
        return 0.3 * math.sin(4 * t) + 0.1 * t * t

    def u(t):
        return 0.5 + 0.2 * math.cos(7 * t)

    sol = solve_ivp(lambda t, z: continuous_eso_rhs(z, y(t), u(t), omega0, b0), (0.0, horizon),
                    [y(0.0), 0.0, 0.0], method="DOP853", rtol=1e-11, atol=1e-13, dense_output=True)
    errors = []
    for h in (1e-3, 1e-4, 1e-5):
        eso = ESO(omega0, b0, h, x1=y(0.0))
        err = np.zeros(3)
        for k in range(1, int(round(horizon / h)) + 1):
            z = eso.update(y(k * h), u((k - 0.5) * h))  # torque over the last period, at its midpoint
            err = np.maximum(err, np.abs(np.array(z) - sol.sol(k * h)))
        errors.append(err)
    # first order in h: each tenfold reduction of h cuts every state's worst error at least fivefold
    assert np.all(errors[1] < errors[0] / 5) and np.all(errors[2] < errors[1] / 5)
    assert errors[2][0] < 1e-5


def test_retune_keeps_state_and_changes_gains():
    eso = ESO(250.0, 0.5, 1e-3)
    for k in range(20):
        eso.update(0.01 * k, 0.3)
    before = eso.state
    eso.retune(omega0=100.0)
    assert eso.state == before
    assert eso.omega0 == 100.0 and eso.b0 == 0.5
    np.testing.assert_allclose(eso.gains, miklosovic_gains(100.0, 1e-3), rtol=1e-10)
    eso.retune(b0=2.0)
    assert eso.state == before and eso.b0 == 2.0 and eso.omega0 == 100.0
    np.testing.assert_allclose(eso.discrete_model()[1], [2.0 * 1e-6 / 2, 2.0 * 1e-3, 0.0], rtol=1e-14)


def test_retune_refusal_changes_nothing():
    eso = ESO(250.0, 0.5, 1e-3)
    gains = eso.gains
    with pytest.raises(ParameterError, match="b0"):
        eso.retune(omega0=100.0, b0=-1.0)
    assert eso.gains == gains and eso.omega0 == 250.0 and eso.b0 == 0.5


@pytest.mark.parametrize(("y", "u"), [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 1.0), (None, 0.0)])
def test_nonfinite_input_rejected_with_state_intact(y, u):
    eso = ESO(250.0, 0.5, 1e-3)
    eso.update(0.1, 0.2)
    before = eso.state
    with pytest.raises(ControlError):
        eso.update(y, u)
    assert eso.state == before


def test_constructor_and_reset_validate():
    with pytest.raises(ParameterError, match="omega0"):
        ESO(0.0, 0.5, 1e-3)
    with pytest.raises(ParameterError, match="h"):
        ESO(250.0, 0.5, -1e-3)
    with pytest.raises(ControlError):
        ESO(250.0, 0.5, 1e-3, x1=math.nan)
    eso = ESO(250.0, 0.5, 1e-3, x1=0.3)
    assert eso.state == (0.3, 0.0, 0.0) and eso.h == 1e-3
    eso.reset(1.0, 2.0, 3.0)
    assert eso.state == (1.0, 2.0, 3.0)
    with pytest.raises(ControlError):
        eso.reset(x3=math.inf)
    assert eso.state == (1.0, 2.0, 3.0)


def test_continuous_rhs_is_eq15_with_linear_gains():
    omega0, b0 = 10.0, 2.0
    dz = continuous_eso_rhs([1.5, 0.2, -0.3], 1.0, 0.25, omega0, b0)
    e1 = 0.5
    np.testing.assert_allclose(dz, [0.2 - 30 * e1, -0.3 - 300 * e1 + 0.5, -1000 * e1])


def test_the_closed_form_is_van_loans_zoh_and_ackermanns_gain():
    cases = ((250.0, 0.3, 1e-3), (100.0, 434.74, 1e-3), (50.0, 2.0, 1e-2), (100.0, 434.74, 0.05))
    for omega0, b0, h in cases:
        phi, gamma, lc = ESO(omega0, b0, h).discrete_model()
        want = van_loan_ackermann(omega0, b0, h)
        for got, ref in zip((phi, gamma, lc), want, strict=True):
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


def test_a_gap_is_one_long_sample_and_stays_stable_where_the_one_period_gain_diverges():
    omega0, b0, h = 250.0, 47.0, 1e-3
    for n in (2, 10, 50):
        phi, gamma, lc = van_loan_ackermann(omega0, b0, n * h)
        # error dynamics of the gap update: triple pole at exp(-omega0 n h)
        a_gap = (np.eye(3) - np.outer(lc, [1.0, 0.0, 0.0])) @ phi
        assert np.allclose(np.linalg.eigvals(a_gap), math.exp(-omega0 * n * h), atol=2e-3)
        eso = ESO(omega0, b0, h)
        z = eso.update(0.02, 0.1, periods=n)
        zbar = phi @ np.zeros(3) + gamma * 0.1
        assert z == pytest.approx(tuple(zbar + lc * (0.02 - zbar[0])), rel=1e-12, abs=1e-15)
    phi1, _, lc1 = van_loan_ackermann(omega0, b0, h)
    one = (np.eye(3) - np.outer(lc1, [1.0, 0.0, 0.0])) @ np.linalg.matrix_power(phi1, 50)
    assert max(abs(np.linalg.eigvals(one))) > 10  # predicting 50 periods, correcting with one period's gain
    with pytest.raises(ControlError, match="periods must be an integer >= 1"):
        ESO(omega0, b0, h).update(0.0, 0.0, periods=0)


# --- the modes' pull (observer_modes) ------------------------------------------------------------------

def _hub_row(model):
    """The hub row of M0^-1 (f - K q - D dq), derived here from the mass, stiffness and damping blocks."""
    n = model.n
    M_inv = np.linalg.inv(model.mass_matrix(np.zeros(n)))
    return -(M_inv[0, 1:] @ model.K_ff), -(M_inv[0, 1:] @ model.D_ff), M_inv[0, 0]


@pytest.mark.parametrize("zeta", [0.0, 0.03])
def test_modal_pull_is_the_hub_row_of_the_arm_at_rest_for_the_lowest_modes(zeta):
    from flexlink.control.eso import modal_pull
    from flexlink.model.arm import TABLE_I, ArmModel

    model = ArmModel(TABLE_I.replace(zeta=zeta))
    p_q, p_dq, b = _hub_row(model)
    assert b == pytest.approx(1.0 / model.M_r_star, rel=1e-12)  # the Schur complement: the ESO's b
    np.testing.assert_allclose(modal_pull(model, 2), [*p_q, *p_dq], rtol=1e-12)
    assert modal_pull(model, 1) == pytest.approx([p_q[0], 0.0, p_dq[0], 0.0], rel=1e-12)
    assert not any(modal_pull(model, 0))
    with pytest.raises(ParameterError, match="has 2 modes"):
        modal_pull(model, 3)


def test_a_pull_gain_g_is_the_pull_of_a_link_g_times_as_stiff_and_out_of_range_is_refused():
    """modal_pull's gain (pull_gain): the hub row of M0^-1 K scales with EI (M0 and the normalised mode
    shapes do not depend on it), so without damping g times the model's pull is the pull of the arm with EI
    times g, computed in the model's mode basis."""
    from flexlink.control.eso import modal_pull
    from flexlink.model.arm import TABLE_I, ArmModel

    model = ArmModel(TABLE_I)
    stiffer = ArmModel(TABLE_I.replace(EI=1.2 * TABLE_I.EI), basis=TABLE_I)
    np.testing.assert_allclose(modal_pull(model, 2, 1.2), modal_pull(stiffer, 2), rtol=1e-12)
    assert modal_pull(model, 1, 0.0) == (0.0, 0.0, 0.0, 0.0)
    for bad in (-0.1, 3.5, math.nan):
        with pytest.raises(ParameterError, match="pull_gain"):
            modal_pull(model, 1, bad)


def test_with_the_pull_as_input_x3_is_only_what_the_model_misses():
    """A hub driven by a known modal pull p(t) (a 10 rad/s sine of 50 rad/s^2) and a constant disturbance
    of 2 rad/s^2: the ESO with the pull returns f_hat = x3 + p with x3 -> 2, and at omega0 = 20 its f_hat
    error is a small fraction of the paper's ESO's, which must track the sine in f."""
    h, b0, omega0, c = 1e-3, 40.0, 20.0, 50.0
    plain, modal = ESO(omega0, b0, h), ESO(omega0, b0, h, pull=(c, 0.0))
    x, v, errs = 0.0, 0.0, {"plain": [], "modal": []}
    for k in range(6000):
        t = k * h
        q_f = math.sin(10.0 * t)  # the measured modal coordinate: the pull is c q_f
        f = c * q_f + 2.0
        if k > 3000:
            errs["plain"].append(plain.update(x, 0.0)[2] - f)
            errs["modal"].append(modal.update(x, 0.0, 1, (x, q_f), (v, 0.0))[2] - f)
        else:
            plain.update(x, 0.0)
            modal.update(x, 0.0, 1, (x, q_f), (v, 0.0))
        # the hub over the next period under the acceleration f held (the pull's own ZOH)
        x, v = x + v * h + 0.5 * f * h * h, v + f * h
    rms = {k: math.sqrt(sum(e * e for e in es) / len(es)) for k, es in errs.items()}
    assert modal.state[2] - c * q_f == pytest.approx(2.0, abs=0.05)  # x3 = f_hat - p
    assert rms["modal"] < 0.05 * rms["plain"], rms


def test_the_pull_needs_finite_modal_coordinates_and_a_refusal_changes_nothing():
    eso = ESO(50.0, 40.0, 1e-3, pull=(100.0, 0.0, 1.0, 0.0))
    eso.update(0.0, 0.0, 1, (0.0, 1e-3, 0.0), (0.0, 0.0, 0.0))
    before = eso.state
    # mode 2 carries no pull here (coefficient 0), and a NaN there is refused all the same
    for q, dq in [((0.0, math.nan, 0.0), (0.0, 0.0, 0.0)), ((0.0, 1e-3), (0.0, 0.0)), (None, None),
                  ((0.0, 1e-3, 0.0), (0.0, 0.0)), ((0.0, 1e-3, math.nan), (0.0, 0.0, 0.0)),
                  ((0.0, 1e-3, 0.0), (0.0, 0.0, math.inf))]:
        with pytest.raises(ControlError, match="coordinates q and rates dq"):
            eso.update(1e-4, 0.1, 1, q, dq)
        assert eso.state == before


def test_retuning_the_pull_keeps_f_hat_continuous():
    eso = ESO(50.0, 40.0, 1e-3, pull=(100.0, 0.0))
    eso.update(0.0, 0.1, 1, (0.0, 2e-3), (0.0, 0.0))
    f_hat = eso.state[2]
    for pull in [(), (300.0, 5.0), (100.0, 0.0)]:
        eso.retune(pull=pull)
        assert eso.state[2] == pytest.approx(f_hat, rel=1e-12)
    with pytest.raises(ParameterError, match="pull"):
        eso.retune(pull=(1.0, math.inf))
    assert eso.pull == (100.0, 0.0)

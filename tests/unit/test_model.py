"""Arm model: frequency equation, modes, conservation laws, spin stability, integrator accuracy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexlink.errors import ParameterError
from flexlink.model import TABLE_I, ArmModel, ArmParameters, MassRatios, eigenvalues, frequency_determinant
from flexlink.model.beam import ModalIntegrals, ShapeFunctions

H = 1e-3  # the control period the runs use
SUBSTEPS = 2  # the plant's default sub-steps at H for Table I (see flexlink.sim)


def test_frequency_equation_without_payload_is_the_cantilever_equation():
    # 1 + cos(l) cosh(l) = 0: l = 1.875104, 4.694091 (Blevins, Formulas for Natural Frequency, table 8-1)
    lam = eigenvalues(2, MassRatios())
    np.testing.assert_allclose(lam, [1.875104, 4.694091], atol=1e-6)
    for li in lam:
        assert abs(1 + math.cos(li) * math.cosh(li)) < 1e-9
    for li in np.linspace(0.5, 8, 7):
        assert frequency_determinant(li, MassRatios()) == pytest.approx(
            -2 * (1 + math.cos(li) * math.cosh(li)) / math.cosh(li) ** 2, rel=1e-12
        )


def test_tip_mass_equal_to_beam_mass_gives_published_roots():
    # DESIGN.md section 3: with mu2 = Mc/(rho L) = 1, lam^2 = 1.557298, 16.25009, 50.89584
    lam = eigenvalues(3, MassRatios(mu2=1.0))
    np.testing.assert_allclose(lam**2, [1.557298, 16.25009, 50.89584], atol=2e-5)


def test_rotary_inertia_and_offset_enter_both_boundary_conditions():
    # Independent check: the tip conditions evaluated on the beam solution itself, not on the 2x2 matrix.
    mu = MassRatios(mu1=0.1, mu2=0.5, mu4=0.2, mu5=0.08)
    (lam,) = eigenvalues(1, mu)
    phi = ShapeFunctions.build(1.0, np.array([lam]), mu)
    d0, d1, d2, d3 = (phi(np.array([1.0]), k)[0, 0] for k in range(4))
    assert d3 + lam**4 * (mu.mu2 * d0 + mu.mu4 * d1) == pytest.approx(0.0, abs=1e-9 * abs(d3))
    assert d2 - lam**4 * (mu.mu4 * d0 + (mu.mu1 + mu.mu5) * d1) == pytest.approx(0.0, abs=1e-9 * abs(d2))


def test_shape_functions_are_clamped_and_tip_normalised():
    m = ArmModel(TABLE_I.replace(modes=3))
    x0 = np.array([0.0])
    np.testing.assert_allclose(m.shapes(x0, 0)[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(m.shapes(x0, 1)[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(m.shapes(np.array([m.params.L]), 0)[:, 0], 1.0, rtol=1e-12)


@pytest.mark.parametrize("params", [TABLE_I.replace(modes=4), TABLE_I.replace(Ic=0.002, rc=0.05, modes=3)])
def test_modes_are_orthogonal_in_mass_and_stiffness(params):
    m = ArmModel(params)
    for mat in (m.M_ff, m.K_ff):
        off = mat - np.diag(np.diag(mat))
        assert np.max(np.abs(off)) < 1e-9 * np.max(np.abs(np.diag(mat)))
    # K_ii / M_ii is the clamped frequency squared
    np.testing.assert_allclose(np.sqrt(np.diag(m.K_ff) / np.diag(m.M_ff)), m.omega_clamped, rtol=1e-9)


def test_stiffening_integral_equals_the_papers_double_integral():
    # C_rr under eq. (3) writes int_0^L x int_0^x phi' phi'^T ds dx; we use int phi' phi'^T (L^2 - x^2)/2 dx.
    mu = MassRatios.of(1.0, 0.62, 0.3, 0.0, 0.0)
    phi = ShapeFunctions.build(1.0, eigenvalues(2, mu), mu)
    x = np.linspace(0.0, 1.0, 20001)
    d = phi(x, 1)
    inner = np.array(
        [
            [
                np.concatenate(([0.0], np.cumsum(0.5 * (a[1:] * b[1:] + a[:-1] * b[:-1]) * np.diff(x))))
                for b in d
            ]
            for a in d
        ]
    )
    double = np.trapezoid(x * inner, x, axis=-1)
    np.testing.assert_allclose(ModalIntegrals.of(phi).stiffening, double, rtol=1e-6)


def test_rigid_limit_inertia_and_control_gain_of_table_i():
    m = ArmModel(TABLE_I)
    # I_t = I_M + rho L^3/3 + Mc L^2 (eq. 3 with Ic = rc = 0)
    assert m.I_t == pytest.approx(0.02 + 0.62 / 3 + 0.3)
    # eliminating the modes can only lower the hub's apparent inertia, never below I_M
    assert 0.02 < m.M_r_star < m.I_t
    assert m.b == pytest.approx(1 / m.M_r_star)
    # more modes -> M_r* falls towards I_M (a complete modal set carries the whole link inertia)
    assert ArmModel(TABLE_I.replace(modes=4)).M_r_star < m.M_r_star


def test_free_hub_frequencies_exceed_clamped_ones():
    m = ArmModel(TABLE_I)
    assert np.all(m.omega_free > m.omega_clamped)
    # a heavy hub pins the link: the free frequencies tend to the clamped ones
    heavy = ArmModel(TABLE_I.replace(I_M=1e4))
    np.testing.assert_allclose(heavy.omega_free, heavy.omega_clamped, rtol=1e-3)


def _rollout(m: ArmModel, x: np.ndarray, seconds: float, tau: float = 0.0) -> np.ndarray:
    for _ in range(round(seconds / H)):
        x = m.step(x, tau, H, SUBSTEPS)
    return x


@pytest.mark.parametrize("params", [TABLE_I, TABLE_I.replace(Ic=0.002, rc=0.05)])
def test_energy_and_angular_momentum_are_conserved_without_torque(params):
    m = ArmModel(params)
    x0 = np.array([0.0, 0.02, -0.004, 3.0, 0.3, -0.2])
    E0, p0 = m.energy(x0), m.angular_momentum(x0)
    x = _rollout(m, x0, 10.0)
    assert abs(m.energy(x) - E0) / E0 < 1e-6
    assert abs(m.angular_momentum(x) - p0) / abs(p0) < 1e-6


def test_printed_constant_hub_inertia_does_not_conserve_energy():
    # Eq. (3) as printed keeps M_rr = I_t: integrate that model and watch the energy drift by far more
    # than the consistent model's 1e-6.
    m = ArmModel(TABLE_I)
    n = m.params.modes
    M = np.block([[np.array([[m.I_t]]), m.M_rf[None, :]], [m.M_rf[:, None], m.M_ff]])

    def printed(_t, x):
        qf, dqr, dqf = x[1 : 1 + n], x[1 + n], x[2 + n :]
        rhs = np.concatenate(([-2 * dqr * qf @ m.C_rr @ dqf], dqr**2 * m.C_rr @ qf - m.K_ff @ qf))
        return np.concatenate((x[1 + n :], np.linalg.solve(M, rhs)))

    x0 = np.array([0.0, 0.02, -0.004, 3.0, 0.3, -0.2])
    # 1 s is enough: the drift reaches 1.2e-3 within it (and stays there over 10 s, measured)
    sol = solve_ivp(printed, (0, 1), x0, rtol=1e-10, atol=1e-12, dense_output=True)
    energies = [
        0.5 * (xi[3:] @ m.mass_matrix(xi[:3]) @ xi[3:]) + 0.5 * xi[1:3] @ m.K_ff @ xi[1:3]
        for xi in sol.sol(np.linspace(0, 1, 200)).T
    ]
    assert max(abs(e - m.energy(x0)) for e in energies) / m.energy(x0) > 1e-4


def test_steady_spin_above_clamped_frequency_stays_stable():
    m = ArmModel(TABLE_I)
    spin = 15.0  # rad/s, above the first clamped frequency (about 9.3 rad/s)
    assert spin > m.omega_clamped[0]
    # with geometric stiffening the modal stiffness under spin stays positive definite ...
    assert np.all(np.linalg.eigvalsh(m.K_ff - spin**2 * m.C_rr) > 0)
    # ... whereas a linear-strain model (no foreshortening term in C_rr) loses it
    p = m.params
    linear_strain = (
        m.C_rr
        + p.rho * ModalIntegrals.of(m.shapes).stiffening
        + p.Mc * p.L * ModalIntegrals.of(m.shapes).dphi_dphi
    )
    assert np.min(np.linalg.eigvalsh(m.K_ff - spin**2 * linear_strain)) < 0
    x = _rollout(m, np.array([0.0, 1e-3, 0.0, spin, 0.0, 0.0]), 10.0)
    assert np.all(np.abs(x[1:3]) < 5e-3)
    assert x[3] == pytest.approx(spin, rel=0.05)


def test_fixed_step_integrator_matches_solve_ivp():
    m = ArmModel(TABLE_I.replace(zeta=0.03))
    x0 = np.array([0.0, 0.01, 0.002, 1.0, 0.1, -0.05])
    x, ref = x0.copy(), x0.copy()
    for k in range(2000):
        tau = 0.2 * math.sin(2.0 * k * H)  # held over each period, as the controller applies it
        x = m.step(x, tau, H, SUBSTEPS)
        ref = solve_ivp(
            lambda _t, y, u=tau: m.derivative(y, u), (0, H), ref, method="DOP853", rtol=1e-12, atol=1e-13
        ).y[:, -1]
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-7 * np.max(np.abs(ref)))


def test_hub_damping_is_integrated_with_the_arm_as_a_viscous_hub_torque():
    # the sub-stepped integration with -d dq_r inside against an independent integration of the same
    # equations (solve_ivp on derivative() with the damping torque added at every evaluation)
    m, d = ArmModel(TABLE_I.replace(zeta=0.03)), 0.8
    x0 = np.array([0.0, 0.01, 0.002, 1.0, 0.1, -0.05])
    advance = m.stepper(H, SUBSTEPS, hub_damping=d)
    x, ref = x0.copy(), x0.copy()
    taus = 0.2 * np.sin(2.0 * np.arange(1000) * H)
    for tau in taus:
        advance(x, float(tau))  # in place
        ref = solve_ivp(lambda _t, y, u=tau: m.derivative(y, u - d * y[3]), (0, H), ref, method="DOP853",
                        rtol=1e-12, atol=1e-13).y[:, -1]
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-7 * np.max(np.abs(ref)))
    # respond() is the same integration over a whole input sequence
    states = m.respond(x0, taus, H, SUBSTEPS, hub_damping=d)
    assert states.shape == (taus.size, x0.size) and np.array_equal(states[0], x0)
    last = states[-1].copy()
    advance(last, float(taus[-1]))
    np.testing.assert_array_equal(last, x)


def test_modal_damping_dissipates_energy():
    m = ArmModel(TABLE_I.replace(zeta=0.03))
    x0 = np.array([0.0, 0.02, 0.0, 0.0, 0.0, 0.0])
    x = _rollout(m, x0, 2.0)
    assert m.energy(x) < 0.5 * m.energy(x0)
    assert m.angular_momentum(x) == pytest.approx(0.0, abs=1e-12)  # internal damping keeps momentum


def test_reduced_hub_equation_reproduces_the_hub_acceleration():
    m = ArmModel(TABLE_I.replace(zeta=0.03))
    q, dq, tau = np.array([0.3, 0.01, -0.002]), np.array([2.0, 0.1, 0.3]), 0.7
    M_r, h_r = m.hub_dynamics(q, dq)
    assert (tau - h_r) / M_r == pytest.approx(m.derivative(np.concatenate((q, dq)), tau)[3], rel=1e-12)


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("L", 0.0),
        ("EI", -1.0),
        ("rho", 0.0),
        ("Mc", -0.1),
        ("I_M", float("nan")),
        ("modes", 0),
        ("zeta", 1.0),
    ],
)
def test_non_physical_parameters_are_refused_by_name(name, value):
    with pytest.raises(ParameterError, match=name):
        ArmParameters.from_values(**{name: value})

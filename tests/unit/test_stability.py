"""`flexlink stability`: the linearised sampled loop against the code it linearises and the batch loop."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexlink.cli import main
from flexlink.control import ESO, make_law
from flexlink.control.eso import modal_pull
from flexlink.control.stability import build_loop, certify, eso_map, linear_plant
from flexlink.control.state_observer import StateObserver
from flexlink.model.arm import TABLE_I, ArmModel
from flexlink.model.plant import Plant, default_substeps
from flexlink.sim import RunConfig, SimResult, run
from flexlink.trajectory import RefSample

H = 1e-3


@pytest.mark.parametrize("pull", [(), (1911.85, 0.0, 0.7, 0.0), (1911.85, -3.7e4, 0.0, 2.0)])
def test_eso_map_reproduces_eso_update_on_a_random_sequence(pull):
    """z_k = Ao z_k-1 + Ly x_k + Bu u_k-1 and (x1_hat, x2_hat, f_hat) = P z_k, with and without the modes'
    pull (observer_modes: the pull of the sample's measured modal state held over the next period)."""
    rng = np.random.default_rng(1)
    eso = ESO(250.0, 46.9, H, x1=0.3, pull=pull)
    (ao, ly, bu), P = eso_map(eso, 3)
    x = rng.normal(0.0, 0.5, (301, 6))
    eso.update(float(x[0, 0]), 0.0, 1, x[0, :3], x[0, 3:])  # the first sample: its pull is the held one
    p0 = float(np.dot(pull, [*x[0, 1:3], *x[0, 4:]])) if pull else 0.0  # the first sample's pull
    z = np.array([*eso.state[:2], eso.state[2] - p0, *([p0] if pull else [])])
    for xk, u in zip(x[1:], rng.normal(0.0, 2.0, 300), strict=True):
        z = ao @ z + ly @ xk + bu * u
        got = np.array(eso.update(float(xk[0]), float(u), 1, xk[:3], xk[3:]))
        np.testing.assert_allclose(got, P @ z, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(z))))


@pytest.mark.parametrize("zeta", [0.0, 0.03])
def test_linear_plant_matches_the_arm_model_for_a_small_torque_pulse(zeta):
    # a 1e-4 N m pulse for one period, then free motion: the quadratic terms of the model are ~1e-8 of it
    model = ArmModel(TABLE_I.replace(zeta=zeta))
    Ad, Bd = linear_plant(model, H)
    substeps = default_substeps(model, H)
    x_lin = Bd * 1e-4
    x = model.step(np.zeros(2 * model.n), 1e-4, H, substeps)
    for _ in range(5):
        np.testing.assert_allclose(x, x_lin, rtol=0, atol=1e-6 * float(np.max(np.abs(x_lin))))
        x, x_lin = model.step(x, 0.0, H, substeps), Ad @ x_lin


def nonlinear_loop(config: RunConfig, x0: np.ndarray, steps: int, delay: int, r: float) -> np.ndarray:
    """The batch loop of flexlink.sim at rest (reference 0), with the command applied ``delay`` samples late
    and the plant's torque scaled by r; the ESO (computed torque: its state observer) is fed the applied
    (unscaled) command. Returns the states."""
    plant = Plant(config.arm, H, x0=x0)
    model, n = config.belief(plant.model), plant.model.n  # the laws' model (model.*: not the plant's arm)
    extra = (
        {"hub_dynamics": model.hub_dynamics}
        if config.law == "computed_torque"
        else {"coupling": model.coupling}
    )
    law = make_law(config.law, **config.law_params, **extra)
    eso = ESO(config.eso["omega0"], config.eso["b0"], H,
              pull=modal_pull(model, config.eso["observer_modes"], config.eso["pull_gain"]))
    observer = StateObserver(model, H) if config.law == "computed_torque" else None
    pending, applied = [0.0] * delay, 0.0
    states = []
    for _ in range(steps):
        x = plant.x.copy()
        states.append(x)
        est = eso.update(float(x[0]), applied, 1, x[:n], x[n:])
        q, dq = (x[:n], x[n:]) if observer is None else observer.update(float(x[0]), applied)
        pending.append(law.compute(RefSample(0.0, 0.0, 0.0), est, q, dq).tau)
        applied = pending.pop(0)
        plant.advance(r * applied)
    return np.array(states)


@pytest.mark.parametrize(
    ("law", "params", "delay", "r"),
    [
        ("ladrc", {"kf": 20.0}, 0, 1.0),
        ("ladrc", {"kf": 20.0}, 2, 1.3),
        ("robust_adrc", {"phi": 0.05, "Ks": 1.0, "kf": 20.0, "zeta": 0.03}, 1, 0.8),  # beta = 1.17: |u_hat|
        ("computed_torque", {"zeta": 0.03}, 0, 1.0),
        ("robust_adrc", {"observer_modes": 1, "omega0": 50.0, "lam": 40.0, "Ks": 10.0}, 1, 1.3),
        ("ladrc", {"observer_modes": 2, "omega0": 50.0}, 0, 1.0),
        # the laws and the observer on the Table I model, the plant's EI 20 % lower and the payload 1 kg
        ("robust_adrc", {"observer_modes": 1, "omega0": 50.0, "lam": 40.0, "Ks": 10.0, "EI": 10.28, "Mc": 1.0,
                         "model.EI": 12.85, "model.Mc": 0.3}, 0, 1.0),
        # the pull designed for a stiffer link, the plant's EI 20 % higher than the model's
        ("robust_adrc", {"observer_modes": 1, "pull_gain": 1.2, "omega0": 50.0, "lam": 40.0, "Ks": 10.0,
                         "EI": 15.42, "model.EI": 12.85}, 1, 1.0),
    ],
)
def test_loop_matrix_reproduces_the_batch_loop_from_a_small_deflection(law, params, delay, r):
    config = RunConfig.from_values(law, **params)
    loop = build_loop(config)
    A = loop.matrix(delay, r)
    x0 = np.zeros(2 * loop.n)
    # 10 nm of mode 1: |s| stays far inside phi, and the second-order terms such as robust ADRC's
    # (beta - 1)|u_hat| s/phi stay ~1e-7 of the signal (at 1 um they reach 5e-5)
    x0[1] = 1e-8
    states = nonlinear_loop(config, x0, 800, delay, r)
    S = np.zeros(A.shape[0])
    S[: 2 * loop.n] = x0
    if len(loop.observer[0]) == 4:  # the modes' pull: the ESO's first prediction holds the first sample's
        S[2 * loop.n + 3] = loop.measured()[3] @ x0
    linear = []
    for _ in range(800):
        linear.append(S[: 2 * loop.n])
        S = A @ S
    scale = np.max(np.abs(states), axis=0)
    np.testing.assert_allclose(np.array(linear) / scale, states / scale, rtol=0, atol=1e-5)


def mode_energy(r: SimResult, mode: int) -> np.ndarray:
    """Energy of one mode, 1/2 M_ii dq_i^2 + 1/2 K_ii q_i^2 (the modes are orthogonal in M_ff and K_ff)."""
    m = ArmModel(r.config.arm)
    i = mode - 1
    return 0.5 * m.M_ff[i, i] * r.dq[:, mode] ** 2 + 0.5 * m.K_ff[i, i] * r.q[:, mode] ** 2


def envelope_rate(r: SimResult, mode: int, a: float, b: float) -> float:
    """Growth rate [1/s] of the mode's amplitude between the 2 s windows starting at a and b (energy / 2)."""
    E = mode_energy(r, mode)
    peak = [float(np.max(E[(r.t >= t) & (r.t < t + 2.0)])) for t in (a, b)]
    return math.log(peak[1] / peak[0]) / (2.0 * (b - a))


# the paper's ESO at its 250 rad/s (the default set's observer computes the modes' pull instead)
PAPER_ESO = {"observer_modes": 0, "omega0": 250.0}

# law, parameters, expected verdict, simulated seconds and the two windows where the dominant pole rules
# the response (for the growing boundary-layer cases: before |s| leaves the layer phi)
GRID = [
    ("ladrc", {**PAPER_ESO, "kf": 0.0}, False, 12.0, (6.0, 10.0)),
    ("ladrc", {**PAPER_ESO, "kf": 20.0}, True, 12.0, (6.0, 10.0)),
    ("ladrc", {**PAPER_ESO, "kf": 0.0, "zeta": 0.03}, True, 12.0, (6.0, 10.0)),
    ("ladrc", {**PAPER_ESO, "kf": 100.0}, False, 30.0, (20.0, 28.0)),  # mode 1 decays, mode 2 destabilised
    ("robust_adrc", {**PAPER_ESO, "phi": 0.05, "Ks": 1.0, "kf": 0.0}, False, 12.0, (3.0, 7.0)),
    ("robust_adrc", {**PAPER_ESO, "phi": 0.05, "Ks": 1.0, "kf": 20.0}, False, 12.0, (6.0, 10.0)),  # soft
    ("robust_adrc", {**PAPER_ESO, "phi": 0.01, "Ks": 1.0, "kf": 20.0}, True, 12.0, (6.0, 10.0)),
    ("robust_adrc", {**PAPER_ESO, "phi": 0.05, "Ks": 1.0, "kf": 20.0, "zeta": 0.03}, False, 12.0,
     (6.0, 10.0)),
    ("robust_adrc", {**PAPER_ESO, "Ks": 40.0}, True, 12.0, (6.0, 10.0)),  # the set before the modes' pull
    ("robust_adrc", {**PAPER_ESO, "Ks": 40.0, "Mc": 1.0}, True, 20.0, (10.0, 16.0)),  # mode 1 at 4.4 rad/s
    ("robust_adrc", {}, True, 12.0, (6.0, 10.0)),  # the default set
    ("ladrc", {}, True, 12.0, (6.0, 10.0)),
    ("robust_adrc", {"Mc": 1.0}, True, 20.0, (10.0, 16.0)),
    ("robust_adrc", {"pull_gain": 0.8}, False, 12.0, (6.0, 10.0)),  # the pull under-cancelled
    ("computed_torque", {}, True, 12.0, (6.0, 10.0)),
    ("computed_torque", {"zeta": 0.03}, True, 12.0, (6.0, 10.0)),
]


@pytest.mark.parametrize(("law", "params", "stable", "duration", "windows"), GRID)
def test_verdict_and_growth_rate_agree_with_the_batch_simulation(law, params, stable, duration, windows):
    # a 10 mrad prefiltered step: the loop stays in the small-signal range the certificate covers
    cert = certify(RunConfig.from_values(law, **params))
    assert cert.stable is stable
    worst = cert.poles[0]
    assert worst.dominant.startswith("mode")
    r = run(law, duration=duration, profile="step", q1=0.01, **params)
    measured = envelope_rate(r, int(worst.dominant.removeprefix("mode")), *windows)
    predicted = math.log(worst.magnitude) / cert.h
    assert (measured < 0.0) is stable
    assert measured == pytest.approx(predicted, rel=0.1, abs=0.005)


def test_without_modal_damping_the_first_mode_is_left_near_its_clamped_frequency_and_pumped():
    omega_1 = ArmModel(TABLE_I).omega_clamped[0]
    hub_only = certify(RunConfig.from_values("ladrc", **PAPER_ESO, kf=0.0)).poles[0]
    assert hub_only.dominant == "mode1" and hub_only.magnitude > 1.0
    assert hub_only.frequency == pytest.approx(omega_1, rel=0.02)  # the hub acts as a clamp
    damped = [p for p in certify(RunConfig.from_values("ladrc", **PAPER_ESO, kf=20.0)).poles
              if p.dominant == "mode1"]
    assert max(p.magnitude for p in damped) < 1.0


@pytest.mark.parametrize(("kf", "stable"), [(20.0, True), (0.0, False)])
def test_relay_verdict_agrees_with_the_default_move(kf, stable):
    cert = certify(RunConfig.from_values("robust_adrc", **PAPER_ESO, phi=0.0, Ks=1.0, kf=kf))
    assert cert.relay is not None and cert.stable is stable
    r = run("robust_adrc", duration=30.0, **PAPER_ESO, phi=0.0, Ks=1.0, kf=kf)
    E = mode_energy(r, 1)
    late, early = (float(np.max(E[(r.t >= t) & (r.t < t + 5.0)])) for t in (25.0, 10.0))
    assert (late < 0.5 * early) if stable else (late > 2.0 * early)


def test_relay_chatter_is_the_predicted_period_two_limit_cycle():
    relay = certify(RunConfig.from_values("robust_adrc", phi=0.0, Ks=1.0, kf=20.0)).relay
    assert relay is not None and relay.chatter_frequency == pytest.approx(math.pi / H)
    s = run("robust_adrc", duration=10.0, phi=0.0, Ks=1.0, kf=20.0).s[-1000:]
    assert np.mean(np.sign(s[1:]) != np.sign(s[:-1])) > 0.95  # alternating, with rare slips
    assert float(np.median(np.abs(np.diff(s)))) / 2.0 == pytest.approx(relay.chatter_amplitude, rel=0.2)


def test_a_law_without_position_feedback_is_marginal_with_an_integrator():
    cert = certify(RunConfig.from_values("robust_adrc", **PAPER_ESO, phi=0.05, Ks=0.0))  # no reaching term
    assert not cert.stable and cert.verdict.startswith("marginal")
    assert cert.poles[0].note.startswith("integrator") and cert.poles[0].z == pytest.approx(1.0, abs=1e-9)
    assert cert.delay_margin is None and cert.b_ratio_range is None


def test_delay_margin_and_b_range_bound_the_stable_set():
    config = RunConfig.from_values("ladrc", kf=20.0)
    cert = certify(config)
    assert cert.delay_margin is not None and 0 < cert.delay_margin < 50
    assert certify(config, cert.delay_margin).stable and not certify(config, cert.delay_margin + 1).stable
    assert cert.b_ratio_range is not None
    low, high = cert.b_ratio_range
    assert low < cert.b_model / cert.b_hat < high
    loop = build_loop(config)
    nominal = cert.b_model / cert.b_hat
    for ratio, ok in ((low * 1.01, True), (low * 0.99, False), (high * 0.99, True), (high * 1.01, False)):
        rho = float(np.max(np.abs(np.linalg.eigvals(loop.matrix(0, ratio / nominal)))))
        assert (rho < 1.0) is ok


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_json_reports_an_unstable_loop_with_exit_3(capsys):
    code, out, _ = run_cli(capsys, "stability", "--law", "ladrc", "kf=0", "observer_modes=0", "omega0=250",
                           "--json")
    assert code == 3  # a script gates on the verdict (README "Command line")
    data = json.loads(out)
    assert data["stable"] is False and data["law"] == "ladrc" and data["preset"] == "default"
    assert data["parameters"]["law"]["kf"] == 0.0 and data["delay_margin_samples"] is None
    assert data["spectral_radius"] > 1.0 and data["b_ratio_range"] is None
    pole = data["poles"][0]
    assert set(pole) >= {"z_real", "z_imag", "magnitude", "frequency_rad_s", "damping"}
    assert pole["magnitude"] == pytest.approx(math.hypot(pole["z_real"], pole["z_imag"]))


def test_cli_table_has_the_poles_margins_and_verdict(capsys):
    code, out, _ = run_cli(capsys, "stability", "--law", "ladrc", "kf=20", "--delay", "1")
    assert code == 0
    for text in (
        "delay 1 sample",
        "mode1",
        "spectral radius:",
        "delay margin:",
        "b/b_hat range:",
        "verdict: stable",
    ):
        assert text in out


@pytest.mark.parametrize(
    ("argv", "name"), [(["kf=-1"], "kf"), (["--delay", "-1"], "delay"), (["mass=1"], "mass")]
)
def test_cli_refuses_bad_input_with_exit_2_naming_it(capsys, argv, name):
    code, out, err = run_cli(capsys, "stability", *argv)
    assert code == 2 and out == "" and name in err


# computed torque on the Table I arm (zeta = 0) leaves mode 1 with a 480 s time constant: its stationary
# response takes hours to reach, so it is checked on the damped arm
@pytest.mark.parametrize(
    ("law", "params"), [("ladrc", {"kf": 20.0}), ("robust_adrc", {}), ("computed_torque", {"zeta": 0.03}),
                        ("robust_adrc", {"observer_modes": 1, "omega0": 50.0, "lam": 40.0, "Ks": 10.0})]
)
def test_encoder_noise_is_the_batch_loops_response_to_white_noise_of_the_quantisation_variance(law, params):
    """The certificate's encoder-noise figures (stability.encoder_noise) against the batch loop at rest
    driven by white noise of the variance step^2/12 of a 4096-count encoder: the linear prediction, not a
    fit (20 s, the first 2 s left out while the loop settles). The torque change is nearly white and its
    RMS settles within the run; the torque and the hub angle carry the slow poles (seconds), whose RMS over
    18 s is within about 10 % of the stationary one."""
    cert = certify(RunConfig.from_values(law, **params))
    step = 2.0 * math.pi / 4096
    r = run(law, duration=20.0, profile="step", q1=0.0, noise_std=step / math.sqrt(12.0), seed=3, **params)
    late = r.t >= 2.0
    tau = r.tau[late]
    assert cert.noise is not None and cert.noise.counts == 4096
    assert np.sqrt(np.mean(np.diff(tau) ** 2)) == pytest.approx(cert.noise.torque_change_rms, rel=0.05)
    assert np.sqrt(np.mean(tau**2)) == pytest.approx(cert.noise.torque_rms, rel=0.15)
    assert np.sqrt(np.mean(r.q[late, 0] ** 2)) == pytest.approx(cert.noise.hub_rms, rel=0.15)


def test_encoder_noise_bounds_the_quantised_default_move_and_an_unstable_loop_has_none():
    """Quantisation is white noise only while the hub crosses counts between samples: over the default move
    on 4096 counts the torque changes by less than the white-noise figure, and by more than half of it."""
    cert = certify(RunConfig.from_values("robust_adrc", encoder_counts=4096))
    measured = float(np.sqrt(np.mean(np.diff(run("robust_adrc", encoder_counts=4096).tau) ** 2)))
    assert 0.5 * cert.noise.torque_change_rms < measured < cert.noise.torque_change_rms
    assert certify(RunConfig.from_values("ladrc", **PAPER_ESO, kf=0.0)).noise is None


QUIET = {"observer_modes": 1, "omega0": 50.0, "lam": 40.0, "Ks": 10.0}
TABLE_I_MODEL = {"model.EI": 12.85, "model.Mc": 0.3, "model.I_M": 0.02}


@pytest.mark.parametrize("truth", [{"EI": 10.28}, {"EI": 15.42}, {"Mc": 0.0}, {"Mc": 1.0}, {"I_M": 0.016},
                                   {"I_M": 0.024}])
def test_the_quiet_set_with_the_pull_designed_for_a_stiffer_link_holds_the_model_error_set(truth):
    """The quiet observer set with pull_gain 1.2 on the Table I model, against arms whose EI, payload or hub
    inertia differ by 20 % (EI, I_M) or by the payload range (Mc 0 and 1 kg): stable with a delay margin of
    at least 8 samples in every one, where the model's own pull (gain 1) loses mode 1 to a link 20 % stiffer.
    (The batch loop agrees: test_loop_matrix_reproduces_the_batch_loop_from_a_small_deflection.)"""
    cert = certify(RunConfig.from_values("robust_adrc", **QUIET, pull_gain=1.2, **truth, **TABLE_I_MODEL))
    assert cert.stable and cert.delay_margin is not None and cert.delay_margin >= 8, cert.table()
    if truth == {"EI": 15.42}:
        plain = certify(RunConfig.from_values("robust_adrc", **QUIET, pull_gain=1.0, **truth,
                                              **TABLE_I_MODEL))
        assert not plain.stable and "mode1" in plain.verdict

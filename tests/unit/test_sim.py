"""Plant wrapper and batch closed loop: tracking of the default move, parameter routing and refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink.control import PAPER, b_hat
from flexlink.errors import ModelError, ParameterError
from flexlink.model import TABLE_I, ArmModel
from flexlink.model.plant import MAX_OMEGA_DT, Plant, default_substeps
from flexlink.sim import RunConfig, hub_measurement, run


def test_plant_applies_zero_torque_for_non_finite_commands_and_counts_them():
    plant, twin = Plant(TABLE_I), Plant(TABLE_I)
    for tau in (math.nan, math.inf, -math.inf):
        assert plant.advance(tau) is False
        twin.advance(0.0)
    assert plant.rejected_torques == 3
    np.testing.assert_array_equal(plant.x, twin.x)
    assert plant.advance(0.1) is True and plant.rejected_torques == 3


def test_plant_reports_the_hub_acceleration_at_the_start_of_each_period():
    plant = Plant(TABLE_I, x0=np.array([0.0, 0.01, 0.0, 1.0, 0.0, 0.0]))
    expected = plant.model.derivative(plant.x, 0.3)[3]
    plant.advance(0.3)
    assert plant.hub_acceleration == pytest.approx(expected, rel=1e-12)


def test_payload_change_keeps_the_state_and_changes_the_dynamics():
    plant = Plant(TABLE_I, x0=np.array([0.1, 0.01, 0.0, 1.0, 0.0, 0.0]))
    before = plant.x.copy()
    plant.set_payload(Mc=0.6)
    np.testing.assert_array_equal(plant.x, before)
    assert plant.model.params.Mc == 0.6
    assert plant.model.I_t == pytest.approx(ArmModel(TABLE_I).I_t + 0.3 * TABLE_I.L**2)
    with pytest.raises(ParameterError, match="only Mc, Ic and rc"):
        plant.set_payload(EI=1.0)


def test_default_substeps_bound_omega_dt():
    model = ArmModel(TABLE_I)
    n = default_substeps(model, 1e-3)
    assert max(model.omega_free) * 1e-3 / n <= MAX_OMEGA_DT < max(model.omega_free) * 1e-3 / (n - 1 or 0.5)


def test_plant_raises_when_the_state_leaves_the_model():
    plant = Plant(TABLE_I, x0=np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0]))  # 50 m tip deflection
    with pytest.raises(ModelError, match="non-finite"):
        for _ in range(1000):
            before, steps = plant.x.copy(), plant.steps
            plant.advance(0.0)
    # the period that failed changed nothing: the last finite state stands
    assert np.isfinite(before).all() and np.array_equal(plant.x, before) and plant.steps == steps


def test_hub_only_robust_adrc_tracks_the_default_move_to_well_under_a_milliradian():
    r = run("robust_adrc", kf=0.0)  # the paper's hub-only law (measured MAE 2.4e-4, SSE 1.4e-4 rad)
    m = r.metrics()["q_r"]
    assert m["MAE"] < 4e-4 and m["SSE"] < 2e-4
    assert r.ref[-1, 0] == pytest.approx(math.pi / 4)
    assert not r.saturated.any()


def paper_eso(law: str) -> dict:
    """The default set before the modes' pull: the paper's ESO at its 250 rad/s (robust ADRC: Ks 40)."""
    return {"observer_modes": 0, "omega0": 250.0, **({"Ks": 40.0} if law == "robust_adrc" else {})}


@pytest.mark.parametrize("law", ["robust_adrc", "ladrc"])
def test_default_set_lets_the_hub_yield_to_damp_the_link_and_settles(law):
    # kf = 30: on the composite surface the hub error follows kf m.q_f / lam during the move (measured
    # 1.6-1.7 mrad at most), the price of taking energy out of the link; it settles as the link does (q_r SSE
    # at 10 s 7e-6 robust, 3.3e-5 LADRC; q_f1 SSE 1.2e-5 m, 5.5e-5 m)
    m = run(law).metrics()
    assert m["q_r"]["MAE"] < 2.5e-3 and m["q_r"]["SSE"] < 3e-4
    assert m["q_f1"]["SSE"] < 1e-4
    # on the paper's ESO, kf is what takes the energy out of the link (with the modes' pull the observer
    # does too: test_with_the_modes_pull_the_undamped_first_mode_decays_without_kf)
    paper = run(law, **paper_eso(law)).metrics()
    assert paper["q_f1"]["MAE"] < run(law, **paper_eso(law), kf=0.0).metrics()["q_f1"]["MAE"]


def test_paper_set_saturates_and_barely_tracks_on_the_modelled_arm():
    # b = 1/M_r* of Table I is about 47, far above b_max = 10: A2 fails and the switching gain explodes
    r = run("robust_adrc", "paper")
    assert r.saturated.mean() > 0.9
    assert r.metrics()["q_r"]["MAE"] > 0.1


@pytest.mark.parametrize("law", ["ladrc", "computed_torque"])
def test_baselines_track_the_default_move(law):
    assert run(law, **({} if law == "computed_torque" else {"kf": 0.0})).metrics()["q_r"]["MAE"] < 1e-3


def test_same_seed_gives_identical_runs_and_another_seed_differs():
    kw = dict(duration=1.0, disturbance_std=0.01, noise_std=1e-6)
    a, b, c = run(seed=3, **kw), run(seed=3, **kw), run(seed=4, **kw)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert not np.array_equal(a.q, c.q)


def test_eso_estimates_track_the_plant_in_closed_loop():
    est = run("robust_adrc", duration=3.0).estimation()
    assert est["x1"] < 1e-5 and est["x2"] < 1e-2


def test_payload_change_mid_run_is_rejected_by_the_robust_law():
    # the payload doubles mid-move (0.3 -> 0.6 kg at 2 s): the hub-only law's worst error grows by 11 %
    # (2.44e-4 -> 2.71e-4 rad measured), well under a milliradian
    changed = run("robust_adrc", payload_time=2.0, payload_Mc=0.6, kf=0.0).metrics()["q_r"]["MAE"]
    assert changed < 1.25 * run("robust_adrc", kf=0.0).metrics()["q_r"]["MAE"] and changed < 4e-4


def test_run_config_routes_names_to_their_groups():
    cfg = RunConfig.from_values("ladrc", Mc=0.5, omega0=200, b0=40, q1=1.0, duration=2)
    assert cfg.arm.Mc == 0.5 and cfg.eso["omega0"] == 200.0 and cfg.trajectory["q1"] == 1.0
    assert cfg.eso["b0"] == cfg.law_params["b0"] == 40.0  # b0 means the same in the ESO and LADRC
    assert cfg.sim["duration"] == 2.0


def test_model_names_give_the_laws_and_observers_another_arm_than_the_plants():
    """model.* (issue 19's model error): the plant keeps its arm, the laws and observers believe the arm with
    the model.* given, in the plant's mode basis; without model.* they believe the plant's arm itself."""
    cfg = RunConfig.from_values("robust_adrc", EI=10.0, **{"model.EI": 12.85, "model.Mc": 1.0})
    assert (cfg.arm.EI, cfg.arm.Mc) == (10.0, 0.3) and (cfg.believed.EI, cfg.believed.Mc) == (12.85, 1.0)
    truth = ArmModel(cfg.arm)
    belief = cfg.belief(truth)
    assert belief.params == cfg.believed and belief.coupling != truth.coupling
    assert RunConfig.from_values("robust_adrc", EI=10.0).belief(truth) is truth
    quiet = {"observer_modes": 1, "omega0": 50.0, "lam": 40.0, "Ks": 10.0, "duration": 2.0}
    wrong, right = run("robust_adrc", **quiet, **{"model.EI": 10.0}), run("robust_adrc", **quiet)
    assert np.array_equal(wrong.q[0], right.q[0]) and not np.array_equal(wrong.tau, right.tau)


@pytest.mark.parametrize(("values", "match"), [
    ({"model.modes": 3}, "model.modes: the model's coordinates are the plant's"),
    ({"model.L": 0.9}, r"model\.\*: basis"),
    ({"model.EI": -1.0}, "model.EI: must be > 0"),
])
def test_a_model_the_plants_coordinates_cannot_describe_is_refused(values, match):
    with pytest.raises(ParameterError, match=match):
        RunConfig.from_values("robust_adrc", **values)


def test_robust_adrc_observer_uses_b_hat_of_the_band():
    cfg = RunConfig.from_values("robust_adrc", "paper")
    assert cfg.eso["b0"] == pytest.approx(b_hat(PAPER["b_min"], PAPER["b_max"]))
    assert cfg.law_params["lam"] == PAPER["lam"]


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"Kp": 1.0}, "unknown parameter 'Kp' for law robust_adrc"),
        ({"Ks": -1.0}, "Ks: must be >= 0"),
        ({"b_min": 60.0}, "b_min must be <= b_max"),
        ({"L": 0.0}, "L: must be > 0"),
        ({"duration": math.nan}, "duration: must be finite"),
        ({"profile": "ramp"}, "profile"),
    ],
)
def test_run_config_refuses_bad_values_with_the_reason(values, match):
    with pytest.raises(ParameterError, match=match):
        RunConfig.from_values("robust_adrc", **values)


def test_unknown_law_and_preset_are_refused():
    with pytest.raises(ParameterError, match="unknown law 'pid'"):
        RunConfig.from_values("pid")
    with pytest.raises(ParameterError, match="preset"):
        RunConfig.from_values("ladrc", preset="best")


def _peak(r, start: float, end: float) -> float:
    window = (r.t >= start) & (r.t < end)
    return float(np.max(np.abs(r.q[window, 1])))


@pytest.mark.parametrize("law", ["robust_adrc", "ladrc"])
def test_eso_loops_pump_the_undamped_first_mode(law):
    # Finding: on the paper's undamped model (zeta = 0) the loops on the paper's ESO add negative damping to
    # mode 1; the residual vibration after the move grows (the 10 s default run only shows its start).
    r = run(law, duration=20.0, kf=0.0, **paper_eso(law))
    assert _peak(r, 15.0, 20.0) > 3 * _peak(r, 5.0, 10.0)


@pytest.mark.parametrize("law", ["robust_adrc", "ladrc"])
def test_with_the_modes_pull_the_undamped_first_mode_decays_without_kf(law):
    # the default set's observer computes mode 1's pull (pull_gain 1.2) instead of chasing it in f_hat: the
    # loop no longer pumps the mode (peak 4.6e-4 m in 5-10 s, 2e-7 m or less in 15-20 s, measured); kf is
    # kept for what the model gets wrong (tests/unit/test_stability.py, the model-error set)
    r = run(law, duration=20.0, kf=0.0)
    assert _peak(r, 15.0, 20.0) < 0.01 * _peak(r, 5.0, 10.0)


@pytest.mark.parametrize("law", ["robust_adrc", "ladrc"])
def test_modal_damping_makes_the_vibration_decay_on_the_undamped_model(law):
    r = run(law, duration=20.0, **paper_eso(law))  # zeta = 0, the default kf = 30, on the paper's ESO
    assert _peak(r, 15.0, 20.0) < 0.8 * _peak(r, 5.0, 10.0)
    assert _peak(r, 15.0, 20.0) < 0.05 * _peak(run(law, duration=20.0, kf=0.0, **paper_eso(law)), 15.0, 20.0)


@pytest.mark.parametrize("law", ["robust_adrc", "ladrc", "computed_torque"])
def test_with_flexgage_damping_the_residual_vibration_decays(law):
    r = run(law, duration=20.0, zeta=0.03)
    assert _peak(r, 15.0, 20.0) < _peak(r, 5.0, 10.0)


def test_hub_measurement_rounds_to_the_encoder_step_with_the_uniform_quantiser_rms():
    step = 2 * math.pi / 4096
    assert hub_measurement(0.3, 0.0, 0) == 0.3  # ideal sensor
    assert hub_measurement(0.3, 1e-4, 0) == 0.3 + 1e-4
    y = hub_measurement(0.3, 0.0, 4096)
    assert y / step == pytest.approx(round(y / step), abs=1e-9) and abs(y - 0.3) <= step / 2
    angles = np.random.default_rng(2).uniform(-1.0, 1.0, 20000)
    errors = np.array([hub_measurement(a, 0.0, 4096) - a for a in angles])
    # a centred quantiser's error is uniform on [-step/2, step/2]: RMS step / sqrt(12) = 0.44 mrad
    assert np.sqrt(np.mean(errors**2)) == pytest.approx(step / math.sqrt(12), rel=0.02)
    assert abs(errors.mean()) < 0.02 * step


def test_every_law_sees_the_quantised_hub_angle():
    step = 2 * math.pi / 4096
    for law in ("ladrc", "computed_torque"):
        r = run(law, duration=1.0, encoder_counts=4096)
        # the ESO's input and the law's q_r are encoder readings; computed torque, which reads q_r itself,
        # differs from its run on the true angle (before, it read the truth whatever the sensor)
        assert not np.array_equal(r.tau, run(law, duration=1.0).tau)
    r = run("robust_adrc", duration=1.0, encoder_counts=4096, omega0=50.0)
    assert np.max(np.abs(r.est[:, 0] - r.q[:, 0])) < 5 * step


def test_simulate_reports_its_progress_each_simulated_second():
    seen: list[float] = []
    with_progress = run("robust_adrc", progress=seen.append, duration=3.0)
    assert seen == pytest.approx([0.0, 1.0, 2.0, 3.0])  # samples 0, 1000, 2000, 3000 of 3001
    np.testing.assert_array_equal(with_progress.q, run("robust_adrc", duration=3.0).q)  # and changes nothing

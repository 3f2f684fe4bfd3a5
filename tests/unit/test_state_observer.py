"""Computed torque's state observer (flexlink.control.state_observer): the arm's q, dq from the measured hub
angle and the applied torque, and computed torque acting on it in the batch loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink.control.state_observer import StateObserver
from flexlink.errors import ControlError, ModelError
from flexlink.model.arm import TABLE_I, ArmModel
from flexlink.model.plant import Plant
from flexlink.sim import hub_measurement, run

H = 1e-3
MODEL = ArmModel(TABLE_I)


def test_it_estimates_the_modes_it_never_measures():
    # open loop from rest: torque pulses excite both modes; only the 4096-count hub angle is measured
    plant, obs = Plant(TABLE_I, H), StateObserver(MODEL, H)
    rng = np.random.default_rng(3)
    tau, errors, truth = 0.0, [], []
    for k in range(3000):
        x = plant.x.copy()
        q, dq = obs.update(hub_measurement(float(x[0]), 0.0, 4096), tau)
        if k >= 1000:  # after the filter's transient
            errors.append(np.concatenate([q, dq]) - x)
            truth.append(x)
        tau = 0.05 * rng.standard_normal() if k % 50 == 0 else tau
        plant.advance(tau)
    err, amp = np.sqrt(np.mean(np.square(errors), axis=0)), np.sqrt(np.mean(np.square(truth), axis=0))
    n = MODEL.n
    assert err[1] < 0.1 * amp[1]  # q_f1 to within 10 % RMS (measured 3 %)
    assert err[n + 1] < 0.35 * amp[n + 1]  # dq_f1 (measured 22 %: the steps' fast content)
    assert err[0] < 2 * math.pi / 4096  # the hub angle to within one count


def test_first_sample_sets_the_hub_angle_and_bad_input_changes_nothing():
    obs = StateObserver(MODEL, H)
    q, dq = obs.update(0.3, 0.0)
    assert q[0] == 0.3 and not q[1:].any() and not dq.any()
    before = obs.x.copy()
    for bad in ((math.nan, 0.0), (0.3, math.inf)):
        with pytest.raises(ControlError, match="non-finite"):
            obs.update(*bad)
        np.testing.assert_array_equal(obs.x, before)
    with pytest.raises(ControlError, match="periods"):
        obs.update(0.3, 0.0, periods=0)
    np.testing.assert_array_equal(obs.x, before)


def test_a_gap_is_predicted_over_with_the_torque_held():
    # the m-period prediction equals m single predictions without corrections when the measurement agrees
    a, b = StateObserver(MODEL, H), StateObserver(MODEL, H)
    a.update(0.0, 0.0)
    b.update(0.0, 0.0)
    x = a.x.copy()
    for _ in range(5):
        x = a.Ad @ x + a.Bd * 0.2
    qb, dqb = b.update(float(x[0]), 0.2, periods=5)
    np.testing.assert_allclose(np.concatenate([qb, dqb]), x, atol=1e-12)


def test_a_hub_without_coupling_to_the_link_is_refused():
    class Decoupled(ArmModel):
        def mass_matrix(self, q):
            M = super().mass_matrix(q)
            M[0, 1:] = M[1:, 0] = 0.0
            return M

    with pytest.raises(ModelError, match="not observable"):
        StateObserver(Decoupled(TABLE_I), H)


def test_computed_torque_acts_on_the_measurement_not_the_truth():
    # the encoder's quantisation reaches computed torque's command now (it read the true state before)
    ideal, quantised = run("computed_torque"), run("computed_torque", encoder_counts=4096)
    change = lambda r: float(np.sqrt(np.mean(np.diff(r.tau) ** 2)))  # noqa: E731
    assert change(quantised) > 10 * change(ideal)
    assert quantised.metrics()["q_r"]["RMSE"] < 1.5e-3  # and it still tracks (measured 1.2 mrad)


def test_for_model_continues_the_estimate_on_the_new_model():
    obs = StateObserver(MODEL, H)
    obs.update(0.1, 0.0)
    obs.update(0.1001, 0.2)
    heavy = ArmModel(TABLE_I.replace(Mc=1.0))
    new = obs.for_model(heavy)
    np.testing.assert_array_equal(new.x, obs.x)
    assert not np.allclose(new.Ad, obs.Ad)  # the heavier tip moves the modes
    q, _ = new.update(0.1002, 0.2)  # a correction, not a restart at the measurement
    assert q[0] != 0.1002

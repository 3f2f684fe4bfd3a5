"""The four nodes in lockstep over real DDS reproduce the batch closed loop, deterministically, and
retuning through the parameter services changes the running loop at the next sample."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control import ESO_PARAMS
from flexlink.ros.convert import to_ns
from flexlink.sim import run as batch_run

H_NS = 1_000_000
ESO_DEFAULTS = {spec.name: spec.default for spec in ESO_PARAMS}


def _arrays(out: dict) -> dict[str, np.ndarray]:
    return {
        "t_ns": np.array([to_ns(m.header.stamp) for m in out["joint_states"]]),
        "q": np.array([m.position for m in out["joint_states"]]),
        "effort": np.array([m.effort[0] for m in out["joint_states"]]),
        "ref": np.array([(m.position, m.velocity, m.acceleration) for m in out["reference"]]),
        "est": np.array([(m.x1_hat, m.x2_hat, m.f_hat) for m in out["eso/estimate"]]),
        "tau": np.array([m.data for m in out["torque_command"]]),
        "status_tau": np.array([m.tau for m in out["controller/status"]]),
        "status_ns": np.array([to_ns(m.header.stamp) for m in out["controller/status"]]),
    }


def test_lockstep_graph_reproduces_the_batch_closed_loop(ros):
    """Same objects in the same order as flexlink.sim.simulate: the numbers agree to rounding.

    The only difference is the sample time the trajectory sees: the batch loop evaluates the reference
    at k * h, the node at stamp_ns / 1e9; the two doubles differ in the last bit for about one sample
    in eight, so the reference and everything downstream agree to rounding (measured: q 3e-17 rad,
    tau 4e-15 N m, f_hat 1e-13 rad/s^2), not bit for bit.
    """
    duration, values = 2.0, dict(disturbance_std=0.02, seed=7)
    out = ros.lockstep(duration, plant=values)
    batch = batch_run("robust_adrc", duration=duration, **values)
    a = _arrays(out)
    n = len(batch.t)
    assert len(a["q"]) == n and len(a["tau"]) == n
    np.testing.assert_array_equal(a["t_ns"], np.arange(n) * H_NS)
    np.testing.assert_array_equal(a["status_ns"], a["t_ns"])  # one command per state, stamped with it
    np.testing.assert_allclose(a["ref"], batch.ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a["est"], batch.est, rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(a["tau"], batch.tau, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a["status_tau"], a["tau"])
    np.testing.assert_array_equal(a["effort"][1:], a["tau"][:-1])  # effort = torque applied last period
    np.testing.assert_allclose(a["q"], batch.q, rtol=0, atol=1e-15)
    error = a["q"][:, 0] - a["ref"][:, 0]
    batch_error = batch.q[:, 0] - batch.ref[:, 0]
    np.testing.assert_allclose(error, batch_error, rtol=0, atol=1e-15)
    assert np.max(np.abs(error)) < 2e-3  # the default set tracks the move, the hub yielding to damp the link


@pytest.mark.parametrize("law", ["ladrc", "computed_torque"])
def test_the_other_laws_in_the_graph_match_the_batch_loop_too(ros, law):
    """computed_torque pairs joint_states (not the estimate) with the reference."""
    out = ros.lockstep(0.5, controller={"law": law})
    batch = batch_run(law, duration=0.5)
    a = _arrays(out)
    assert {m.law for m in out["controller/status"]} == {law}
    np.testing.assert_allclose(a["tau"], batch.tau, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a["q"], batch.q, rtol=0, atol=1e-15)


def test_same_parameters_and_seed_give_identical_payloads_on_every_topic(ros):
    values = dict(disturbance_std=0.02, noise_std=1e-5, seed=3)
    first = ros.lockstep(0.5, plant=values)
    second = ros.lockstep(0.5, plant=values)
    for topic in ("joint_states", "reference", "eso/estimate", "torque_command", "controller/status",
                  "/clock"):
        a, b = first["raw/" + topic], second["raw/" + topic]
        assert len(a) > 0 and a == b, f"{topic}: payloads differ between identical runs"
    other = ros.lockstep(0.5, plant={**values, "seed": 4})
    assert other["raw/joint_states"] != first["raw/joint_states"]


def test_in_one_container_the_graph_gives_the_dds_paths_payloads_and_leaves_shared_messages_alone(ros):
    """The four nodes on one executor hand each other message objects (flexlink.ros.intra): the payloads
    are those of the graph over DDS, byte for byte, and no node modifies a message it received (the
    audit serializes each one before and after every callback; a change would end the run)."""
    values = dict(disturbance_std=0.02, noise_std=1e-5, seed=3)
    shared = ros.lockstep(0.5, plant=values, container=True, audit=True)
    dds = ros.lockstep(0.5, plant=values)
    assert shared["plant"].stats == dds["plant"].stats
    for topic in ("joint_states", "reference", "eso/estimate", "torque_command", "controller/status",
                  "/clock"):
        a, b = shared["raw/" + topic], dds["raw/" + topic]
        assert len(a) == len(b) > 0 and a == b, f"{topic}: the container's payloads differ from DDS's"


def test_retuning_through_the_parameter_service_changes_the_running_loop(ros):
    """Ks and omega0 set mid-run via SetParameters: the ESO reports the new bandwidth from the next
    sample on, and the controller's torque departs from an untouched run's after the change."""
    changed_at: dict[str, int] = {}

    def retune(plant) -> None:
        ros.wait_for(lambda: plant.plant.steps >= 100, what="100 steps")
        assert ros.set_param("eso", "omega0", 150).successful  # an integer for a double, as ros2 param sends
        assert ros.set_param("controller", "Ks", 3.0).successful
        changed_at["step"] = plant.plant.steps
        assert ros.get_param("eso", "omega0") == 150.0
        assert ros.get_param("controller", "Ks") == 3.0

    tuned = ros.lockstep(0.4, during=retune)
    est = np.array([m.omega0 for m in tuned["eso/estimate"]])
    k = changed_at["step"]
    assert set(est[:100]) == {ESO_DEFAULTS["omega0"]} and est[-1] == 150.0
    switch = int(np.argmax(est == 150.0))
    assert 100 <= switch <= k + 1 and set(est[switch:]) == {150.0}
    untouched = batch_run("robust_adrc", duration=0.4)
    tau = np.array([m.data for m in tuned["torque_command"]])
    np.testing.assert_allclose(tau[:100], untouched.tau[:100], atol=1e-9)
    assert np.max(np.abs(tau[k + 2:] - untouched.tau[k + 2:])) > 1e-3

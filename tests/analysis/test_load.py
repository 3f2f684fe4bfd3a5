"""load_run: a bag becomes arrays aligned by header stamp, equal to the run that was recorded."""

from __future__ import annotations

import numpy as np
import pytest
from analysis_bags import REFERENCE_BAG, assert_same_metrics, write_run

from flexlink import metrics
from flexlink.analysis import AnalysisError, load_run
from flexlink.analysis import raw as raw_module
from flexlink.analysis.cdr import message_columns
from flexlink.analysis.evaluate import table_v
from flexlink.analysis.load import match_topics
from flexlink.bag import open_reader, typestore


def test_arrays_equal_the_recorded_batch_run(bag10, sim10):
    run = load_run(bag10)
    np.testing.assert_array_equal(run.stamp_ns, np.arange(sim10.t.size) * 1_000_000)
    np.testing.assert_allclose(run.t, sim10.t, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(run.q, sim10.q)
    np.testing.assert_array_equal(run.dq, sim10.dq)
    np.testing.assert_array_equal(run.reference["position"], sim10.ref[:, 0])
    np.testing.assert_array_equal(run.reference["acceleration"], sim10.ref[:, 2])
    np.testing.assert_array_equal(run.eso["f_hat"], sim10.est[:, 2])
    np.testing.assert_array_equal(run.status["tau_unsaturated"], sim10.tau_unsaturated)
    np.testing.assert_array_equal(run.status["saturated"], sim10.saturated)
    # effort[0] of a state is the torque of the period that ended at it; tau is the one that starts at it
    np.testing.assert_array_equal(run.tau_prev, np.append(0.0, sim10.tau[:-1]))
    np.testing.assert_array_equal(run.tau, sim10.tau)  # the last one from controller/status
    assert run.laws == [(0.0, "robust_adrc")] and run.law == "robust_adrc"
    assert run.samples() == {k: sim10.t.size for k in ("joint_states", "reference", "eso/estimate",
                                                       "controller/status")}
    assert run.notes == []
    assert run.summary == {"mode": "lockstep", "steps": str(sim10.t.size - 1)}


def test_bulk_decoded_topics_equal_per_message_deserialization_of_the_bag(bag10):
    run = load_run(bag10)
    store = typestore()
    reader = open_reader(bag10)
    try:
        msgs = {}
        for conn, _, data in reader.messages():
            msgs.setdefault(conn.topic, []).append(store.deserialize_cdr(data, conn.msgtype))
    finally:
        reader.close()
    states = message_columns(store, "sensor_msgs/msg/JointState", msgs["/joint_states"])
    np.testing.assert_array_equal(run.q, states["position"])
    np.testing.assert_array_equal(run.tau_prev, states["effort"][:, 0])
    status = message_columns(store, "flexlink_msgs/msg/ControllerStatus", msgs["/controller/status"])
    for name in ("s", "u0", "tau", "lyapunov", "saturated", "stale", "law"):
        np.testing.assert_array_equal(run.status[name], status[name], err_msg=name)
    est = message_columns(store, "flexlink_msgs/msg/EsoEstimate", msgs["/eso/estimate"])
    for name in ("x1_hat", "x2_hat", "f_hat", "omega0", "b0"):
        np.testing.assert_array_equal(run.eso[name], est[name], err_msg=name)


def test_indexed_read_equals_the_rosbags_reader(bag10, monkeypatch):
    fast = load_run(bag10)
    monkeypatch.setattr(raw_module, "McapReader", type("NotMcap", (), {}))  # forces Reader.messages
    slow = load_run(bag10)
    for name in ("stamp_ns", "q", "dq", "tau", "tau_prev"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)
    for series in ("reference", "eso", "status"):
        for name, col in getattr(fast, series).columns.items():
            np.testing.assert_array_equal(col, getattr(slow, series)[name], err_msg=f"{series}.{name}")
    assert fast.parameter_changes == slow.parameter_changes


def test_compressed_bags_read_the_same(tmp_path, sim2):
    plain = load_run(write_run(tmp_path / "plain", sim2))
    packed = load_run(write_run(tmp_path / "zstd", sim2, compress=True))
    np.testing.assert_array_equal(plain.q, packed.q)
    np.testing.assert_array_equal(plain.status["s"], packed.status["s"])


def test_parameter_changes_are_placed_on_the_run_time_base(bag10):
    changes = load_run(bag10).parameter_changes
    assert [(c.node, c.name, c.value) for c in changes] == [("/controller", "Ks", 2.0),
                                                            ("/eso", "omega0", 200.0)]
    assert changes[0].t == pytest.approx(3.0, abs=1e-12)  # stamped in sim time
    # stamped on another clock: placed by its receive time, between the samples received around it
    assert changes[1].t == pytest.approx(7.0, abs=1e-3)


def test_repeated_stamps_are_kept_once(tmp_path, sim2):
    run = load_run(write_run(tmp_path / "repeats", sim2, repeat_first=3))
    assert run.t.size == sim2.t.size
    np.testing.assert_array_equal(run.q, sim2.q)
    assert any("3 repeated stamps kept once" in n for n in run.notes)


def test_a_law_switch_is_reported_with_its_time(tmp_path, sim2):
    run = load_run(write_run(tmp_path / "switch", sim2, law_switch=(1200, "computed_torque")))
    assert run.laws == [(0.0, "ladrc"), (pytest.approx(1.2), "computed_torque")]
    assert run.law == "ladrc -> computed_torque"


def test_topics_under_a_namespace_are_found_by_suffix(tmp_path, sim2):
    run = load_run(write_run(tmp_path / "ns", sim2, namespace="/arm1"))
    assert run.topics["joint_states"] == "/arm1/joint_states"
    assert run.topics["controller/status"] == "/arm1/controller/status"
    np.testing.assert_array_equal(run.q, sim2.q)


def test_several_namespaces_are_refused_unless_one_is_chosen(tmp_path, sim2):
    bag = write_run(tmp_path / "two", sim2, namespace="/arm1", extra_namespaces=["/arm2"])
    with pytest.raises(AnalysisError, match=r"joint_states is ambiguous: /arm1/joint_states, "
                                            r"/arm2/joint_states.*--namespace /arm1"):
        load_run(bag)
    assert load_run(bag, namespace="arm2").topics["reference"] == "/arm2/reference"
    with pytest.raises(AnalysisError, match="topic joint_states .* not in the bag in namespace /arm3"):
        load_run(bag, namespace="/arm3")


def test_match_topics_needs_the_type_too():
    topics = {"/joint_states": "sensor_msgs/msg/JointState", "/reference": "std_msgs/msg/Float64"}
    with pytest.raises(AnalysisError, match="/reference has type std_msgs/msg/Float64, not flexlink_msgs"):
        match_topics(topics)


def test_optional_topics_may_be_absent_and_are_noted(tmp_path, sim2):
    run = load_run(write_run(tmp_path / "bare", sim2, omit=("eso/estimate", "controller/status")))
    assert run.eso is None and run.status is None and run.law is None
    assert np.isnan(run.tau[-1])  # no controller/status for the last sample's torque
    notes = " ".join(run.notes)
    assert "eso/estimate is not in the bag: no f_hat figure" in notes
    assert "controller/status is not in the bag" in notes and "/parameter_events is not in the bag" in notes


def test_samples_without_a_reference_are_counted_and_left_out_of_the_metrics(tmp_path, sim2):
    lost = {5, 6, 700}
    run = load_run(write_run(tmp_path / "gaps", sim2, drop={"reference": lost, "eso/estimate": {9}}))
    keep = np.array([k not in lost for k in range(sim2.t.size)])
    np.testing.assert_array_equal(run.aligned, keep)
    assert np.isnan(run.reference["position"][5]) and np.isnan(run.eso["x1_hat"][9])
    assert run.samples()["reference"] == sim2.t.size - 3 and run.samples()["eso/estimate"] == sim2.t.size - 1
    assert f"/reference: 3 of {sim2.t.size} samples have no message" in run.notes
    assert_same_metrics(table_v(run), metrics.table_v(sim2.t[keep], sim2.ref[keep, 0], sim2.q[keep]))


def test_reference_bag_of_the_node_graph(tmp_path):
    run = load_run(REFERENCE_BAG)
    assert run.notes == []  # the real ROS serializer's messages are all read in bulk
    assert run.samples() == dict.fromkeys(("joint_states", "reference", "eso/estimate", "controller/status"),
                                          run.t.size)
    assert np.all(np.diff(run.stamp_ns) == 1_000_000)
    changes = {(c.node, c.name): c for c in run.parameter_changes}
    assert set(changes) >= {("/controller", "Ks"), ("/eso", "omega0")}
    assert 0.0 < changes[("/controller", "Ks")].t < changes[("/eso", "omega0")].t <= run.t[-1]
    # the online observer was retuned: its omega0 changes at the recorded parameter change
    k = int(np.flatnonzero(np.diff(run.eso["omega0"]))[0]) + 1
    assert run.eso["omega0"][k] == changes[("/eso", "omega0")].value
    assert abs(run.t[k] - changes[("/eso", "omega0")].t) <= 2e-3


def test_the_runs_arm_is_the_one_in_the_plants_summary_else_table_i(tmp_path, sim2):
    from dataclasses import asdict

    from flexlink.model import TABLE_I

    run = load_run(write_run(tmp_path / "arm", sim2))
    assert "arm.Mc" not in run.summary and run.arm() == TABLE_I  # a summary without the arm: Table I
    run.summary.update({f"arm.{k}": repr(v) for k, v in asdict(TABLE_I.replace(Mc=0.5, rc=0.02)).items()})
    assert run.arm() == TABLE_I.replace(Mc=0.5, rc=0.02)

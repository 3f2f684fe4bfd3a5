"""flexlink topic / node: the ros2cli counterparts over a running realtime graph, and their errors."""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np
import pytest
import yaml
from domain_coordinator import domain_id
from harness import Proc, flexlink, flexlink_path

from flexlink.ros.introspect import Interval, fill, message_type, to_yaml


@pytest.fixture(scope="module")
def graph_env() -> Iterator[dict[str, str]]:
    """One realtime sim graph for the module's tests (its duration is a bound, not a wait)."""
    with domain_id() as did:
        env = {**os.environ, "ROS_DOMAIN_ID": str(did), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        run = Proc(
            [flexlink_path(), "launch", "sim_robust_adrc", "--mode", "realtime", "--duration", "600"], env
        )
        try:
            run.wait_for_line("time starts", timeout=120)
            yield env
        finally:
            run.stop()
            run.kill()


def cli(env, *args: str, code: int = 0) -> str:
    """The command, given a generous discovery time unless the test sets its own (a found name returns at
    once; a loaded machine took more than 2 s to discover the graph)."""
    if "--spin-time" not in args:
        args = (*args, "--spin-time", "30")
    done = flexlink(*args, env=env, timeout=120)
    assert done.returncode == code, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    return done.stdout if code == 0 else done.stderr


def test_topic_list_shows_the_graph_topics_with_their_types(graph_env):
    out = cli(graph_env, "topic", "list", "-t").splitlines()
    for line in (
        "/joint_states [sensor_msgs/msg/JointState]",
        "/torque_command [std_msgs/msg/Float64]",
        "/controller/status [flexlink_msgs/msg/ControllerStatus]",
        "/clock [rosgraph_msgs/msg/Clock]",
    ):
        assert line in out


def test_topic_info_names_the_endpoints(graph_env):
    out = cli(graph_env, "topic", "info", "/joint_states", "-v")
    assert "Type: sensor_msgs/msg/JointState" in out and "Publisher count: 1" in out
    assert "Subscription count: 3" in out  # eso, controller, trajectory
    assert {"Node name: plant", "Node name: eso", "Node name: controller"} <= {
        x.strip() for x in out.splitlines()
    }


def test_topic_echo_prints_yaml_documents_and_one_field(graph_env):
    out = cli(graph_env, "topic", "echo", "/joint_states", "--once")
    assert out.endswith("---\n")
    msg = yaml.safe_load(out.rsplit("---", 1)[0])
    assert msg["name"] == ["hub", "mode1", "mode2"] and len(msg["position"]) == 3
    assert set(msg["header"]["stamp"]) == {"sec", "nanosec"}
    docs = cli(graph_env, "topic", "echo", "/joint_states", "--times", "2", "--field", "position").split(
        "---\n"
    )
    assert [len(yaml.safe_load(d)) for d in docs if d.strip()] == [3, 3]
    status = yaml.safe_load(cli(graph_env, "topic", "echo", "/controller/status", "--once").split("---")[0])
    assert status["law"] == "robust_adrc"  # flexlink's own message types too


def test_topic_hz_and_bw_report_the_rate_and_size_of_joint_states(graph_env):
    out = cli(graph_env, "topic", "hz", "/joint_states", "--duration", "3")
    last = [line for line in out.splitlines() if line.startswith("average rate:")][-1]
    assert float(last.split(":")[1]) > 100.0  # 1 kHz nominal; the figure itself is the benchmark's
    assert "min:" in out and "std dev:" in out and "window:" in out
    bw = cli(graph_env, "topic", "bw", "/joint_states", "--duration", "2")
    assert "/s from" in bw and "Message size mean: 148 B" in bw  # 3 joints: header, names, 9 doubles


def test_topic_pub_reaches_a_subscriber(graph_env):
    echo = Proc(
        [
            flexlink_path(),
            "topic",
            "echo",
            "/flexlink_test",
            "std_msgs/msg/Float64",
            "--times",
            "3",
            "--timeout",
            "60",
        ],
        graph_env,
    )
    try:
        cli(
            graph_env,
            "topic",
            "pub",
            "/flexlink_test",
            "std_msgs/msg/Float64",
            "{data: 0.5}",
            "--times",
            "3",
            "--rate",
            "5",
            "--spin-time",
            "30",
        )
        assert echo.finish(timeout=90) == 0, "".join(echo.lines)
        assert "".join(echo.lines).count("data: 0.5\n---") == 3
    finally:
        echo.kill()


def test_node_list_and_info(graph_env):
    assert {"/plant", "/eso", "/controller", "/trajectory"} <= set(cli(graph_env, "node", "list").split())
    info = cli(graph_env, "node", "info", "/controller")
    subs, pubs = info.split("Publishers:")[0], info.split("Publishers:")[1].split("Service Servers:")[0]
    assert "/joint_states: sensor_msgs/msg/JointState" in subs and "/torque_command" in pubs
    assert "/controller/set_parameters: rcl_interfaces/srv/SetParameters" in info


@pytest.mark.parametrize(
    "args, message",
    [
        (("topic", "echo", "/nope", "--once", "--spin-time", "0.5"), "topic '/nope' not found within 0.5 s"),
        (("topic", "echo", "/joint_states", "no_pkg/msg/X", "--once"), "'no_pkg/msg/X' is not installed"),
        (
            ("topic", "echo", "/joint_states", "--once", "--field", "positon"),
            "no field 'positon'; fields: header",
        ),
        (("topic", "pub", "/x", "std_msgs/msg/Float64", "{dat: 1}", "--once"), "Float64 has no field 'dat'"),
        (("topic", "pub", "/x", "std_msgs/msg/Float64", "{data: [", "--once"), "are not YAML"),
        (("node", "info", "/nobody", "--spin-time", "0.5"), "node '/nobody' not found"),
    ],
)
def test_bad_input_exits_2_with_the_reason(graph_env, args, message):
    assert message in cli(graph_env, *args, code=2)


def test_a_topic_with_several_types_asks_for_one(graph_env):
    pubs = [
        Proc([flexlink_path(), "topic", "pub", "/flexlink_two", t, "", "--rate", "10"], graph_env)
        for t in ("std_msgs/msg/Float64", "std_msgs/msg/String")
    ]
    try:
        for p in pubs:
            p.wait_for_line("beginning loop", timeout=60)
        # each echo is a new process whose discovery may see one publisher first (it then prints that type's
        # message): asked again until it has seen both, which it must report as an error
        for _ in range(20):
            done = flexlink("topic", "echo", "/flexlink_two", "--once", "--spin-time", "10", env=graph_env,
                            timeout=120)
            if done.returncode != 0:
                break
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stdout + done.stderr
        err = done.stderr
        assert "has several types" in err and "std_msgs/msg/Float64" in err and "std_msgs/msg/String" in err
    finally:
        for p in pubs:
            p.kill()


def test_interval_statistics_are_those_of_the_receive_times():
    t = np.cumsum(np.r_[0.0, np.random.default_rng(1).uniform(0.5e-3, 1.5e-3, 999)])
    stats = Interval(window=500)
    for k, x in enumerate(t):
        stats.add(float(x), 100 + k % 3)
    d = np.diff(t[-501:])  # the window: the last 500 intervals
    s = stats.rate()
    assert (
        s["window"] == 500 and s["rate"] == pytest.approx(1 / d.mean()) and s["std"] == pytest.approx(d.std())
    )
    assert (s["min"], s["max"]) == (pytest.approx(d.min()), pytest.approx(d.max()))
    assert stats.bandwidth()["mean"] == pytest.approx(np.mean([100 + k % 3 for k in range(500, 1000)]))


def test_yaml_and_fill_round_trip_a_nested_message():
    cls = message_type("sensor_msgs/msg/JointState")
    msg = fill(cls(), {"header": {"frame_id": "hub"}, "name": ["hub"], "position": [0.25]})
    assert yaml.safe_load(to_yaml(msg)) == {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "hub"},
        "name": ["hub"],
        "position": [0.25],
        "velocity": [],
        "effort": [],
    }
    assert message_type("std_msgs/Float64") is message_type("std_msgs/msg/Float64")

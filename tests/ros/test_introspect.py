"""The tools a ROS user reaches for, over one running graph: flexlink topic / node (the ros2cli
counterparts) and their errors, and the live view (flexlink launch --view) spoken to as the Foxglove app
does (tests/foxglove_client.py)."""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator

import numpy as np
import pytest
import yaml
from domain_coordinator import domain_id
from foxglove_client import Client
from harness import Proc, flexlink, flexlink_path
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from flexlink.model import TABLE_I
from flexlink.ros.tools.introspect import Interval, fill, message_type, to_yaml
from flexlink.scene import ArmScene
from flexlink.viewer import SCENE_TOPIC


@pytest.fixture(scope="module")
def graph() -> Iterator[tuple[dict[str, str], str]]:
    """(env, live view URL): one sim graph for the module's tests, with its live view on a free port (its
    duration is a bound, not a wait). Lockstep: these tools look at topics, not at timing, and a starved CI
    machine's realtime run failed several of them."""
    with domain_id() as did:
        env = {**os.environ, "ROS_DOMAIN_ID": str(did), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        run = Proc(
            [
                flexlink_path(),
                "launch",
                "sim_robust_adrc",
                "--mode",
                "lockstep",
                "--duration",
                "3600",
                "--view",
                "--view-port",
                "0",
            ],
            env,
        )
        try:
            url = re.search(r"live view: (ws://\S+)", run.wait_for_line("live view: ws://", timeout=120))
            run.wait_for_line("loop closed: time starts", timeout=120)
            yield env, url.group(1)
        finally:
            run.stop()
            run.kill()


@pytest.fixture(scope="module")
def graph_env(graph) -> dict[str, str]:
    return graph[0]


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
    # returns once discovery is quiet, not after --spin-time (cli gives the command 120 s): endpoint infos
    # compared by repr (their address) never looked settled, and every call took the whole spin time
    out = cli(graph_env, "topic", "info", "/joint_states", "-v", "--spin-time", "600")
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
            done = flexlink(
                "topic", "echo", "/flexlink_two", "--once", "--spin-time", "10", env=graph_env, timeout=120
            )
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


# --- the live view ---------------------------------------------------------------------------------------
GRAPH_TOPICS = (
    "/joint_states",
    "/reference",
    "/eso/estimate",
    "/torque_command",
    "/controller/status",
    "/clock",
    "/diagnostics",
    "/rosout",
    "/parameter_events",
)


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_the_live_view_advertises_every_graph_topic_as_cdr_and_the_scene(graph):
    with Client(graph[1]) as client:
        client.wait_for([*GRAPH_TOPICS, SCENE_TOPIC])
        assert client.server_info["name"] == "flexlink"
        for topic in GRAPH_TOPICS:
            c = client.channels[topic]
            assert (c["encoding"], c["schemaEncoding"]) == ("cdr", "ros2msg"), c
        js = client.channels["/joint_states"]
        assert js["schemaName"] == "sensor_msgs/msg/JointState"
        assert (
            js["schema"].startswith("std_msgs/Header header\n")
            and "MSG: builtin_interfaces/Time" in js["schema"]
        )
        assert client.channels[SCENE_TOPIC]["schemaName"] == "foxglove.SceneUpdate"


def test_the_live_view_forwards_every_joint_state_and_draws_the_scene_at_30_hz(graph):
    with Client(graph[1]) as client:
        client.wait_for(["/joint_states", SCENE_TOPIC])
        client.subscribe("/joint_states", SCENE_TOPIC)
        got = client.receive(lambda g: len(g["/joint_states"]) >= 3000 and len(g[SCENE_TOPIC]) >= 30)
        decode = client.decoder(SCENE_TOPIC)
    states = [deserialize_message(data, JointState) for _, data in got["/joint_states"]]
    assert len(states) >= 3000 and len(got[SCENE_TOPIC]) >= 30, {t: len(v) for t, v in got.items()}
    stamps = np.array([stamp_ns(m) for m in states])
    # the loop's topic goes out whole: consecutive samples, 1 ms apart (lockstep publishes every one)
    steps = np.diff(stamps)
    assert (steps == 1_000_000).mean() >= 0.99, np.unique(steps, return_counts=True)
    frames = [decode.FromString(data).entities[0] for _, data in got[SCENE_TOPIC]]
    t = np.array([e.timestamp.seconds * 10**9 + e.timestamp.nanos for e in frames])
    # decimated to 30 frames per second of sample time: one per 1/30 s tick, the first sample at or after it
    # (the median: a sample the best-effort view missed at a tick delays that one frame)
    assert np.all(np.diff(t) >= 33_000_000) and np.median(np.diff(t)) in (33_000_000, 34_000_000)
    # a frame is the arm at its sample: the beam's tip where flexlink.scene puts it for that joint state
    by_stamp = {stamp_ns(m): m for m in states}
    scene = ArmScene.of(TABLE_I)
    drawn = [(e, by_stamp[k]) for e, k in zip(frames, t, strict=True) if k in by_stamp]
    assert len(drawn) >= 5
    for e, m in drawn[-5:]:
        tip = scene.beam(m.position[0], np.array(m.position[1:]), 20.0)[-1]  # --magnification default 20
        assert (e.lines[0].points[-1].x, e.lines[0].points[-1].y) == pytest.approx((tip[0], tip[1]), abs=1e-9)
        assert len(e.lines) == 2  # and the ghost at the reference (once the view has one)


def subscribers(env, topic: str) -> list[str]:
    out = cli(env, "topic", "info", topic, "-v")
    return [
        x.split(":", 1)[1].strip()
        for x in out.split("Subscription count")[1].splitlines()
        if x.strip().startswith("Node name:")
    ]


def wait_for_subscribers(env, topic: str, present: bool, timeout: float = 60.0) -> list[str]:
    end = time.monotonic() + timeout
    while True:
        nodes = subscribers(env, topic)
        if ("flexlink_view" in nodes) == present or time.monotonic() > end:
            return nodes
        time.sleep(0.5)  # polling the graph (discovery has no event); the outcome is asserted


def test_the_live_view_reads_the_loop_from_the_tap_and_subscribes_to_the_rest_only_while_watched(graph):
    env, url = graph
    assert "flexlink_view" not in subscribers(env, "/torque_command")  # no client: costs the graph nothing
    with Client(url) as client:
        client.wait_for([SCENE_TOPIC, "/joint_states", "/torque_command"])
        client.subscribe(SCENE_TOPIC, "/joint_states", "/torque_command")
        assert "flexlink_view" in wait_for_subscribers(env, "/torque_command", present=True)
        client.receive(lambda g: len(g["/joint_states"]) >= 100 and len(g[SCENE_TOPIC]) >= 2)
        # the launch's loop topics come through its tap (flexlink.ros.tap): no reader in another process
        for topic in ("/joint_states", "/reference"):
            assert "flexlink_view" not in subscribers(env, topic), topic
    assert "flexlink_view" not in wait_for_subscribers(env, "/torque_command", present=False)  # client gone

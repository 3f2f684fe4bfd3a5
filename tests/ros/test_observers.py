"""What makes a recording complete: finishing nodes flush their publishers, observers subscribe to
joint_states (which the plant counts before it starts time) only once they hear the control side."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
import rclpy
from harness import Proc, flexlink_path
from rclpy.context import Context
from rclpy.node import Node
from rclpy.serialization import serialize_message

from flexlink.bag import GRAPH_TOPICS
from flexlink.ros.qos import CONTROL_QOS
from flexlink.ros.tools.monitor import RunMonitor
from flexlink.ros.tools.recorder import GATED, Recorder, message_class

# a node that, once a subscriber is matched and the file argv[1] exists, publishes BURST large joint
# states at once and finishes through run_node (which must flush them before the process exits)
BURST = 1000  # = CONTROL_QOS depth: every sample can still be repaired from the writer's history
BURST_NODE = f"""
import sys
from pathlib import Path
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from flexlink.ros.node_main import run_node
from flexlink.ros.qos import CONTROL_QOS

class Burst(Node):
    def __init__(self):
        super().__init__("burst")
        self.done = Future()
        self._pub = self.create_publisher(JointState, "joint_states", CONTROL_QOS)
        self._timer = self.create_timer(0.02, self._tick)
        self._matched = False

    def _tick(self):
        if self._pub.get_subscription_count() == 0:
            return
        if not self._matched:
            self._matched = True
            print("matched", flush=True)
        if not Path(sys.argv[1]).exists():
            return
        self.destroy_timer(self._timer)
        for k in range({BURST}):
            msg = JointState()
            msg.header.stamp.sec = k
            msg.position = [float(k)] * 200  # 1.6 kB: more than the reader's transport queues hold
            self._pub.publish(msg)
        print("published", flush=True)
        self.done.set_result(0)

sys.exit(run_node(Burst))
"""


def _wait(condition, timeout: float = 60.0, what: str = "condition") -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, f"{what} not reached within {timeout} s"
        time.sleep(0.02)  # polling graph state: rclpy has no discovery event


def test_a_finishing_node_waits_until_a_stalled_recorder_has_every_sample(ros_env, tmp_path):
    go, bag = tmp_path / "go", tmp_path / "bag"
    script = tmp_path / "burst.py"
    script.write_text(BURST_NODE)
    rec = Proc([flexlink_path(), "bag", "record", "joint_states", "-o", str(bag)], ros_env)
    burst = Proc([sys.executable, str(script), str(go)], ros_env)
    try:
        rec.wait_for_line("recording")
        burst.wait_for_line("matched")
        rec.popen.send_signal(signal.SIGSTOP)  # the recorder can neither read nor acknowledge
        go.touch()
        burst.wait_for_line("published")
        with pytest.raises(subprocess.TimeoutExpired):
            burst.popen.wait(timeout=2.0)  # unacknowledged samples keep it alive (FLUSH_TIMEOUT 5 s)
        rec.popen.send_signal(signal.SIGCONT)
        assert burst.finish() == 0, "".join(burst.lines)
        assert not any("did not acknowledge" in line for line in burst.lines), "".join(burst.lines)
    finally:
        rec.popen.send_signal(signal.SIGCONT)
        burst.kill()
        assert rec.stop(timeout=60) == 0, "".join(rec.lines)
    report = [line.split() for line in rec.lines if line.strip().startswith("/joint_states")]
    assert report == [["/joint_states", str(BURST), "of", str(BURST), "expected,", "0", "missing"]], (
        "".join(rec.lines)
    )


@pytest.fixture
def probe(ros_env, monkeypatch):
    """A plain node on the test's own domain (rclpy reads ROS_DOMAIN_ID when a context starts)."""
    for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(name, ros_env[name])
    context = Context()
    rclpy.init(context=context)
    node = Node("probe", context=context)
    yield node
    node.destroy_node()
    context.try_shutdown()


def _holds_joint_states_until(probe: Node, observer_topic: str, gated: tuple[str, ...]) -> None:
    """The observer's other subscriptions are visible while joint_states is not; it appears once the
    probe publishes every topic of ``gated``."""
    _wait(lambda: probe.count_subscribers(observer_topic) > 0, what=f"the observer's {observer_topic}")
    assert probe.count_subscribers("/joint_states") == 0
    publishers = [probe.create_publisher(message_class(GRAPH_TOPICS[t]), t, CONTROL_QOS) for t in gated]
    _wait(lambda: probe.count_subscribers("/joint_states") == 1, what="the observer's joint_states")
    for publisher in publishers:
        probe.destroy_publisher(publisher)


def test_a_gated_recorder_subscribes_joint_states_after_the_control_topics_match(probe, tmp_path):
    recorder = Recorder(tmp_path / "bag", GRAPH_TOPICS, gate=True)
    try:  # /clock too when it is recorded: a simulation's first /clock sample was lost otherwise
        _holds_joint_states_until(probe, "/controller/status", (*GATED, "/clock"))
    finally:
        recorder.close()


def test_the_run_monitor_subscribes_joint_states_after_reference_matches(probe):
    monitor = RunMonitor()
    try:
        _holds_joint_states_until(probe, "/reference", ("reference",))
    finally:
        monitor.close()


def test_the_loss_report_counts_against_every_sample_seen_so_a_lost_joint_state_shows(probe, tmp_path):
    recorder = Recorder(tmp_path / "bag", {t: GRAPH_TOPICS[t] for t in ("joint_states", "reference")})
    try:
        pubs = {t: probe.create_publisher(message_class(GRAPH_TOPICS[t]), t, CONTROL_QOS)
                for t in ("joint_states", "reference")}
        _wait(lambda: all(p.get_subscription_count() == 1 for p in pubs.values()), what="matched")
        for k in range(5):  # samples 0..4 on reference, joint_states loses 1 and 3
            for topic, pub in pubs.items():
                if topic == "reference" or k in (0, 2, 4):
                    msg = message_class(GRAPH_TOPICS[topic])()
                    msg.header.stamp.sec = k
                    pub.publish(msg)
        _wait(lambda: recorder.received("/reference") == 5 and recorder.received("/joint_states") == 3,
              what="every published sample recorded")
    finally:
        recorder.close()
    assert recorder.loss_report() == [("/joint_states", 3, 5), ("/reference", 5, 5)]


def test_the_loss_count_holds_a_bounded_window_of_stamps_on_a_long_run(probe, tmp_path):
    # a 30-minute soak grew the recorder by 690 MB keeping every stamp: counts exact, the window bounded
    from flexlink.ros.tools.recorder import STAMP_WINDOW_MAX

    recorder = Recorder(tmp_path / "bag", {t: GRAPH_TOPICS[t] for t in ("joint_states", "reference")})
    try:
        msgs = {t: message_class(GRAPH_TOPICS[t])() for t in ("joint_states", "reference")}
        held = 0
        for k in range(60_000):  # 60 s at 1 kHz into the callback; joint_states loses 1 in 100
            for topic, msg in msgs.items():
                if topic == "joint_states" and k % 100 == 7:
                    continue
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
                recorder._on_message(f"/{topic}", GRAPH_TOPICS[topic], serialize_message(msg))
            held = max(held, len(recorder._recent))
    finally:
        recorder.close()
    assert held <= STAMP_WINDOW_MAX + 1
    assert recorder.loss_report() == [("/joint_states", 59_400, 60_000), ("/reference", 60_000, 60_000)]

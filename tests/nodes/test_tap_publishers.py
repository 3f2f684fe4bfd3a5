"""The sample tap on real rclpy publishers (flexlink.ros.tap): a tapped publisher still delivers every
message over DDS, the tap gives each one back (as the CDR the view forwards) equal to what was published,
and topics it does not carry are left alone. Pins the rclpy behaviour the tap relies on: a publisher's
``publish`` can be shadowed on the instance."""

from __future__ import annotations

import math

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flexlink.bag import GRAPH_TOPICS
from flexlink.ros.convert import header, joint_state
from flexlink.ros.tap import BATCH, TapReader, attach, tapped_topics
from flexlink.tap import create
from flexlink_msgs.msg import Reference


def test_a_launch_taps_the_per_sample_loop_topics_by_their_absolute_names():
    assert tapped_topics(GRAPH_TOPICS) == {"/joint_states": "sensor_msgs/msg/JointState",
                                           "/reference": "flexlink_msgs/msg/Reference"}


def test_tapped_publishers_deliver_and_the_tap_gives_back_what_they_published(ros, tmp_path):
    path = create(tapped_topics(GRAPH_TOPICS), directory=str(tmp_path))
    node = Node("tapped", context=ros.context)
    states = node.create_publisher(JointState, "joint_states", 10)
    refs = node.create_publisher(Reference, "reference", 10)
    torque = node.create_publisher(Float64, "torque_command", 10)
    ros.add(node)  # after its publishers: the executor's local path wraps them now, not at a later rebuild
    received = ros.recorder(JointState, "/joint_states")
    reader = TapReader(str(path))
    try:
        # the executor's intra-process publish, if any, is what the tap wraps
        before = {p: vars(p).get("publish") for p in (states, refs, torque)}
        attach([node], str(path))
        assert all(vars(p)["publish"] is not before[p] for p in (states, refs))  # shadowed on the instance
        assert vars(torque).get("publish") is before[torque]  # not a tapped topic: untouched
        ros.wait_for(lambda: states.get_subscription_count() >= 1, what="the recorder matched")
        sent = []
        n = 4 * BATCH  # written BATCH at a time
        for k in range(n):
            sent.append(joint_state(1_000_000 * (k + 1), ["hub", "q_f1", "q_f2"], [0.01 * k, 1e-4 * k, -2e-6],
                                    [0.1, -0.2 * k, 0.0], 0.5 - 0.01 * k))
            states.publish(sent[-1])
            refs.publish(Reference(header=header(1_000_000 * (k + 1)), position=0.01 * k, velocity=math.pi,
                                   acceleration=-1e-300))
            if k == BATCH - 2:
                assert len(reader.poll("/joint_states")) == 0  # a batch not yet full
        states.publish(serialize_message(sent[0]))  # a serialized message is published, not tapped
        ros.wait_for(lambda: len(received) == n + 1, what="every state delivered over DDS")
        assert received.snapshot()[:n] == sent
        records = reader.poll("/joint_states")
        assert [deserialize_message(d, JointState) for d in reader.cdrs("/joint_states", records)] == sent
        walls = records.wall_ns.tolist()  # when each was published, not when its batch was written
        assert walls == sorted(walls) and len(set(walls)) > 1
        refs = reader.cdrs("/reference", reader.poll("/reference"))
        back = [deserialize_message(d, Reference) for d in refs]
        assert [(m.header.stamp.nanosec, m.position, m.velocity, m.acceleration) for m in back] == [
            (1_000_000 * (k + 1), 0.01 * k, math.pi, -1e-300) for k in range(n)]
        assert reader.lost("/joint_states") == 0
    finally:
        reader.close()


def test_every_recorded_message_comes_back_whole_even_when_its_strings_change(ros, tmp_path):
    """Bools, integers and header-less messages are tapped as numbers; a string that changes (a law
    switched, a fault latched) gives the stream a new template from that message on; the last batch is
    written by flush (what a node process does when it stops)."""
    from rosgraph_msgs.msg import Clock

    from flexlink.control.laws import ControlOutput
    from flexlink.ros.convert import clock, controller_status, float64
    from flexlink.ros.tap import RECORDED_ROLES
    from flexlink_msgs.msg import BridgeStatus, ControllerStatus

    path = create(tapped_topics(GRAPH_TOPICS, RECORDED_ROLES), directory=str(tmp_path))
    node = ros.add(Node("tapped", context=ros.context))
    pubs = {"/controller/status": node.create_publisher(ControllerStatus, "controller/status", 10),
            "/torque_command": node.create_publisher(Float64, "torque_command", 10),
            "/clock": node.create_publisher(Clock, "/clock", 10),
            "/hardware_bridge/status": node.create_publisher(BridgeStatus, "hardware_bridge/status", 10)}
    reader = TapReader(str(path))
    sent: dict[str, list] = {t: [] for t in pubs}
    try:
        writers = attach([node], str(path))
        n = 2 * BATCH + 5  # two full batches and a part one, flushed
        for k in range(n):
            law = "robust_adrc" if k < BATCH + 3 else "ladrc"  # switched mid-batch
            out = ControlOutput(law, 0.1 * k, -k, 2.0 * k, 1.5, k % 2 == 0, 0.005 * k * k)
            fault = "" if k < n - 1 else "the board watchdog expired"
            msgs = {"/controller/status": controller_status(1_000_000 * k, out, stale=k % 3 == 0),
                    "/torque_command": float64(-0.5 * k),
                    "/clock": clock(1_000_000 * k),
                    "/hardware_bridge/status": BridgeStatus(
                        header=header(1_000_000 * k), armed=k > 2, fault=fault, voltage_command=0.25 * k,
                        voltage_applied=math.inf if k == 7 else 0.2 * k, saturated=False,
                        watchdog_expired=bool(fault), command_age=1e-3 * k, encoder_counts=-3 * k,
                        gauge_volts=-0.01 * k, missed_samples=2**40 + k)}
            for topic, msg in msgs.items():
                pubs[topic].publish(msg)
                sent[topic].append(msg)
        writers.flush()
        for topic, cls in (("/controller/status", ControllerStatus), ("/torque_command", Float64),
                           ("/clock", Clock), ("/hardware_bridge/status", BridgeStatus)):
            records = reader.poll(topic)
            assert [deserialize_message(d, cls) for d in reader.cdrs(topic, records)] == sent[topic], topic
        assert {r.generation for r in reader.poll("/controller/status")} == set()  # read once
    finally:
        reader.close()


def test_the_run_monitor_on_the_tap_gets_every_sample_without_a_dds_reader(ros, tmp_path):
    """`launch --metrics` with the graph's nodes in the launch: the monitor reads joint_states and reference
    from the tap (the loop's process writes no DDS copy for it) and its Table V metrics are those of what
    was published."""
    import numpy as np

    from flexlink import metrics
    from flexlink.ros.tools.monitor import TapMonitor

    path = create(tapped_topics(GRAPH_TOPICS), directory=str(tmp_path))
    node = Node("tapped_loop", context=ros.context)
    states = node.create_publisher(JointState, "joint_states", 10)
    refs = node.create_publisher(Reference, "reference", 10)
    ros.add(node)
    attach([node], str(path))
    monitor = TapMonitor(str(path), "/joint_states", "/reference")
    try:
        n = 5 * BATCH
        q = [(0.01 * k + 1e-3 * math.sin(k), 1e-4 * k, 0.0) for k in range(n)]
        for k in range(n):
            ns = 1_000_000 * k
            states.publish(joint_state(ns, ["hub", "mode1", "mode2"], q[k], [0.0] * 3, 0.0))
            refs.publish(Reference(header=header(ns), position=0.01 * k))
        assert states.get_subscription_count() == 0  # nothing over DDS
        ros.wait_for(lambda: len(monitor.samples.states) == n and len(monitor.samples.references) == n,
                     what="every tapped sample in the monitor")
        table, counts = monitor.samples.table()
        assert counts == {"joint_states": n, "reference": n, "aligned": n} and monitor.lost == 0
        t = np.arange(n) * 1e-3
        assert table == metrics.table_v(t, 0.01 * np.arange(n), np.array(q))
    finally:
        monitor.close()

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
    node = ros.add(Node("tapped", context=ros.context))
    states = node.create_publisher(JointState, "joint_states", 10)
    refs = node.create_publisher(Reference, "reference", 10)
    torque = node.create_publisher(Float64, "torque_command", 10)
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
                assert reader.poll("/joint_states") == []  # a batch not yet full
        states.publish(serialize_message(sent[0]))  # a serialized message is published, not tapped
        ros.wait_for(lambda: len(received) == n + 1, what="every state delivered over DDS")
        assert received.snapshot()[:n] == sent
        records = reader.poll("/joint_states")
        assert [reader.message("/joint_states", r) for r in records] == sent
        assert [deserialize_message(reader.cdr("/joint_states", r), JointState) for r in records] == sent
        walls = [r.wall_ns for r in records]  # when each was published, not when its batch was written
        assert walls == sorted(walls) and len(set(walls)) > 1
        back = [reader.message("/reference", r) for r in reader.poll("/reference")]
        assert [(m.header.stamp.nanosec, m.position, m.velocity, m.acceleration) for m in back] == [
            (1_000_000 * (k + 1), 0.01 * k, math.pi, -1e-300) for k in range(n)]
        assert reader.lost("/joint_states") == 0
    finally:
        reader.close()

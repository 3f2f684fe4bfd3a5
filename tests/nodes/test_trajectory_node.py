"""trajectory node: one reference per state, stamped like it, sampled from the first state's stamp on."""

from __future__ import annotations

import pytest
from sensor_msgs.msg import JointState

from flexlink.ros.convert import joint_state, to_ns
from flexlink.trajectory import make_trajectory
from flexlink_control.trajectory_node import TrajectoryNode
from flexlink_msgs.msg import Reference

START_NS = 1_700_000_000_123_000_000  # a system-time stamp, as in realtime or on the hardware


def test_references_follow_the_state_stamps_from_the_first_one(ros):
    refs = ros.recorder(Reference, "reference")
    pub = ros.publisher(JointState, "joint_states")
    ros.node(TrajectoryNode, profile="quintic", q1=1.0, T=0.01)
    ros.wait_for(lambda: pub.get_subscription_count() >= 1 and refs.sub.get_publisher_count() >= 1)
    profile = make_trajectory(profile="quintic", q1=1.0, T=0.01)
    for k in range(6):
        pub.publish(joint_state(START_NS + k * 1_000_000, ["hub", "mode1"], [0.0, 0.0], [0.0, 0.0], 0.0))
        ros.wait_for(lambda k=k: len(refs) > k, what=f"reference {k}")
    for k, ref in enumerate(refs.snapshot()):
        assert to_ns(ref.header.stamp) == START_NS + k * 1_000_000
        assert (ref.position, ref.velocity, ref.acceleration) == profile.sample(k * 1e-3)


def test_the_move_starts_from_the_state_the_loop_closes_on_not_the_first_one_sent(ros):
    """A realtime plant re-sends its first state, stamped with the system time, until a command answers
    (plant_node, RETRY_S = 1.1 s): each re-send is time 0 of the profile, and the move starts from the one
    the next state follows."""
    import time

    refs = ros.recorder(Reference, "reference")
    pub = ros.publisher(JointState, "joint_states")
    node = ros.node(TrajectoryNode, profile="quintic", q1=1.0, T=0.01)
    ros.wait_for(lambda: pub.get_subscription_count() >= 1 and refs.sub.get_publisher_count() >= 1)
    profile = make_trajectory(profile="quintic", q1=1.0, T=0.01)
    silence = 1.5 * node.p["max_gap"]  # the scenario's re-send interval: the line silent beyond max_gap
    stamps = []
    for k in range(3):
        if k:
            time.sleep(silence)
        stamps.append(time.time_ns())
        pub.publish(joint_state(stamps[-1], ["hub", "mode1"], [0.0, 0.0], [0.0, 0.0], 0.0))
        ros.wait_for(lambda k=k: len(refs) > k, what=f"the reference of send {k}")
    for k in range(1, 6):  # the loop closed on the third send: one state per period from it
        pub.publish(joint_state(stamps[-1] + k * 1_000_000, ["hub", "mode1"], [0.0, 0.0], [0.0, 0.0], 0.0))
    ros.wait_for(lambda: len(refs) >= 8, what="8 references")
    got = refs.snapshot()
    assert [to_ns(r.header.stamp) for r in got] == stamps + [stamps[-1] + k * 1_000_000 for k in range(1, 6)]
    assert [(r.position, r.velocity, r.acceleration) for r in got] == (
        [profile.sample(0.0)] * 3 + [profile.sample(k * 1e-3) for k in range(1, 6)])
    assert node.rejected == 0


def test_a_state_stamped_far_ahead_or_behind_gets_no_reference_and_moves_nothing(ros):
    refs = ros.recorder(Reference, "reference")
    pub = ros.publisher(JointState, "joint_states")
    node = ros.node(TrajectoryNode, profile="quintic", q1=1.0, T=0.01)
    ros.wait_for(lambda: pub.get_subscription_count() >= 1 and refs.sub.get_publisher_count() >= 1)
    profile = make_trajectory(profile="quintic", q1=1.0, T=0.01)

    def state(ns: int) -> None:
        pub.publish(joint_state(ns, ["hub", "mode1"], [0.0, 0.0], [0.0, 0.0], 0.0))

    # one an hour ahead (held, then refused when the next is back on the line), one behind
    for ns in (0, 1, 3_600_000, 2, 1, 3):
        state(START_NS + ns * 1_000_000)
    ros.wait_for(lambda: len(refs) >= 4, what="4 references")
    ros.wait_for(lambda: node.rejected == 2, what="2 refusals")
    got = refs.snapshot()
    assert [to_ns(r.header.stamp) - START_NS for r in got] == [k * 1_000_000 for k in range(4)]
    assert [(r.position, r.velocity, r.acceleration) for r in got] == [profile.sample(k * 1e-3)
                                                                        for k in range(4)]


def test_a_changed_target_acts_at_the_next_sample(ros):
    refs = ros.recorder(Reference, "reference")
    pub = ros.publisher(JointState, "joint_states")
    ros.node(TrajectoryNode, profile="step", omega_p=100.0)
    ros.wait_for(lambda: pub.get_subscription_count() >= 1 and refs.sub.get_publisher_count() >= 1)

    def sample(k: int) -> Reference:
        pub.publish(joint_state(k * 10_000_000, ["hub", "mode1"], [0.0, 0.0], [0.0, 0.0], 0.0))
        ros.wait_for(lambda: len(refs) > k, what=f"reference {k}")
        return refs.snapshot()[k]

    assert sample(0).position == 0.0
    assert ros.set_param("trajectory", "q1", -0.5).successful
    assert sample(1).position == make_trajectory(profile="step", omega_p=100.0, q1=-0.5).sample(0.01).position
    refused = ros.set_param("trajectory", "T", 0.0)
    assert not refused.successful and "T: must be > 0" in refused.reason


def test_the_stamp_is_read_from_the_serialized_message_and_garbage_is_refused():
    from rclpy.serialization import serialize_message

    from flexlink.ros.convert import MessageError, joint_state, raw_stamp_ns

    for ns in (0, 1_000_000, 1_797_368_017_209_045_256):
        data = serialize_message(joint_state(ns, ["hub", "mode1", "mode2"], [0.1, 0, 0], [0, 0, 0], 0.0))
        assert raw_stamp_ns(data) == ns
    big_endian = b"\x00\x00\x00\x00" + (3).to_bytes(4, "big") + (5).to_bytes(4, "big")
    assert raw_stamp_ns(big_endian) == 3_000_000_005
    for bad in (b"", b"\x00\x01\x00\x00\x01", b"\x00\x07" + bytes(10),
                b"\x00\x01\x00\x00" + (1).to_bytes(4, "little") + (2_000_000_000).to_bytes(4, "little")):
        with pytest.raises(MessageError):
            raw_stamp_ns(bad)

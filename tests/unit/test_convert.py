"""The loop's message builders (flexlink.ros.convert) make the messages rosidl's constructors make: equal
field by field and serialized to the same CDR. They store the fields the way the generated setters do
(rosidl_generator_py of Jazzy), so this pins that layout: a rosidl that stores them otherwise fails here."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header

from flexlink.control.laws import ControlOutput
from flexlink.ros import convert
from flexlink.trajectory import RefSample
from flexlink_msgs.msg import ControllerStatus, EsoEstimate, Reference

NS = 1_797_368_017_209_045_256


def _same(built, generated) -> None:
    assert type(built) is type(generated)
    assert built == generated
    # the same CDR, up to its alignment padding (rclpy leaves those bytes uninitialised: two serializations
    # of one message can differ there): as long, and decoded to the generated message
    data = serialize_message(built)
    assert len(data) == len(serialize_message(generated))
    assert deserialize_message(data, type(built)) == generated


def test_every_builder_makes_the_generated_constructors_message():
    stamp = Time(sec=NS // 10**9, nanosec=NS % 10**9)
    _same(convert.to_time(NS), stamp)
    _same(convert.header(NS), Header(stamp=stamp))
    _same(convert.clock(NS), Clock(clock=stamp))
    _same(convert.float64(-0.25), Float64(data=-0.25))
    names = ["hub", "mode1", "mode2"]
    _same(convert.joint_state(NS, names, [0.1, -2e-3, 3e-4], [1.5, 0.0, -7.0], 0.125),
          JointState(header=Header(stamp=stamp), name=names, position=[0.1, -2e-3, 3e-4],
                     velocity=[1.5, 0.0, -7.0], effort=[0.125, 0.0, 0.0]))
    _same(convert.reference(NS, RefSample(0.5, -1.0, 2.0)),
          Reference(header=Header(stamp=stamp), position=0.5, velocity=-1.0, acceleration=2.0))
    _same(convert.eso_estimate(NS, (0.1, 0.2, -30.0), 250.0, 46.9),
          EsoEstimate(header=Header(stamp=stamp), x1_hat=0.1, x2_hat=0.2, f_hat=-30.0, omega0=250.0, b0=46.9))
    out = ControlOutput("robust_adrc", 0.3, 1.5, 12.0, 10.0, True, 0.045)
    _same(convert.controller_status(NS, out, stale=True),
          ControllerStatus(header=Header(stamp=stamp), law="robust_adrc", s=0.3, u0=1.5, tau_unsaturated=12.0,
                           tau=10.0, saturated=True, lyapunov=0.045, stale=True))


def test_built_messages_are_independent_and_settable_like_generated_ones():
    a, b = convert.header(1), convert.header(2)
    assert a.stamp is not b.stamp
    msg = convert.joint_state(5, ["hub", "mode1"], [0.0, 0.0], [0.0, 0.0], 1.0)
    msg.position = [1.0, 2.0]  # the generated setters still work on a built message
    assert list(msg.position) == [1.0, 2.0] and msg.effort.typecode == "d"

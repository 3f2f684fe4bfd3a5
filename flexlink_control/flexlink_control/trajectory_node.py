"""``trajectory``: the hub reference q_rd(t) (flexlink.trajectory) for each state sample.

Subscribes ``joint_states`` and publishes ``reference`` stamped with each state's stamp, in both timing
modes. Triggering on the state rather than on /clock gives the controller exactly one reference per
state with the identical stamp (which is how it pairs inputs), needs no use_sim_time, and works the same
behind the hardware bridge, which publishes no /clock. Only the stamp is read, straight from the
serialized message (a raw subscription: building the Python JointState cost more than the reference).
The profile's time origin is the first state's stamp (0 in lockstep; the system time of the first sample
in realtime and on hardware), so ``t0`` delays the move relative to the first sample.
A parameter change rebuilds the profile from the next sample (changing a target in the middle of a move
makes the reference jump; start a new move with ``t0``).
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState

from flexlink.ros.convert import MessageError, ns_to_seconds, raw_stamp_ns, reference
from flexlink.ros.node_main import run_node
from flexlink.ros.params import declare_specs
from flexlink.ros.qos import CONTROL_QOS, INPUT_QOS
from flexlink.trajectory import TRAJECTORY_PARAMS, make_trajectory
from flexlink_msgs.msg import Reference

PROFILE_KEYS = {  # the parameters each profile uses, for the start-up line
    "quintic": ("q0", "q1", "T", "t0"),
    "step": ("q0", "q1", "omega_p", "t0"),
    "sine": ("q0", "amplitude", "frequency", "fade", "t0"),
}


class TrajectoryNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("trajectory", **kwargs)
        self.p = declare_specs(self, TRAJECTORY_PARAMS, apply=self._rebuild)
        self.profile = make_trajectory(**self.p)
        self._origin_ns: int | None = None
        self._pub = self.create_publisher(Reference, "reference", CONTROL_QOS)
        self.create_subscription(JointState, "joint_states", self._on_state, INPUT_QOS, raw=True)
        shown = ", ".join(f"{k} = {self.p[k]:g}" for k in PROFILE_KEYS[self.p["profile"]])
        self.get_logger().info(f"{self.p['profile']} reference ({shown}); its time 0 is the first "
                               "joint_states")

    def _rebuild(self, changes: dict, merged: dict) -> None:
        self.profile = make_trajectory(**merged)

    def _on_state(self, data: bytes) -> None:
        try:
            ns = raw_stamp_ns(data)
        except MessageError as err:
            self.get_logger().warning(f"ignored joint_states: {err}", throttle_duration_sec=1.0)
            return
        if self._origin_ns is None:
            self._origin_ns = ns
        self._pub.publish(reference(ns, self.profile.sample(ns_to_seconds(ns - self._origin_ns))))


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(TrajectoryNode, args))

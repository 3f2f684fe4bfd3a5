"""``trajectory``: the hub reference q_rd(t) (flexlink.trajectory) for each state sample.

Subscribes ``joint_states`` and publishes ``reference`` stamped with each state's stamp, in both timing
modes. Triggering on the state rather than on /clock gives the controller exactly one reference per
state with the identical stamp (which is how it pairs inputs), needs no use_sim_time, and works the same
behind the hardware bridge, which publishes no /clock. Only the stamp is read; the state arrives as the
plant's own message object inside a container (flexlink.ros.intra), so the subscription is typed.
The profile's time origin is the stamp of the state the loop starts from (0 in lockstep; the system time
of that sample in realtime and on hardware), so ``t0`` delays the move relative to it. Until one state
follows another within ``max_gap`` the loop has not closed: a realtime plant re-sends its first state,
stamped anew, every 1.1 s until a command answers it (an input of the controller not yet matched lost the
first), and each re-send is time 0 again. (Taking the first one as the origin started the move 2.2 s
along in the one-process-per-node layout: the controller's first command found the hub 0.29 rad off its
reference.) Stamps are judged on
the node's time line (flexlink.timeline, ``max_gap``): a state stamped far ahead (a foreign publisher's) is
answered only if the next state follows it, one before the last never, a repeated one again.
A parameter change rebuilds the profile from the next sample (changing a target in the middle of a move
makes the reference jump; start a new move with ``t0``).
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState

from flexlink.ros.convert import ns_to_seconds, reference, seconds_to_ns, to_ns
from flexlink.ros.executor import one_source
from flexlink.ros.log import NodeLog
from flexlink.ros.node_main import run_node
from flexlink.ros.params import declare_specs
from flexlink.ros.qos import CONTROL_QOS, INPUT_QOS
from flexlink.timeline import MAX_GAP, Refusals, TimeLine
from flexlink.trajectory import PROFILE_KEYS, TRAJECTORY_PARAMS, make_trajectory
from flexlink_msgs.msg import Reference

NODE_PARAMS = TRAJECTORY_PARAMS + (MAX_GAP,)  # the profile's, and the time line's


class TrajectoryNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("trajectory", **kwargs)
        self.log = NodeLog(self)
        self.p = declare_specs(self, NODE_PARAMS, apply=self._rebuild)
        self.profile = make_trajectory(**self._profile_values(self.p))
        self._origin_ns: int | None = None  # the profile's time 0 (stamp)
        self._running = False  # a state has followed another within max_gap: the origin is fixed
        self._line: TimeLine[int] = TimeLine(seconds_to_ns(self.p["max_gap"]))
        self._refusals = Refusals(self.log.warning, "joint_states")
        self._pub = self.create_publisher(Reference, "reference", CONTROL_QOS)
        one_source(self.create_subscription(JointState, "joint_states", self._on_state, INPUT_QOS),
                   self._refusals.refuse)
        shown = ", ".join(f"{k} = {self.p[k]:g}" for k in PROFILE_KEYS[self.p["profile"]])
        self.log.info(f"{self.p['profile']} reference ({shown}); its time 0 is the joint_states "
                      "the loop starts from")

    @staticmethod
    def _profile_values(values: dict) -> dict:
        return {k: v for k, v in values.items() if k != MAX_GAP.name}

    def _rebuild(self, changes: dict, merged: dict) -> None:
        self.profile = make_trajectory(**self._profile_values(merged))
        self._line.max_gap_ns = seconds_to_ns(merged["max_gap"])

    @property
    def rejected(self) -> int:
        """States refused for their stamp so far."""
        return self._refusals.count

    def _on_state(self, msg: JointState) -> None:
        ns = to_ns(msg.header.stamp)
        last = self._line.last_ns  # the newest state answered before this one
        offer = self._line.offer(ns, ns)
        for reason in offer.refused:
            self._refusals.refuse(reason)
        for t in offer.use + ([ns] if offer.duplicate else []):
            if not self._running:
                if last is not None and 0 < t - last <= self._line.max_gap_ns:
                    self._running = True
                else:
                    self._origin_ns = t  # the first state, or a re-send of it: the loop is not closed
                last = t
            assert self._origin_ns is not None
            self._pub.publish(reference(t, self.profile.sample(ns_to_seconds(t - self._origin_ns))))

    def stop(self) -> None:
        """The run's end (node_main): the total of refused inputs, said once."""
        self._refusals.total()


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(TrajectoryNode, args))

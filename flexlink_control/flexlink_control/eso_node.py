"""``eso``: the discrete extended state observer (flexlink.control.ESO) of the hub channel.

Subscribes ``joint_states``; publishes ``eso/estimate`` stamped with the state's stamp. Each sample is
``ESO.update(q_r, effort[0])``: the measured hub angle and the torque applied over the period that ended
at the sample. The observer starts at the first sample's measured angle.

Gaps: the observer advances by the stamp difference, in whole periods h counted from the first sample's
stamp (ESO.update with ``periods``: the gap's own discretisation), so a sample lost, or a period the plant
integrated without publishing (an overrun), does not put its model of time off by a period. Stamps are
judged on the node's time line (flexlink.timeline, ``max_gap``): a stamp more than ``max_gap`` after the
last one is held until the next sample tells what it was, a bad stamp (refused: one far-future stamp cannot
move the observer's time base ahead of every later sample) or a real gap (a starved realtime plant stalled
0.144 s on CI): then both are used, the gap bridged by the gap's own discretisation, the state kept, or,
beyond ``RESTART_GAP`` (a restarted plant), the observer restarts at the measured angle.

Sources: in a container whose plant or bridge publishes joint_states (the shipped graphs), a sample from
another process is refused unread (flexlink.ros.executor.one_source). Where the plant is a process of its own,
a sample whose hub angle is further from the observer's prediction (x1_hat + x2_hat dt) than
``GATE_MIN`` plus what the hub can turn in the time since the sample after the last one
(``HUB_SPEED_MAX`` (dt - h)) is not of this arm (a second plant, a bag played on the graph's domain: same
time line, and rclpy gives no publisher identity): it is refused before its stamp is judged, so it changes
nothing, and the arm's own samples go on being used. Refusing every sample while there were two
publishers lost control for as long (after a 2 s second plant the link still rang 4 s later: 5-16 mrad
q_r RMSE over the final 5 s of 12, against 0.17 quiet). ``GATE_LOCKOUT`` samples refused in a row (the
observer itself is off: it cannot be the arm that is wrong for so long) restart the observer at the first
sample that confirms the one before it. An observer with no state (before its first sample, or
restarting) has nothing to tell two arms apart by: while there is more than one publisher it takes no
sample, unless its samples come from its own process only. A second publisher is said once, when it is seen.

Bad input: a JointState with wrong names or lengths, non-finite values or a stamp older than the last
one is rejected (counted, throttled warning; the estimate is unchanged and nothing is published). A
repeated stamp (the plant repeats state 0 until the loop closes) re-publishes the estimate of that stamp.
``omega0`` and ``b0`` retune bumplessly (the state is kept) from the next sample; ``h`` is fixed.

The modes' pull (``observer_modes`` > 0, flexlink.control.eso): the observer computes the pull of the lowest
``observer_modes`` modes on the hub from each sample's modal coordinates and rates (joint_states: the
plant's, or the bridge's modal observer) with the arm model ``model.*``, which should be the controller's;
``pull_gain`` scales the modelled pull (flexlink.control.eso.modal_pull: above 1, a pull designed for a link
stiffer than the model); ``observer_modes``, ``pull_gain`` and ``model.*`` (but ``model.modes``) retune
bumplessly too (f_hat continues).
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState

from flexlink.control import ESO, ESO_PARAMS
from flexlink.control.eso import modal_pull
from flexlink.model.arm import ArmModel, model_of, model_params
from flexlink.ros.convert import JointSample, MessageError, eso_estimate, joint_sample, seconds_to_ns
from flexlink.ros.executor import one_source, sole_source
from flexlink.ros.log import NodeLog
from flexlink.ros.node_main import run_node
from flexlink.ros.params import declare_specs
from flexlink.ros.qos import CONTROL_QOS, INPUT_QOS
from flexlink.timeline import MAX_GAP, Refusals, TimeLine
from flexlink_msgs.msg import EsoEstimate

NODE_PARAMS = (MAX_GAP, *model_params("observer's (observer_modes > 0)"))
READ_ONLY = ("h", "model.modes")
RESTART_GAP = 1.0  # s: a confirmed gap longer than this restarts the observer at the measured angle
# rad/s: faster than the hub can turn (the SRV02 at 6 V without load turns about 10 rad/s): two samples whose
# angles differ by more than this in their stamps' difference are not of one arm
HUB_SPEED_MAX = 20.0
# rad: the prediction error of a sample one period on (an encoder count is 1.5 mrad; the arm's own are under
# 0.1 mrad in the sim): a second arm at rest is taken only while ours passes within this of it
GATE_MIN = 5e-3
GATE_LOCKOUT = 50  # samples refused in a row by the gate (stale_timeout's 50 ms at 1 kHz): restart
# omega0 t: an observer (re)started this long ago has no rate to predict by yet (its error response
# (1 + w t + (w t)^2 / 2) e^(-w t) is 0.014 at w t = 8): a hub turning 5 rad/s when the observer restarted
# at its angle with zero rate was 5 mrad off the first prediction, and its own samples were refused
SETTLE = 8.0


def _check(changes: dict, values: dict) -> None:
    """The arm model and its number of modes, for observer_modes (a refusal says why; nothing changes)."""
    if _pull_changed(changes):
        modal_pull(ArmModel(model_of(values)), values["observer_modes"], values["pull_gain"])


def _pull_changed(changes: dict) -> bool:
    return any(n in ("observer_modes", "pull_gain") or n.startswith("model.") for n in changes)


class EsoNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("eso", **kwargs)
        self.log = NodeLog(self)
        self.p = declare_specs(self, ESO_PARAMS + NODE_PARAMS, read_only=READ_ONLY, check=_check,
                               apply=self._retune)
        self._basis = model_of(self.p)
        self._pull = modal_pull(ArmModel(self._basis), self.p["observer_modes"], self.p["pull_gain"])
        self.eso: ESO | None = None
        self._refusals = Refusals(self.log.warning, "joint_states")
        self.gaps = 0  # samples that came more than one period after the last
        self._line: TimeLine[JointSample] = TimeLine(seconds_to_ns(self.p["max_gap"]))
        self._h_ns = seconds_to_ns(self.p["h"])
        self._origin_ns = 0  # stamp of the sample the observer started at
        self._k = 0  # index of the last sample on that time base
        self._last: EsoEstimate | None = None
        self._last_ns = -1
        self._confirm = False  # the next start needs a sample that the one after it confirms
        self._gated = 0  # samples refused in a row by _fits
        self._used = 0  # samples used since the observer (re)started
        self._last_q = 0.0  # the hub angle of the last sample used
        self._candidate: JointSample | None = None
        self._pub = self.create_publisher(EsoEstimate, "eso/estimate", CONTROL_QOS)
        self._state_sub = one_source(
            self.create_subscription(JointState, "joint_states", self._on_state, INPUT_QOS), self._reject)
        self.sources = 0  # joint_states publishers matched, counted at each sample
        modes = self.p["observer_modes"]
        pull = f"the pull of {modes} mode(s) from the model, x {self.p['pull_gain']:g}" if modes else \
            "f estimated (the paper's ESO)"
        self.log.info(f"ESO omega0 = {self.p['omega0']:g} rad/s, b0 = {self.p['b0']:g}, h = "
                      f"{self.p['h']:g} s, {pull}; starts at the first joint_states' hub angle")

    def _retune(self, changes: dict, merged: dict) -> None:
        self._line.max_gap_ns = seconds_to_ns(merged["max_gap"])
        if _pull_changed(changes):
            self._pull = modal_pull(ArmModel(model_of(merged), basis=self._basis), merged["observer_modes"],
                                    merged["pull_gain"])
        if self.eso is not None:
            self.eso.retune(omega0=merged["omega0"], b0=merged["b0"], pull=self._pull)

    def _count_sources(self) -> None:
        """Say a second joint_states publisher once, when it is seen (its samples are gated, _fits)."""
        n = self._state_sub.get_publisher_count()
        if n > 1 and self.sources <= 1:
            what = ("only this process's plant is taken, every sample from another process is refused"
                    if sole_source(self._state_sub)
                    else "samples that do not fit the observer's arm are refused")
            self.log.warning(
                f"joint_states has {n} publishers (a second plant, or a bag played on this domain?): {what}")
        self.sources = n

    def _fits(self, s: JointSample) -> bool:
        """Whether ``s`` can be of the arm the observer follows (module docstring, Sources)."""
        if self.eso is None or self._last_ns < 0:
            return True
        dt = max((s.ns - self._last_ns) * 1e-9, self.p["h"])
        if self._used * self.p["h"] * self.eso.omega0 < SETTLE:  # converging: no rate to predict by yet
            off, bound = s.q[0] - self._last_q, GATE_MIN + HUB_SPEED_MAX * dt
        else:
            x1, x2, _ = self.eso.state
            off, bound = s.q[0] - (x1 + x2 * dt), GATE_MIN + HUB_SPEED_MAX * (dt - self.p["h"])
        if abs(off) <= bound:
            self._gated = 0
            return True
        self._gated += 1
        if self._gated < GATE_LOCKOUT:
            self._reject(f"hub angle {s.q[0]:.4f} rad is {off:+.4f} rad from the observer's {dt:.4f} s "
                         "prediction: not this arm (a second joint_states source?)")
            return False
        self.log.warning(f"{self._gated} samples in a row did not fit the observer: it restarts")
        self.eso, self._last, self._confirm, self._candidate, self._gated = None, None, True, None, 0
        return True

    def _on_state(self, msg: JointState) -> None:
        self._count_sources()
        try:
            s = joint_sample(msg)
        except MessageError as err:
            self._reject(str(err))
            return
        if self.eso is None and self.sources > 1 and not sole_source(self._state_sub):
            self._reject(f"joint_states has {self.sources} publishers and the observer no state to tell "
                         "their arms apart: no estimate until one is left")
            return
        if not self._fits(s):
            return
        offer = self._line.offer(s.ns, s)
        for reason in offer.refused:
            self._reject(reason)
        if offer.duplicate and self._last is not None:
            self._pub.publish(self._last)
        for sample in offer.use:
            gap = (sample.ns - self._last_ns) * 1e-9
            if self._last is not None and gap > self.p["max_gap"]:  # a held sample the next one confirmed
                if gap > RESTART_GAP:
                    self.log.warning(f"samples resumed {gap:.3f} s after the last: the observer "
                                     f"restarts at the measured angle")
                    self.eso = None
                else:
                    self.log.warning(f"a gap of {gap:.3f} s in joint_states (beyond max_gap = "
                                     f"{self.p['max_gap']:g} s): bridged", throttle=1.0)
            self._use(sample)

    def _use(self, s: JointSample) -> None:
        """Advance the observer to sample ``s`` (started at it if it has no state) and publish."""
        # the sample's index on the time base of the first one: jitter in a realtime stamp (published late
        # by less than h/2) does not count as a gap, while a period integrated unpublished does
        if self.eso is None and self._confirm and not self._confirmed(s):
            return
        k = round((s.ns - self._origin_ns) / self._h_ns)
        periods = max(1, k - self._k)
        if self.eso is None:
            self.eso = ESO(self.p["omega0"], self.p["b0"], self.p["h"], x1=s.q[0], pull=self._pull)
            self._origin_ns, self._k, k, periods, self._used = s.ns, -1, 0, 1, 0
        self._k = max(k, self._k + 1)
        self.gaps += periods > 1
        est = self.eso.update(s.q[0], s.tau, periods, s.q, s.dq)
        self._last, self._last_ns = eso_estimate(s.ns, est, self.eso.omega0, self.eso.b0), s.ns
        self._used, self._last_q = self._used + 1, s.q[0]
        self._pub.publish(self._last)

    def _confirmed(self, s: JointSample) -> bool:
        """Whether ``s`` confirms the restart's candidate, the sample before it (module docstring); if not,
        ``s`` is the candidate."""
        c, self._candidate = self._candidate, s
        if c is None or abs(s.q[0] - c.q[0]) > HUB_SPEED_MAX * max((s.ns - c.ns) * 1e-9, self.p["h"]):
            return False
        self._confirm = False
        return True

    def _reject(self, reason: str) -> None:
        self._refusals.refuse(reason)

    @property
    def rejected(self) -> int:
        """joint_states samples refused so far (malformed, or stamped off the time line)."""
        return self._refusals.count

    def stop(self) -> None:
        """The run's end (node_main): the total of refused inputs, said once."""
        self._refusals.total()


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(EsoNode, args))

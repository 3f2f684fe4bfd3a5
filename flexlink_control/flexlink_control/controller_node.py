"""``controller``: the hub control law (flexlink.control.laws) on the ESO estimate and the reference.

Subscribes ``eso/estimate``, ``reference`` and ``joint_states`` (computed torque acts on its own
estimate of q, dq from the measured hub angle and the applied torque, flexlink.control.state_observer,
with the controller's own arm model, parameters ``model.*``, advanced by the stamp difference in periods
``h`` and restarted at the measured angle after a gap of more than OBSERVER_RESTART periods; robust ADRC
and LADRC with ``kf`` > 0 use the state's q_f, dq_f along that model's coupling M_rf/I_t); publishes
``torque_command`` (Float64) and ``controller/status`` stamped with the state's stamp. A command is
computed once per stamp, for the newest stamp at which every input the law needs (estimate and reference,
plus joint_states with kf > 0; for computed_torque joint_states and reference) has arrived, from the last
RECENT samples of each, so in lockstep the output depends on the samples only, not on their arrival order,
and in real time the state of stamp k, which comes straight from the plant, still meets the estimate and
reference of stamp k, which come a hop later, when the state of k + 1 has already arrived (matching the
newest of each only, a controller one process away from the ESO answered 1 sample in 5 once that hop took
more than a period, and the arm was lost: the fault campaign, one process per node, a busy core).

Stale input: each joint_states sample that cannot be answered yet is checked. If a needed input is then
older than ``stale_timeout`` relative to that state's stamp, the controller publishes zero torque stamped
like the state, with ``stale = true`` in controller/status (throttled warning); it computes again as soon as
matching fresh inputs arrive. If the reference alone is stale (the trajectory stopped or died; the estimate
and the state are fresh), the law goes on, toward a hold point instead: a smooth stop in ``rejoin_time`` T
from the hub angle q and rate dq it acts on, to rest at q + dq T / 2, held there (commands flagged
``stale``) until references resume, then rejoined in T. (Zero torque let the hub coast: a trajectory
SIGSTOPped 5 s in mid-move, one process per node, left the hub to drift from 0.25 to 2.46 rad, and the
controller then met a 1.7 rad error at the 10 N m limit: 0.23 m of tip deflection; in one campaign run the
plant left the model's range.) After an outage of the estimate, the first state usually arrives before its
estimate and is still answered with zero. Triggering on the state keeps the check going exactly while a
plant or bridge is there to command, needs no timer, and never gives more than one command per stamp, so a
lockstep plant is answered exactly once per state; in lockstep, where time stops with the inputs, lost input
is a stall that the plant reports. Before the first sample of each needed input nothing is published. Ages
are stamp differences, so the node reads no clock: it needs no use_sim_time in lockstep, and a node clock in
another time domain cannot make every input look stale.

Rejoin: at the first command after more than ``stale_timeout`` without one (stale inputs, a stopped
node), and at a first command of the run more than REJOIN_NOTICE off the reference, the law tracks a
smooth path from the hub angle and rate it acts on back to the reference in ``rejoin_time`` s
(flexlink.control.rejoin) instead of meeting the whole error at once.

Parameters: ``law`` and every law parameter (ROS name ``lambda`` is the core's ``lam``) are retunable;
each change rebuilds the law from the current values (the laws are memoryless) and takes effect at the
next sample; a switch of ``law`` hands the torque over linearly in ``switch_samples`` samples
(flexlink.control.laws.BumplessSwitch), so it does not step; a change the law refuses (negative gain,
b_min > b_max, unknown law, non-finite) changes nothing and returns the reason. The cross-parameter
rules of all laws are checked, not only the active one.
"""

from __future__ import annotations

import dataclasses
import sys

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flexlink.control.laws import (
    LAW_NAMES,
    LAW_PARAMS,
    PUBLIC_NAMES,
    BumplessSwitch,
    ControlOutput,
    Law,
    check_law_params,
    make_law,
    public_name,
)
from flexlink.control.rejoin import Rejoin
from flexlink.control.state_observer import StateObserver
from flexlink.errors import ControlError
from flexlink.model.arm import ArmModel, model_of, model_params
from flexlink.params import ParamSpec
from flexlink.ros.convert import (
    JointSample,
    MessageError,
    controller_status,
    estimate,
    float64,
    joint_sample,
    ref_sample,
    seconds_to_ns,
    to_ns,
)
from flexlink.ros.executor import newest_only, one_source
from flexlink.ros.log import NodeLog
from flexlink.ros.node_main import run_node
from flexlink.ros.params import declare_specs
from flexlink.ros.qos import CONTROL_QOS, INPUT_QOS
from flexlink.timeline import MAX_GAP, Refusals, TimeLine
from flexlink.trajectory import RefSample
from flexlink_msgs.msg import ControllerStatus, EsoEstimate, Reference

ROS_NAME = PUBLIC_NAMES  # DESIGN.md names the parameter lambda, a Python keyword in the core


def _law_specs() -> tuple[ParamSpec, ...]:
    out: dict[str, ParamSpec] = {}
    for specs in LAW_PARAMS.values():
        for spec in specs:
            ros = dataclasses.replace(spec, name=ROS_NAME.get(spec.name, spec.name))
            if out.setdefault(ros.name, ros) != ros:
                raise AssertionError(f"laws declare {ros.name} differently")
    return tuple(out.values())


CONTROLLER_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("law", "robust_adrc", "hub control law", choices=LAW_NAMES),
    *_law_specs(),
    ParamSpec("switch_samples", 100, "a law switch hands the torque over from the old law to the new one "
              "linearly over this many samples (bumpless transfer; 1 = switch at once)", low=1),
    ParamSpec("rejoin_time", 1.0, "after more than stale_timeout without a computed command, the law tracks "
              "a smooth path from the hub's estimated angle and rate back to the reference, this long "
              "(flexlink.control.rejoin; 0 = meet the whole error at once)", "s", low=0.0, high=60.0),
    ParamSpec("h", 1e-3, "sample period of joint_states (computed torque's state observer)", "s",
              low=0.0, low_open=True),
    ParamSpec("stale_timeout", 0.05, "a needed input older than this makes the controller command zero "
              "torque, or, the reference alone, stop and hold the hub (keep it several control periods "
              "long)", "s", low=0.0, low_open=True),
    MAX_GAP,
    *model_params("controller's"),
)
READ_ONLY = ("model.modes", "h")
OBSERVER_RESTART = 100  # periods: a longer gap restarts computed torque's state observer
CLOCK_DOMAIN_NS = 86_400 * 10**9  # inputs a day apart: different clocks, not a late node
HELD_INPUTS = ("estimate", "joint_states")  # what a hold needs of the inputs (not the stale reference)
REJOIN_NOTICE = 1e-3  # rad: a first command further off the reference rejoins it (a late start)
RECENT = 64  # samples of each input kept for matching stamps: beyond stale_timeout's 50 at 1 kHz


def law_values(law: str, values: dict) -> dict:
    """Core parameters of ``law`` from the node's values (ROS names)."""
    return {s.name: values[ROS_NAME.get(s.name, s.name)] for s in LAW_PARAMS[law]}


_LAW_NAMES_ROS = {law: frozenset(ROS_NAME.get(s.name, s.name) for s in LAW_PARAMS[law]) for law in LAW_NAMES}


def _check(changes: dict, values: dict) -> None:
    """The rules a change can break: those of the laws it touches (every law's, so a switch to another
    law cannot fail later) and the arm model's. Checking all of them on every set cost 0.2 ms of the
    executor's thread per call (a parameter storm at 200/s, the fault campaign)."""
    for law in LAW_NAMES:
        if not _LAW_NAMES_ROS[law].isdisjoint(changes):
            check_law_params(law, law_values(law, values))
    if any(name.startswith("model.") for name in changes):
        model_of(values)


def _needed_inputs(law: Law) -> tuple[str, ...]:
    """The inputs ``law`` computes from (decided when the law is built, not per sample)."""
    if law.name == "computed_torque":
        return ("joint_states", "reference")
    if law.params.get("kf", 0.0) > 0.0:  # modal damping: the state's q_f, dq_f too
        return ("estimate", "reference", "joint_states")
    return ("estimate", "reference")


class ControllerNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        self.log = NodeLog(self)
        self.p = declare_specs(self, CONTROLLER_PARAMS, read_only=READ_ONLY, check=_check,
                               apply=self._apply)
        self._basis = model_of(self.p)
        self.model = ArmModel(self._basis)
        self.model.hub_dynamics([0.0] * self.model.n, [0.0] * self.model.n)  # compile before time starts
        self.law: Law = self._make_law(dict(self.p), self.model)
        self._names = _needed_inputs(self.law)
        self._observer: StateObserver | None = None  # computed torque's, built at its first sample
        self._observed_ns = 0
        self.stale_count = 0
        self.clock_mismatches = 0  # samples whose inputs came from different clocks (see _clock_mismatch)
        self._mismatch_ns = -1
        self._inputs: dict[str, tuple | None] = {"estimate": None, "reference": None, "joint_states": None}
        # stamp -> (stamp, value) of the last RECENT samples of each input, in stamp order
        self._recent: dict[str, dict[int, tuple]] = {name: {} for name in self._inputs}
        self._done_ns = -1  # newest stamp a command was published for
        self._computed_ns = -1  # newest stamp a command was computed (not stale) for
        self._rejoin = Rejoin(self.p["rejoin_time"])
        self._held: RefSample | None = None  # the hold point while the reference is stale
        self._line: TimeLine[tuple] = TimeLine(seconds_to_ns(self.p["max_gap"]))  # the states' stamps
        self._refusals = Refusals(self.log.warning, "input")
        self._cmd_pub = self.create_publisher(Float64, "torque_command", CONTROL_QOS)
        self._status_pub = self.create_publisher(ControllerStatus, "controller/status", CONTROL_QOS)
        # newest sample of each input: a controller that fell behind answers the present, at the newest stamp
        # all three carry (flexlink.ros.qos); with the state alone newest, the estimate and reference queues
        # stayed ten samples behind on a loaded machine and no stamp ever matched
        # and, in a container whose nodes publish them, none from another process (a second source)
        for kind, topic, callback in ((EsoEstimate, "eso/estimate", self._on_estimate),
                                      (Reference, "reference", self._on_reference),
                                      (JointState, "joint_states", self._on_state)):
            one_source(newest_only(self.create_subscription(kind, topic, callback, INPUT_QOS)),
                       self._refusals.refuse)
        gains = ", ".join(f"{public_name(k)} = {v:g}" for k, v in self.law.params.items()
                          if isinstance(v, float | int))
        self.log.info(f"{self.law.name} law ({gains}); a torque_command per sample from "
                      f"{', '.join(self._names)}")

    # --- parameters -----------------------------------------------------------------------------------
    def _make_law(self, values: dict, model: ArmModel) -> Law:
        law = values["law"]
        extra = {"hub_dynamics": model.hub_dynamics} if law == "computed_torque" else \
            {"coupling": model.coupling}
        return make_law(law, **law_values(law, values), **extra)

    def _apply(self, changes: dict, merged: dict) -> None:
        self._line.max_gap_ns = seconds_to_ns(merged["max_gap"])
        self._rejoin.duration = merged["rejoin_time"]
        model = self.model
        if any(name.startswith("model.") for name in changes):
            model = ArmModel(model_of(merged), basis=self._basis)
        if model is self.model and merged["law"] == self.law.name:
            # a gain retuned, in place: no rebuild per set, and a hand-over under way goes on
            self.law.set_params(**{k: v for k, v in law_values(self.law.name, merged).items()
                                   if ROS_NAME.get(k, k) in changes})
            self._names = _needed_inputs(self.law)
            return
        law = self._make_law(merged, model)
        if law.name != self.law.name:
            self.log.info(f"law switched from {self.law.name} to {law.name}, handed over in "
                          f"{merged['switch_samples']} samples")
            law = BumplessSwitch(self.law, law, merged["switch_samples"])
        if model is not self.model or law.name != "computed_torque":
            self._observer = None
        self.model, self.law, self._names = model, law, _needed_inputs(law)

    # --- inputs ---------------------------------------------------------------------------------------
    def _on_estimate(self, msg: EsoEstimate) -> None:
        self._accept("estimate", msg.header.stamp, estimate, msg)

    def _on_reference(self, msg: Reference) -> None:
        self._accept("reference", msg.header.stamp, ref_sample, msg)

    def _on_state(self, msg: JointState) -> None:
        self._accept("joint_states", msg.header.stamp, joint_sample, msg)

    def _accept(self, name: str, stamp, convert, msg) -> None:
        """Take one input sample if it is well-formed and its stamp fits the node's time line (the states'
        stamps: flexlink.timeline; an estimate or reference stamped beyond the next state answers none, one
        stamped before the one held would hide it: a foreign one arriving late left a lockstep sample
        unanswered for good; one stamped like it is a re-send, ignored)."""
        ns = to_ns(stamp)
        try:
            value = convert(msg)
        except MessageError as err:
            self._refusals.refuse(f"{name}: {err}")
            return
        if name != "joint_states":
            held = self._inputs[name]
            if self._line.ahead(ns):
                self._refusals.refuse(f"{name} stamped {ns * 1e-9:.6f} s, beyond the newest state "
                                      f"({self._line.last_ns * 1e-9:.6f} s) by more than max_gap")
            elif held is not None and ns < held[0]:
                self._refusals.refuse(f"{name} stamped {ns * 1e-9:.6f} s, before the one held "
                                      f"({held[0] * 1e-9:.6f} s): out of order")
            elif held is None or ns > held[0]:
                self._keep(name, (ns, value))
                self._step(False)
            return
        offer = self._line.offer(ns, (ns, value))
        for reason in offer.refused:
            self._refusals.refuse(f"{name}: {reason}")
        for entry in offer.use:
            last = self._inputs[name]
            if last is not None and entry[0] < last[0]:  # the line restarted behind (a restarted plant):
                self._inputs["estimate"] = self._inputs["reference"] = None  # theirs restart with it
                for recent in self._recent.values():
                    recent.clear()
            self._keep(name, entry)
            self._step(True)

    def _keep(self, name: str, entry: tuple) -> None:
        """``entry`` (stamp, value) is the newest sample of input ``name``."""
        self._inputs[name] = entry
        recent = self._recent[name]
        recent[entry[0]] = entry
        if len(recent) > RECENT:
            del recent[next(iter(recent))]

    @property
    def rejected(self) -> int:
        """Input samples refused so far (malformed, or stamped off the time line)."""
        return self._refusals.count

    def _needed(self) -> list[tuple[str, tuple | None]]:
        return [(n, self._inputs[n]) for n in self._names]

    # --- output ---------------------------------------------------------------------------------------
    def _step(self, check_stale: bool) -> None:
        needed = self._needed()
        if any(entry is None for _, entry in needed):
            return
        ns = self._newest_common()
        if ns is not None:
            self._compute(ns)
        elif self._held is not None and self._reference_stale() \
                and (held_ns := self._newest_common(HELD_INPUTS)) is not None:
            self._compute(held_ns, hold=True)  # holding: each stamp the other inputs have is answered
        elif check_stale:
            stamps = {entry[0] for _, entry in needed}
            ns = self._inputs["joint_states"][0]
            if max(stamps | {ns}) - min(stamps | {ns}) > CLOCK_DOMAIN_NS:
                self._clock_mismatch(needed, ns)
            else:
                self._check_stale(ns)

    def _reference_stale(self) -> bool:
        """The newest reference is older than stale_timeout at the newest state's stamp."""
        ref, js = self._inputs["reference"], self._inputs["joint_states"]
        return ref is None or js is None or js[0] - ref[0] > seconds_to_ns(self.p["stale_timeout"])

    def _newest_common(self, names: tuple[str, ...] | None = None) -> int | None:
        """The newest stamp after the last command's at which every needed input (of ``names``, if given)
        has a sample, if any."""
        first, *rest = (self._recent[n] for n in self._names if names is None or n in names)
        for ns in reversed(first):
            if ns <= self._done_ns:
                return None
            if all(ns in recent for recent in rest):
                return ns
        return None

    def _compute(self, ns: int, hold: bool = False) -> None:
        """The command of stamp ``ns``: the law on that stamp's inputs, toward the reference, or with
        ``hold`` (the reference stale) toward the hold point."""
        # the inputs of stamp ns; one the law does not need is its newest (modal damping off: joint_states)
        est, ref, js = (self._recent[n].get(ns, self._inputs[n]) for n in ("estimate", "reference",
                                                                            "joint_states"))
        q, dq = (js[1].q, js[1].dq) if js is not None else (None, None)
        e = est[1] if est is not None else (0.0, 0.0, 0.0)
        try:
            if self.law.name == "computed_torque":
                q, dq = self._observe(js[1])
            hub = (q[0], dq[0]) if self.law.name == "computed_torque" else e[:2]  # what the law acts on
            if hold:
                target = self._hold(ns, *hub)
            else:
                target = ref[1]
                if self._held is not None:  # references resumed after a hold: back to them, smoothly
                    self._held = None
                    self._rejoin.start(ns, *hub, target)
                    self.log.warning(
                        f"reference resumed: rejoining it from {hub[0] - target.position:+.4f} rad off in "
                        f"{self._rejoin.duration:g} s (rejoin_time)")
                elif self._computed_ns < ns - seconds_to_ns(self.p["stale_timeout"]):  # the first, too
                    self._resume(ns, *hub, target)
            out = self.law.compute(self._rejoin(ns, target), e, q, dq)
        except ControlError as err:
            self.log.error(f"no command for t={ns * 1e-9:.6f} s: {err}", throttle=1.0)
            return
        self._computed_ns = ns
        self._publish(ns, out, stale=hold)

    def _hold(self, ns: int, q: float, dq: float) -> RefSample:
        """The hold point; at the first stamp of a hold, a smooth stop from the hub angle ``q`` and rate
        ``dq`` to it (module docstring, Stale input)."""
        if self._held is None:
            # the stop covers dq T / 2 in rejoin_time T: the rejoin path from (q, dq) to q + dq T / 2 at
            # rest is monotone, its rate dq (1 - s)^2 (1 + 2 s), s = t / T (flexlink.control.rejoin)
            self._held = RefSample(q + dq * self._rejoin.duration / 2.0, 0.0, 0.0)
            self._rejoin.start(ns, q, dq, self._held)
            self.stale_count += 1
            self.log.warning(
                f"reference stale (its newest is {(ns - self._inputs['reference'][0]) * 1e-9:.3f} s old; "
                f"stale_timeout {self.p['stale_timeout']:g} s): stopping the hub at "
                f"{self._held.position:.4f} rad and holding it until references resume")
        return self._held

    def _resume(self, ns: int, q: float, dq: float, ref) -> None:
        """The first command after more than stale_timeout without one, or a first command of the run more
        than REJOIN_NOTICE off the reference (a late start; a normal one is on it and is left alone, so a
        run's commands stay the batch loop's): the law rejoins the reference from the hub angle and rate it
        acts on (flexlink.control.rejoin)."""
        if self._computed_ns < 0 and abs(q - ref.position) <= REJOIN_NOTICE:
            return
        self._rejoin.start(ns, q, dq, ref)
        if self._rejoin.active:
            after = f"after {(ns - self._computed_ns) * 1e-9:.3f} s without a command" if \
                self._computed_ns >= 0 else "late: the first command"
            self.log.warning(
                f"control resumes {after}: rejoining the reference from {q - ref.position:+.4f} rad off in "
                f"{self._rejoin.duration:g} s (rejoin_time)")

    def _observe(self, sample: JointSample) -> tuple:
        """Computed torque's estimate of (q, dq) at ``sample``: its measured hub angle and applied torque."""
        periods = round((sample.ns - self._observed_ns) / seconds_to_ns(self.p["h"]))
        if self._observer is None or periods > OBSERVER_RESTART:
            self._observer = StateObserver(self.model, self.p["h"])
            periods = 1
        self._observed_ns = sample.ns
        return self._observer.update(sample.q[0], sample.tau, max(periods, 1))

    def _clock_mismatch(self, needed: list[tuple[str, tuple | None]], ns: int) -> None:
        """Inputs a day or more apart are not late: their stamps come from different clocks (a node on
        system time next to a lockstep plant's /clock). Said as such, with the fix, counted, and answered
        with zero torque (stale), as a stale input is: "estimate is 1797354588 s old" hid the cause."""
        if ns == self._mismatch_ns:  # answered (the two clocks' stamps do not order: not _done_ns)
            return
        self._mismatch_ns = ns
        self.clock_mismatches += 1
        stamps = ", ".join(f"{name} at {entry[0] * 1e-9:.3f} s" for name, entry in needed if entry)
        self.log.error(
            f"clock-domain mismatch: inputs stamped years apart ({stamps}): some nodes run on simulation "
            "time (/clock of a lockstep plant), others on system time. Start every node next to a lockstep "
            "plant with use_sim_time:=true (flexlink launch does), or run the plant with mode:=realtime; "
            "commanding zero torque", throttle=5.0)
        zero = ControlOutput(self.law.name, 0.0, 0.0, 0.0, 0.0, False, 0.0)
        self._cmd_pub.publish(float64(0.0))
        self._status_pub.publish(controller_status(ns, zero, True))

    def _check_stale(self, ns: int) -> None:
        """Command zero torque, stamped ``ns``, if a needed input is older than stale_timeout at ``ns``;
        if only the reference is, hold the hub instead (module docstring)."""
        limit = seconds_to_ns(self.p["stale_timeout"])
        stale = [(name, ns - entry[0]) for name, entry in self._needed() if ns - entry[0] > limit]
        if not stale or ns <= self._done_ns:
            return
        if [name for name, _ in stale] == ["reference"]:
            held_ns = self._newest_common(HELD_INPUTS)
            if held_ns is not None:
                self._compute(held_ns, hold=True)
            return
        self.stale_count += 1
        ages = ", ".join(f"{name} is {age * 1e-9:.3f} s old" for name, age in stale)
        self.log.warning(f"stale input ({ages}; stale_timeout {self.p['stale_timeout']:g} s): "
                         f"commanding zero torque", throttle=1.0)
        self._publish(ns, ControlOutput(self.law.name, 0.0, 0.0, 0.0, 0.0, False, 0.0), stale=True)

    def _publish(self, ns: int, out: ControlOutput, stale: bool) -> None:
        self._done_ns = ns
        self._cmd_pub.publish(float64(out.tau))
        self._status_pub.publish(controller_status(ns, out, stale))

    def stop(self) -> None:
        """The run's end (node_main): the total of refused inputs, said once."""
        self._refusals.total()


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(ControllerNode, args))

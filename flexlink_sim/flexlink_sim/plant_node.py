"""``plant``: the simulated flexible-link arm (flexlink.model.plant.Plant) behind joint_states and
torque_command.

Topics (relative names): publishes ``joint_states`` (stamp = sample time, effort[0] = torque applied
over the period that ended at the sample), ``/clock`` (the sample time) and, once at the end of a run,
``diagnostics`` (the run summary); subscribes ``torque_command`` (std_msgs/Float64) and
``controller/status`` (its stamp names the state a command was computed from).

Time starts when the graph is connected (``min_subscribers`` matched on joint_states and a torque_command
publisher matched) and the loop has closed once: state 0 is re-published every second until its command
arrives (in lockstep with the same stamp and payload), so a sample lost to discovery at start-up cannot
deadlock the run. Then, per period k:

- lockstep: stamps are the simulation time t_k = k h. Publish /clock(t_k) and joint_states(t_k), wait
  for the one torque_command computed from it (exactly one is in flight, so arrival order matches),
  integrate to t_k+1. Deterministic; the other nodes run on /clock (use_sim_time).
- realtime: the loop ticks at the absolute deadlines t0 + k h of the monotonic clock, integrates with the
  latest command held (ZOH) and stamps each sample with the system time at which it is published, as the
  hardware bridge does (the other nodes run on system time). A state whose controller/status did not arrive
  before the next deadline (t0 + (k + 1) h for state k) is a missed deadline; state-to-status latency is
  measured; periods integrated while the loop was late (the simulation time k h is kept on the wall clock)
  are overruns, without a published sample. On flexlink's executor the ticks run on the executor's own
  thread (LeanExecutor.every: the sample goes to the control nodes of the container as a chain of calls,
  with no cross-thread wake), elsewhere on a loop thread (flexlink.rt.PeriodicLoop); that thread takes
  ``thread_priority``, ``cpu_affinity`` and ``lock_memory`` (flexlink.rt). With a loop thread, commands and
  parameter changes arrive on the executor thread: a lock keeps a payload change (and the bookkeeping of
  published samples) from interleaving with a period's integration; a command is a single assignment of the
  held torque. A command older than ``command_timeout`` is not held: the hub gets the torque of the motor
  at 0 V (``motor_brake`` * -dq_r, the SRV02's back-EMF), as the rig's bridge puts 0 V after its timeout,
  until commands resume (counted, warned; no latch: the simulation has no arm service). Holding the last
  torque through a 5 s controller stall swung the arm 0.78 rad (the fault campaign).

The plant's own clock: its stamps come from the simulation (lockstep) or the system clock (realtime)
and its timers use the steady clock, so ``use_sim_time`` only changes the stamps of its log messages.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flexlink.control.laws import TORQUE_LIMIT
from flexlink.errors import ModelError
from flexlink.hw.rig import C2_SRV02
from flexlink.model.arm import ARM_PARAMS, ArmParameters
from flexlink.model.draws import UnitNormals
from flexlink.model.plant import Plant
from flexlink.params import ParamSpec
from flexlink.ros.convert import (
    clock,
    header,
    joint_names,
    joint_state,
    seconds_to_ns,
    summary_values,
    to_ns,
)
from flexlink.ros.executor import LeanExecutor, Periodic, newest_only, one_source, superseded
from flexlink.ros.log import NodeLog
from flexlink.ros.node_main import run_node
from flexlink.ros.params import declare_specs
from flexlink.ros.qos import CLOCK_QOS, CONTROL_QOS, INPUT_QOS, SUMMARY_QOS
from flexlink.rt import RT_PARAMS, Durations, PeriodicLoop, RealtimeSettings, apply_realtime, problems_message
from flexlink.sim import SIM_PARAMS, hub_measurement
from flexlink.timeline import Refusals
from flexlink_msgs.msg import ControllerStatus

NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("mode", "lockstep", "timing: lockstep (wait for each command, deterministic) or realtime "
              "(1 kHz wall-clock timer, latest command held)", choices=("lockstep", "realtime")),
    ParamSpec("duration", 0.0, "simulated time after which the plant publishes a final state, reports and "
              "exits (0: run until stopped)", "s", low=0.0),
    ParamSpec("torque_limit", TORQUE_LIMIT.default, "actuator limit: commands are clipped to +-torque_limit",
              "N m", low=0.0, low_open=True),
    ParamSpec("max_abs_torque", 10 * TORQUE_LIMIT.default, "a command with |tau| above this (or non-finite) "
              "is absurd: zero torque is applied and the event counted", "N m", low=0.0, low_open=True),
    ParamSpec("command_timeout", 0.05, "realtime: a torque_command older than this is dropped and the hub "
              "torque becomes motor_brake * -dq_r, as on the rig at 0 V, until commands resume (0: hold the "
              "last command however old; lockstep waits for each command instead)", "s", low=0.0),
    ParamSpec("motor_brake", C2_SRV02, "realtime: hub torque per hub speed with the motor at 0 V after a "
              "command timeout (the SRV02's back-EMF constant C2; 0: the hub coasts)", "N m s/rad", low=0.0),
    ParamSpec("min_subscribers", 3, "joint_states subscriptions that must be matched before time starts "
              "(eso, controller, trajectory)", low=0),
    ParamSpec("min_clock_subscribers", 0, "/clock subscriptions that must be matched before time starts "
              "(flexlink launch sets it: the nodes on sim time and the observers that record /clock)", low=0),
)
PLANT_PARAMS: tuple[ParamSpec, ...] = (
    ARM_PARAMS + tuple(s for s in SIM_PARAMS if s.name != "duration") + NODE_PARAMS + RT_PARAMS
)
RUNTIME = frozenset({"Mc", "Ic", "rc", "disturbance_std", "noise_std", "torque_limit", "max_abs_torque",
                     "command_timeout", "motor_brake"})
READ_ONLY = tuple(s.name for s in PLANT_PARAMS if s.name not in RUNTIME)
PAYLOAD = ("Mc", "Ic", "rc")
STALL_AFTER_S = 2.0  # first "waiting for ..." report; repeated every STALL_REPEAT_S
STALL_REPEAT_S = 5.0
RETRY_S = 1.0  # re-publication period of state 0 until the loop has closed once
SENT_KEPT = 256  # realtime: published samples remembered to match late controller/status messages


class PlantNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("plant", **kwargs)
        self.log = NodeLog(self)
        self.p = declare_specs(self, PLANT_PARAMS, read_only=READ_ONLY, apply=self._apply)
        p = self.p
        self.arm = ArmParameters.from_values(**{s.name: p[s.name] for s in ARM_PARAMS})
        self.plant = Plant(self.arm, p["h"], p["substeps"] or None)
        self.plant.model.step(self.plant.x, 0.0, p["h"], self.plant.substeps)  # compile before time starts
        self._n = self.plant.model.n
        self._names = joint_names(self._n - 1)
        self._h_ns = seconds_to_ns(p["h"])
        self._final = math.ceil(p["duration"] / p["h"] - 1e-9) if p["duration"] > 0 else None
        self._draws = UnitNormals(p["seed"], None if self._final is None else self._final + 1)
        self._payload_step = round(p["payload_time"] / p["h"]) if p["payload_time"] > 0 else -1
        self._lockstep = p["mode"] == "lockstep"

        self._state_pub = self.create_publisher(JointState, "joint_states", CONTROL_QOS)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS)
        self._summary_pub = self.create_publisher(DiagnosticArray, "diagnostics", SUMMARY_QOS)
        self._cmd_sub = one_source(newest_only(
            self.create_subscription(Float64, "torque_command", self._on_command, INPUT_QOS)), self._refuse)
        self.create_subscription(ControllerStatus, "controller/status", self._on_status, INPUT_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(0.1, self._watch, clock=steady)
        self._rt = RealtimeSettings.of(p)  # refuses a bad cpu_affinity at start-up
        if self._rt.lock_memory and p["mode"] == "realtime":
            # mlockall is process-wide and its first call takes ~0.1 s (every page of the interpreter):
            # at start-up, not in the loop thread when time starts (a 0.15 s gap after the first sample,
            # which the observer refused as beyond max_gap)
            problems = apply_realtime(RealtimeSettings(lock_memory=True))
            if problems:
                self.log.warning(problems_message(problems))
            self._rt = dataclasses.replace(self._rt, lock_memory=False)
        self._loop: PeriodicLoop | Periodic | None = None
        self._lock = threading.RLock()  # one period's integration vs a payload change or a command
        self.done = Future()

        self.phase = "graph"  # graph -> closing (state 0 out, no command yet) -> running -> done
        self.applied = 0.0  # torque applied over the last period [N m]
        self._hold = 0.0  # realtime: latest admitted command
        self._t_command = 0.0  # realtime: monotonic time it arrived
        self._timed_out = False  # realtime: braking at 0 V since the last command grew too old
        self._waiting = False  # lockstep: a state is out and its command has not arrived
        self._since = time.monotonic()  # start of the current wait (graph, or command)
        self._last_report = -math.inf
        self._last_publish = 0.0
        self._stamp_ns = 0  # stamp of the last published state
        self._sent: dict[int, tuple[int, float]] = {}  # realtime: stamp -> (k, wall time published)
        self._answered = -1  # realtime: newest k whose controller/status arrived before the next tick
        self._wall_start = 0.0
        self.stats = dict(samples=0, rejected_torques=0, unexpected_commands=0, deadline_misses=0,
                          overruns=0, command_timeouts=0)
        self.latencies = Durations()
        self._torque_refusals = Refusals(self.log.warning, "torque_command")
        self.log.info(
            f"{p['mode']} plant, h = {p['h']:g} s, {self._n - 1} modes, "
            f"duration = {p['duration']:g} s; time starts when the graph is connected")

    # --- parameters -----------------------------------------------------------------------------------
    def _apply(self, changes: dict, merged: dict) -> None:
        payload = {k: changes[k] for k in PAYLOAD if k in changes}
        if payload:
            with self._lock:
                self.plant.set_payload(**payload)  # ParameterError / ModelError refuse the change
            self.log.info(f"payload changed at t = {self.plant.t:.3f} s: {payload}")

    # --- start and watchdog (steady clock, 10 Hz) -----------------------------------------------------
    def _graph_missing(self) -> str:
        missing = []
        need, have = self.p["min_subscribers"], self._state_pub.get_subscription_count()
        if have < need:
            missing.append(f"joint_states has {have} of {need} subscribers matched")
        # /clock is a writer of its own: a reader matched on joint_states may not be on /clock yet, and a
        # volatile /clock sample written before the match never reaches it (a recorder lost t = 0)
        need, have = self.p["min_clock_subscribers"], self._clock_pub.get_subscription_count()
        if have < need:
            missing.append(f"/clock has {have} of {need} subscribers matched")
        if self._cmd_sub.get_publisher_count() == 0:
            missing.append("torque_command has no publisher matched")
        return "; ".join(missing)

    def _watch(self) -> None:
        now = time.monotonic()
        if self.phase == "graph":
            missing = self._graph_missing()
            if not missing:
                self.phase = "closing"
                self._publish_state()
                return
            self._report(now, f"waiting for the graph before starting time: {missing}")
        elif self._waiting:
            if self.phase == "closing" and now - self._last_publish >= RETRY_S:
                self._publish_state()  # lockstep: same stamp and payload, answered idempotently
            cmd = "publisher matched, no message" if self._cmd_sub.get_publisher_count() else \
                "no publisher matched"
            self._report(now, f"waiting for torque_command for t={self.plant.t:.3f} s ({cmd} for "
                              f"{now - self._since:.1f} s)")

    def _report(self, now: float, message: str) -> None:
        if now - self._since >= STALL_AFTER_S and now - self._last_report >= STALL_REPEAT_S:
            self._last_report = now
            self.log.warning(message)

    # --- the loop ----------------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        k = self.plant.steps
        # realtime: the system time, as rcl's RCL_SYSTEM_TIME reads it (CLOCK_REALTIME); rclpy's Clock.now()
        # cost 24 us a call in the loop thread (its handle's lock and a Time object)
        ns = k * self._h_ns if self._lockstep else time.time_ns()
        q = self.plant.q.tolist()
        q[0] = hub_measurement(q[0], self.p["noise_std"] * self._draws.noise(k), self.p["encoder_counts"])
        self._waiting = self._lockstep or self.phase == "closing"
        self._since = self._last_publish = time.monotonic()
        self._stamp_ns = ns
        if not self._lockstep:
            with self._lock:
                self._sent[ns] = (k, self._last_publish)
                if len(self._sent) > SENT_KEPT:
                    del self._sent[next(iter(self._sent))]
        self.stats["samples"] += 1
        self._clock_pub.publish(clock(ns))
        self._state_pub.publish(joint_state(ns, self._names, q, self.plant.dq.tolist(), self.applied))

    def _admit(self, tau: float) -> float:
        """The torque the plant applies for the command ``tau``."""
        if not (math.isfinite(tau) and abs(tau) <= self.p["max_abs_torque"]):
            self._refuse(f"{tau!r} is non-finite or above max_abs_torque = {self.p['max_abs_torque']:g} N m: "
                         "applying zero torque")
            return 0.0
        lim = self.p["torque_limit"]
        return min(max(tau, -lim), lim)

    def _refuse(self, reason: str) -> None:
        """A torque command refused: counted, said at most once a second (a throttled rclpy log call costs
        ~0.4 ms even when it prints nothing, and a 1 kHz flood of bad commands cost the loop 0.019 of its
        deadlines)."""
        self.stats["rejected_torques"] += 1
        self._torque_refusals.refuse(reason)

    def _advance(self, tau: float) -> bool:
        """Integrate one period with ``tau`` held; False (and the run ended with exit 1) if the state
        became non-finite."""
        k = self.plant.steps
        if k == self._payload_step:
            self.set_parameters([Parameter("Mc", value=self.p["payload_Mc"])])
        try:
            self.plant.advance(tau, self.p["disturbance_std"] * self._draws.disturbance(k))
        except ModelError as err:
            self.log.error(str(err))
            self._finish(1)
            return False
        self.applied = tau
        return True

    def _on_command(self, msg: Float64) -> None:
        if not self._waiting:
            if self.phase == "running":
                self._hold, self._t_command = self._admit(msg.data), time.monotonic()
            else:
                self.stats["unexpected_commands"] += 1
            return
        now = time.monotonic()
        self.latencies.add(now - self._last_publish)
        self._waiting = False
        tau = self._admit(msg.data)
        if self.phase == "closing":
            self.phase = "running"
            self._wall_start = now
            self.log.info("loop closed: time starts")
        if self._final is not None and self.plant.steps >= self._final:
            self._finish(0)
        elif self._lockstep:
            if self._advance(tau):
                self._publish_state()
        else:
            self._hold, self._t_command = tau, now
            self._answered = 0
            if isinstance(self.executor, LeanExecutor):  # the ticks on the executor's thread (its docstring)
                problems = apply_realtime(self._rt)
                if problems:
                    self._rt_problems(problems)
                self._loop = self.executor.every(self.p["h"], self._tick, self)
            else:
                self._loop = PeriodicLoop(self.p["h"], self._tick, self._rt, name="plant-loop",
                                          on_problems=self._rt_problems)
                self._loop.start()
            self._wall_start = self._loop.start_time

    def _rt_problems(self, problems) -> None:
        self.log.warning(problems_message(problems))

    def _on_status(self, msg: ControllerStatus) -> None:
        if self._lockstep or self.phase != "running":
            return
        with self._lock:
            sent = self._sent.pop(to_ns(msg.header.stamp), None)
        if sent is not None:
            k, wall = sent
            now = time.monotonic()
            self.latencies.add(now - wall)
            # answered in time: before the next deadline, t0 + (k + 1) h (state k is due at t0 + k h), also
            # when the loop runs late (ticks on the executor's thread wait for the answer they start)
            if k == self.plant.steps and now <= self._wall_start + (k + 1) * self.p["h"]:
                self._answered = k

    def _tick(self, k: int, periods: int) -> bool:
        """Deadline ``k`` of the loop thread: ``periods`` since the last one (> 1 after an overrun)."""
        if self._answered != self.plant.steps:
            self.stats["deadline_misses"] += 1
        if self._final is not None and self.plant.steps >= self._final:
            self._finish(0)
            return False
        if self._final is not None:
            periods = min(periods, self._final - self.plant.steps)
        self.stats["overruns"] += periods - 1
        timeout = self.p["command_timeout"]
        if timeout > 0 and time.monotonic() - self._t_command > timeout:
            if not self._timed_out:
                self._timed_out = True
                self.stats["command_timeouts"] += 1
                self.log.warning(
                    f"no torque_command for {timeout:g} s: motor at 0 V (back-EMF brake) until commands "
                    f"resume ({self.stats['command_timeouts']} timeouts so far)", throttle=1.0)
        elif self._timed_out:
            self._timed_out = False
            self.log.info("torque_command resumed")
        with self._lock:
            for _ in range(periods):
                tau = -self.p["motor_brake"] * self.plant.dq[0] if self._timed_out else self._hold
                if not self._advance(tau):
                    return False
        self._publish_state()
        return True

    def stop(self) -> None:
        """End the realtime loop thread (run_nodes calls it when spinning ends); say the count of refused
        torque commands, if any."""
        if self._loop is not None:
            self._loop.stop()
        self._torque_refusals.total()

    # --- end of run -----------------------------------------------------------------------------------------
    def summary(self) -> dict:
        """Counters of the run so far; wall_time, realtime_factor and latency_ms_* are wall-clock figures."""
        lat = self.latencies
        wall = time.monotonic() - self._wall_start if self._wall_start else 0.0
        return dict(mode=self.p["mode"], sim_time=self.plant.t, steps=self.plant.steps, **self.stats,
                    superseded_commands=superseded(self._cmd_sub),
                    wall_time=wall, realtime_factor=self.plant.t / wall if wall > 0 else 0.0,
                    latency_ms_p50=lat.quantile(0.5) * 1e3, latency_ms_p99=lat.quantile(0.99) * 1e3,
                    latency_ms_max=lat.max * 1e3)

    def _finish(self, code: int) -> None:
        if self.phase == "done":
            return
        self.phase = "done"
        self._waiting = False
        summary = summary_values(self.summary())
        self.log.info("run summary " + json.dumps(summary))
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if code == 0 else DiagnosticStatus.ERROR, name=self.get_name(),
            message="run finished" if code == 0 else "run failed", hardware_id="flexlink_sim",
            values=[KeyValue(key=k, value=str(v)) for k, v in summary.items()]
            # the arm the run started with (its mode shapes): what an analysis draws the arm from
            + [KeyValue(key=f"arm.{k}", value=repr(v)) for k, v in dataclasses.asdict(self.arm).items()])
        self._summary_pub.publish(DiagnosticArray(header=header(self._stamp_ns), status=[status]))
        self.done.set_result(code)  # run_node flushes the publishers before the process exits


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(PlantNode, args))


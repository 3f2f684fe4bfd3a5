"""``hardware_bridge``: the Quanser board (or the virtual one) behind joint_states and torque_command.

Topics (relative names): publishes ``joint_states`` (the plant's contract: the modal observer's
[q_r, q_f1, q_f2] and rates, effort[0] = the torque that acted over the period, stamp = system time of the
sample) and ``hardware_bridge/status`` (flexlink_msgs/BridgeStatus) every sample; subscribes
``torque_command``. Services: ``hardware_bridge/arm`` (std_srvs/SetBool: true arms, false disarms) and
``hardware_bridge/reset`` (std_srvs/Trigger: clears a latched fault); refusals say why
(flexlink.hw.safety). The core loop, observer and rules are in flexlink.hw.bridge.

Threads: a dedicated loop thread blocks on the board's sample clock (absolute sample deadlines: the
virtual board's own pacing, the card's hardware clock) and does read -> estimate -> safety -> write ->
publish, so the 1 kHz loop does not wait for the executor; it takes ``thread_priority``, ``cpu_affinity``
and ``lock_memory`` (flexlink.rt; a single warning if the machine refuses one). The executor thread
delivers commands and service requests, stamped with the same monotonic clock.

What the loop thread needs, so that nothing else in the process delays a write past the board watchdog
(measured on the virtual rig with a busy core: the bridge went 57-95 ms without writing, and a run latched
"the board watchdog expired", when these were missing):

- the GIL within a fraction of a period after each blocking call of a sample (the board's read and write,
  the publishes): the node sets Python's switch interval to ``SWITCH_PER_PERIOD * h`` (0.1 ms at 1 kHz;
  CPython's default is 5 ms, and three hand-offs of 5 ms outlast a 12 ms watchdog);
- the thread that holds the GIL not preempted by ordinary processes: the executor thread of the
  bridge's process runs at SCHED_FIFO one below the loop thread's ``thread_priority``
  (``executor_priority``, applied by flexlink.ros.node_main in a process of its own; the shipped rig
  graph's container says the same: ``containers: rig: thread_priority: 49``, the loop thread 50). A
  preempted executor holds the GIL the loop waits for;
- no write that waits for another process: with Fast DDS's shared-memory transport a reader process stopped
  at the wrong instant (Ctrl-Z on a ``topic echo``, a SIGSTOPped controller) stalls every write to it, so
  the bridge's process uses DDS over UDP only (``DDS_UDP_ONLY``, flexlink.ros.transport);
- nothing that can block or take milliseconds in the loop itself: its log lines (a state change: armed,
  a timeout, a fault) are queued and said by the executor thread (a guard condition), and the ESO in the
  same process discretizes a gap in closed form (flexlink.control.eso), not with scipy.

Run: the node starts disarmed at 0 V and streams the sensors as soon as the board samples. It starts its
run when the board samples and the graph is connected (``min_subscribers`` on joint_states, a
torque_command publisher); joint_states is published
from then on (so the trajectory's time origin is the start of the run), the status always. With
``auto_arm`` (virtual board only) it then arms as soon as a command is fresh, and again after a command
timeout once commands are fresh again (never over an operator's disarm, a command conflict or a fault:
those hold until an explicit ``hardware_bridge/arm``); with ``duration`` > 0 it disarms after
that long, reports and exits 0. A second torque_command publisher disarms it (checked every 0.1 s).
``mode`` exists for the launcher, which sets it: only ``realtime`` is accepted, the hardware has no
lockstep.

0 V on every way out: the loop writes 0 V and closes the board in ``finally`` (an exception in the loop
ends the process with exit 1), and ``stop()`` (called by run_node on SIGINT/SIGTERM and at the end,
before anything that can wait) ends the loop first. The board's own watchdog covers a hung process.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections import deque

from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from flexlink.errors import FlexlinkError, ParameterError
from flexlink.hw.bridge import CORE_PARAMS, Bridge, Frame, make_bridge
from flexlink.hw.rig import Conversions
from flexlink.hw.safety import Limits, SafetyError
from flexlink.params import ParamSpec
from flexlink.ros.convert import header, joint_names, joint_state, summary_values
from flexlink.ros.executor import newest_only, superseded
from flexlink.ros.log import NodeLog
from flexlink.ros.node_main import run_node
from flexlink.ros.params import declare_specs
from flexlink.ros.qos import CONTROL_QOS, INPUT_QOS
from flexlink.rt import RT_PARAMS, RealtimeSettings, apply_realtime, problems_message
from flexlink_msgs.msg import BridgeStatus

NODE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "mode",
        "realtime",
        "timing, set by the launcher: the hardware runs in real time only",
        choices=("realtime", "lockstep"),
    ),
    ParamSpec(
        "duration",
        0.0,
        "run length from the start of the run, then disarm, report and exit (0: until stopped)",
        "s",
        low=0.0,
    ),
    ParamSpec(
        "min_subscribers",
        3,
        "joint_states subscriptions that must be matched before the run starts (eso, controller, trajectory)",
        low=0,
    ),
    ParamSpec(
        "publish_every",
        1,
        "publish joint_states and the status every this many board samples: the observer and the safety "
        "rules run at every sample, the control loop at the published rate (ESO h = publish_every * h)",
        low=1,
        high=100,
    ),
    ParamSpec(
        "auto_arm",
        False,
        "arm at the start of the run once a command is fresh, and again after a command timeout (virtual "
        "board only: on the rig arming is a deliberate act)",
    ),
)
BRIDGE_PARAMS = CORE_PARAMS + NODE_PARAMS + RT_PARAMS
LIMIT_NAMES = frozenset(Limits.__dataclass_fields__)
# the gauge offset (calibrated at rest) and the limits; the rest shapes the observer, fixed at start
RUNTIME = frozenset({"gauge_offset"}) | LIMIT_NAMES
# s between the graph checks (connection at start, a second torque_command publisher while armed): on the
# executor, not in the 1 kHz loop, since each one is a call into the middleware
WATCH_S = 0.1
# the GIL's switch interval as a fraction of h (module docstring: what the loop thread needs)
SWITCH_PER_PERIOD = 0.1
READ_ONLY = tuple(s.name for s in BRIDGE_PARAMS if s.name not in RUNTIME)


class BridgeNode(Node):
    # its process's DDS over UDP only (flexlink.ros.transport; module docstring: what the loop thread needs)
    DDS_UDP_ONLY = True

    def __init__(self, **kwargs) -> None:
        super().__init__("hardware_bridge", **kwargs)
        self.log = NodeLog(self)
        self.p = declare_specs(self, BRIDGE_PARAMS, read_only=READ_ONLY, check=_check, apply=self._apply)
        p = self.p
        self._rt = RealtimeSettings.of(p)  # refuses a bad cpu_affinity at start-up
        # the executor thread of this process, just below the loop thread (module docstring: what the
        # loop thread needs); flexlink.ros.node_main applies it where no container sets more
        self.executor_priority = max(0, self._rt.thread_priority - 1)
        self.bridge: Bridge = make_bridge(dict(p))
        self._names = joint_names(p["modes"])
        self._state_pub = self.create_publisher(JointState, "joint_states", CONTROL_QOS)
        self._status_pub = self.create_publisher(BridgeStatus, "hardware_bridge/status", CONTROL_QOS)
        self._cmd_sub = newest_only(
            self.create_subscription(Float64, "torque_command", self._on_command, INPUT_QOS))
        self.create_service(SetBool, "hardware_bridge/arm", self._on_arm)
        self.create_service(Trigger, "hardware_bridge/reset", self._on_reset)
        self.create_timer(WATCH_S, self._watch)
        self._command_count = 0  # torque_command publishers matched, as of the last graph check
        self.done = Future()
        self.phase = "graph"  # graph -> running -> done
        self._started = 0.0
        self._last: Frame | None = None
        self._faults = 0
        # the loop thread's log lines, said by the executor's thread: a log call costs the loop thread
        # milliseconds on a busy machine (rcutils' output, /rosout), and the line can wait
        self._notes: deque[tuple[str, str]] = deque()
        self._say = self.create_guard_condition(self._say_notes)
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch, SWITCH_PER_PERIOD * p["h"]))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bridge-loop", daemon=True)
        self._thread.start()
        self.log.info(
            f"{p['board']} board, h = {p['h']:g} s, disarmed at 0 V; "
            f"voltage_limit = {p['voltage_limit']:g} V, command_timeout = {p['command_timeout']:g} s; "
            "the run starts when the graph is connected"
        )

    # --- parameters -------------------------------------------------------------------------------------
    def _apply(self, changes: dict, merged: dict) -> None:
        if "gauge_offset" in changes:
            self.bridge.conv = Conversions.of(merged)
        if LIMIT_NAMES & set(changes):
            with self.bridge.lock:
                self.bridge.supervisor.limits = Limits.of(merged)

    # --- inputs (executor thread) ---------------------------------------------------------------------
    def _on_command(self, msg: Float64) -> None:
        self.bridge.command(msg.data, time.monotonic())

    def _command_publishers(self) -> int:
        return self._cmd_sub.get_publisher_count()

    def _watch(self) -> None:
        publishers = self._command_count = self._command_publishers()
        if self.phase == "graph":
            # and the board sampling: a board process starting up (imports, the physics compiled) took
            # 0.3-0.8 s, which a run started at connection spent without samples or commands
            if self._last is not None and publishers > 0 \
                    and self._state_pub.get_subscription_count() >= self.p["min_subscribers"]:
                self._started = time.monotonic()
                self.phase = "running"  # read by the loop thread: _started is set first
                self.log.info("graph connected: the run starts")
        elif publishers > 1 and self.bridge.supervisor.armed:
            self.bridge.disarm()
            self.log.error(f"command conflict: {publishers} publishers on torque_command; disarmed")

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if not request.data:
            self.bridge.disarm()
            response.success, response.message = True, "disarmed: 0 V"
        else:
            try:
                self.bridge.arm(time.monotonic(), self._command_publishers())
                response.success, response.message = True, "armed"
            except SafetyError as err:
                response.success, response.message = False, str(err)
        self.log.info(f"arm request {request.data}: {response.message}")
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            had = self.bridge.supervisor.fault
            self.bridge.reset()
            response.success = True
            response.message = ("fault cleared; arm to drive the motor again" if had
                                else "no fault was latched")
        except SafetyError as err:
            response.success, response.message = False, str(err)
        self.log.info(f"reset request: {response.message}")
        return response

    # --- the loop (its own thread) ----------------------------------------------------------------------
    def _loop(self) -> None:
        code = 0
        problems = apply_realtime(self._rt)
        if problems:
            self.log.warning(problems_message(problems))
        try:
            self.bridge.start()
            block = -1
            while not self._stop.is_set():
                frame = self.bridge.step()
                now = time.monotonic()
                # every publish_every board samples (by the board's sample index, so a late loop that
                # skipped samples publishes the next one and keeps the published period)
                k = round(frame.sample.t / self.p["h"]) // self.p["publish_every"]
                if k != block:
                    block = k
                    self._publish(frame)
                self._report_changes(frame)
                if self._run(now, frame):
                    break
        except Exception as err:  # noqa: BLE001 - whatever stops the loop, the output goes to 0 V and exit is 1
            self.log.error(f"bridge loop stopped: {err}; output 0 V")
            code = 1
        finally:
            self._close()
            try:
                final = self.bridge.final_frame(self._last)
                if final is not None:
                    self._publish(final)  # the last status says 0 V, disarmed
                self.phase = "done"
                self._say_notes()  # those the executor has not said (the loop has ended: nothing waits now)
                self.log.info("run summary " + json.dumps(summary_values(self.summary())))
            except Exception as err:  # noqa: BLE001 - at 0 V already; the node must still end, with exit 1
                self.log.error(f"bridge stop: {err!r} after 0 V; the node ends")
                code = 1
            finally:
                if not self.done.done():
                    self.done.set_result(code)

    def _run(self, now: float, frame: Frame) -> bool:
        """Advance the run's phase; True when the run is over."""
        p = self.p
        if self.phase == "graph":
            return False
        fresh = frame.command_age <= p["command_timeout"]
        if p["auto_arm"] and fresh and not frame.armed and not frame.fault:
            try:
                self.bridge.arm(now, self._command_count, explicit=False)
            except SafetyError:
                pass  # held by an operator's disarm or a fault, or a command conflict: it stays disarmed
        return p["duration"] > 0 and now - self._started >= p["duration"]

    def _publish(self, f: Frame) -> None:
        ns = time.time_ns()  # the system time (rcl's RCL_SYSTEM_TIME), without rclpy's Clock.now() (24 us)
        if self.phase != "graph":  # the control side's time (the trajectory's origin) starts with the run
            self._state_pub.publish(joint_state(ns, self._names, f.q, f.dq, f.tau))
        self._status_pub.publish(
            BridgeStatus(
                header=header(ns),
                armed=f.armed,
                fault=f.fault,
                voltage_command=f.voltage_command,
                voltage_applied=f.voltage_applied,
                saturated=f.saturated,
                watchdog_expired=f.watchdog_expired,
                command_age=f.command_age,
                encoder_counts=f.sample.encoder_counts,
                gauge_volts=f.sample.gauge_volts,
                missed_samples=f.missed_samples,
            )
        )

    def _report_changes(self, f: Frame) -> None:
        last = self._last
        self._last = f
        if last is None:
            return
        if f.fault and not last.fault:
            self._faults += 1
            self._note("error", f"fault: {f.fault}; 0 V until reset and re-armed")
        if f.watchdog_expired and not last.watchdog_expired:
            self._note("warning", f"no torque_command for {self.p['command_timeout']:g} s: 0 V, disarmed; "
                       "re-arm when commands resume")
        if f.armed != last.armed and not (f.fault or f.watchdog_expired):
            self._note("info", "armed" if f.armed else "disarmed: 0 V")

    def _note(self, level: str, text: str) -> None:
        """A log line from the loop thread, for the executor's thread to say (:meth:`_say_notes`)."""
        self._notes.append((level, text))
        self._say.trigger()

    def _say_notes(self) -> None:
        while True:
            try:
                level, text = self._notes.popleft()
            except IndexError:  # said (at the loop's end both threads may be saying them)
                return
            getattr(self.log, level)(text)

    def _close(self) -> None:
        try:
            self.bridge.close()
        except FlexlinkError as err:
            self.log.error(f"closing the board: {err}")

    def summary(self) -> dict:
        """Counters of the run; command_gap_ms_* are the intervals between torque commands (what
        command_timeout must tolerate)."""
        f = self._last
        gaps = self.bridge.gaps
        return dict(
            board=self.p["board"],
            samples_missed=self.bridge.missed,
            faults=self._faults,
            last_fault=f.fault if f else "",
            commands=self.bridge.commands,
            superseded_commands=superseded(self._cmd_sub),
            board_cuts=self.bridge.board_cuts,
            command_gap_ms_p50=gaps.quantile(0.5) * 1e3,
            command_gap_ms_p99=gaps.quantile(0.99) * 1e3,
            command_gap_ms_max=gaps.max * 1e3,
        )

    # --- shutdown -------------------------------------------------------------------------------------------
    def stop(self) -> None:
        """End the loop (0 V, board closed) and wait for it; called by run_node before it flushes."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)
        self._close()  # also when the thread did not end: the board is closed from here

    def destroy_node(self) -> None:
        self.stop()
        sys.setswitchinterval(self._switch)  # the loop has ended: the process's own again
        super().destroy_node()


def _check(changes: dict, merged: dict) -> None:
    if merged["mode"] != "realtime":
        raise ParameterError(
            "mode: the hardware bridge runs in real time only (lockstep is the simulated "
            "plant's); launch hardware graphs with --mode realtime"
        )
    if merged["auto_arm"] and merged["board"] != "virtual":
        raise ParameterError(
            "auto_arm: only with board:=virtual; on the rig arm with the "
            "hardware_bridge/arm service (flexlink bridge arm)"
        )
    if not merged["board_watchdog"] > merged["h"]:
        raise ParameterError(
            f"board_watchdog: must exceed h = {merged['h']:g} s, got {merged['board_watchdog']:g}"
        )
    Limits.of(merged)
    Conversions.of(merged)


def main(args: list[str] | None = None) -> None:
    sys.exit(run_node(BridgeNode, args))

"""The fault campaign (issue 10): inject each fault into the real graphs and commands, compare what happens
with what is documented, and write the results table of docs/reliability.md.

    python tests/faults/campaign.py [--quick] [--only TEXT] [--write docs/reliability.md]   (make faults)

Every case starts real processes (`flexlink launch`, `flexlink analyze`, ...) on its own ROS_DOMAIN_ID with
localhost discovery, injects the fault, and decides pass or fail from what it can observe: exit codes and
messages, the processes left on the domain, the recorded bag (every torque and voltage in it), the plant's
and the bridge's run summaries. The quick cases also run in `make test` (test_quick_cases.py). A fault is
injected at a point of the run (after the plant's "loop closed: time starts", then a fixed delay into the
move): those delays are the fault's schedule, not synchronisation; everything else waits on output or exit.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import shutil
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the shared helpers
from graphrun import Run, bridge_statuses  # noqa: E402
from reports import calibration_s, provenance, write_section  # noqa: E402

FLEXLINK = str(Path(sys.executable).with_name("flexlink"))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # this process's own nodes (hostile, storm)
ROOT = Path(__file__).resolve().parents[2]
RUN_TIMEOUT = 180.0  # s: a graph run that has not ended by then is killed and the case fails
# the plant's line when its first command arrives: the loop runs from here. (Its start-up line says "time
# starts when the graph is connected": waiting for "time starts" alone returned there, and in the
# one-process-per-node layout a fault 2 s later could land before the loop had closed.)
LOOP_CLOSED = "loop closed: time starts"
ORPHAN_GOAL_S = 1.0  # s: nodes end this soon after their launcher (issue 10)
TIMING_GOALS = True  # judge the timing goals (make faults); the quick cases in make test only wait
# a hostile publisher's rate [Hz]; make test's quick case floods at 2 kHz: at 10 kHz the flooding process
# itself took a core of this 2-core machine, the starved controller answered 123 of 4449 samples and the
# arm left the model's range (the plant's exit 1), which is a machine too small for the flood, not garbage
# reaching the plant
HOSTILE_RATE = 10_000.0
# the hostile cases' realtime run [s] (the flood from 1 s after time starts, for 3 s); make test's quick case
# runs 6 s at 1 kHz: on 2026-12-18's slower VM the 10 s run at 2 kHz failed 2 of 5 times the same way (the
# recorded loop hit 0.21 of its deadlines, the controller answered 1277 of 7384 samples and the arm left the
# model's range at 8.7 s, 4.7 s after the flood), every applied torque finite and bounded all the while
HOSTILE_RUN_S = 10.0


@dataclass
class Outcome:
    observed: str
    passed: bool
    figures: dict = field(default_factory=dict)
    log: str = ""  # the end of the graph's output, printed when the case fails
    # False: the run without the fault, just before, did not hold the loop either (realtime: the machine
    # did not give the graph the CPU it needs at that hour), so the case cannot tell a recovery failure from
    # that; never counted as a pass
    judged: bool = True

    @property
    def verdict(self) -> str:
        return "pass" if self.passed else "fail" if self.judged else "not judged"


@dataclass
class Case:
    group: str
    fault: str
    expected: str
    run: Callable[[], Outcome]
    quick: bool = False
    injected: int = 1  # faults or bad inputs this case injects (for the totals)


CASES: list[Case] = []


def case(group: str, fault: str, expected: str, quick: bool = False, injected: int = 1):
    def register(fn: Callable[[], Outcome]) -> Callable[[], Outcome]:
        CASES.append(Case(group, fault, expected, fn, quick, injected))
        return fn

    return register


# --- environment ----------------------------------------------------------------------------------------
@contextmanager
def domain() -> Iterator[dict[str, str]]:
    """An environment on a ROS_DOMAIN_ID of its own (domain_coordinator), localhost discovery."""
    from domain_coordinator import domain_id

    with domain_id() as did:
        env = {**os.environ, "ROS_DOMAIN_ID": str(did), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        try:
            yield env
        except OSError as exc:  # domain_id() takes an OSError for a busy domain and would try the next one
            raise RuntimeError(f"{type(exc).__name__}: {exc}") from exc


def on_domain(did: str) -> list[int]:
    """Live processes whose environment carries ROS_DOMAIN_ID=did, this one excepted."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if f"ROS_DOMAIN_ID={did}".encode() in environ and state != "Z":
            pids.append(int(entry.name))
    return pids


def wait_gone(did: str, timeout: float) -> tuple[list[int], float]:
    """(processes still on the domain, seconds waited)."""
    start = time.monotonic()
    while (left := on_domain(did)) and time.monotonic() - start < timeout:
        time.sleep(0.01)  # polling /proc
    return left, time.monotonic() - start


def kill_domain(did: str) -> None:
    """SIGKILL what is left on the domain, and disarm the newest run's deadline. What is left is first
    asked for its threads' stacks (SIGUSR1, flexlink.proc), which a hung run's output then shows."""
    if Graph.last is not None:
        Graph.last.killer.cancel()
    left = on_domain(did)
    for sig in (signal.SIGUSR1, signal.SIGKILL) if left else ():
        for pid in left:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        if sig == signal.SIGUSR1:
            time.sleep(1.0)  # the dumps written (a process without the handler ends on SIGUSR1)


def offline_env() -> dict[str, str]:
    """The environment of a command that talks to no graph: no ROS_DOMAIN_ID of any case."""
    return {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}


def flexlink(
    *args: str, env: dict[str, str] | None = None, timeout: float = 120.0
) -> subprocess.CompletedProcess:
    return subprocess.run(
        [FLEXLINK, *args],
        env=offline_env() if env is None else env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@contextmanager
def recorded(graph: str, *args: str) -> Iterator[tuple[dict[str, str], Graph, Path]]:
    """(env, run, bag): `flexlink launch graph *args --record bag` on a domain of its own; on leaving,
    whatever is left on the domain is killed, then the bag's directory removed."""
    with domain() as env, tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        g = Graph(env, graph, *args, "--record", str(bag))
        try:
            yield env, g, bag
        finally:
            kill_domain(env["ROS_DOMAIN_ID"])
            if KEEP_BAGS is not None:
                _keep(bag, g)


KEEP_BAGS: Path | None = None  # --keep-bags: where each recorded run's bag and output are kept


def _keep(bag: Path, g: Graph) -> None:
    """Copy a run's bag and the launch's output to KEEP_BAGS/NNN (numbered in the campaign's order)."""
    kept = KEEP_BAGS / f"{len(list(KEEP_BAGS.iterdir())):03d}"  # type: ignore[union-attr]
    kept.mkdir(parents=True)
    if bag.exists():
        shutil.copytree(bag, kept / "bag")
    (kept / "output.txt").write_text(" ".join(g.argv) + "\n" + g.output)


class Graph:
    """A `flexlink launch` run (graphrun.Run) whose output is read until a line, then to its end, with a
    deadline after which the whole domain is killed."""

    last: Graph | None = None  # the newest run, whose output a failed case prints

    def __init__(self, env: dict[str, str], *args: str) -> None:
        Graph.last = self
        self.env, self.argv = env, args
        self.run = Run(*args, env=env)
        self.killer = threading.Timer(RUN_TIMEOUT, lambda: kill_domain(env["ROS_DOMAIN_ID"]))
        self.killer.daemon = True
        self.killer.start()

    def until(self, text: str) -> bool:
        assert self.run.popen.stdout is not None
        for line in self.run.popen.stdout:
            self.run.lines.append(line)
            if text in line:
                return True
        return False

    def finish(self) -> int:
        try:
            return self.run.wait("never", timeout=RUN_TIMEOUT)
        finally:
            self.killer.cancel()

    @property
    def output(self) -> str:
        return "".join(self.run.lines)

    def pid(self, name: str) -> int:
        """The pid of the process running node ``name`` (or the container holding it)."""
        for proc, pid in self.run.children().items():
            if name in proc.split("+") or proc == name:
                return pid
        raise LookupError(f"no process runs {name!r}: {self.run.children()}")


def torques(bag: Path) -> list[float]:
    """Every torque_command in a bag (std_msgs/Float64: 4 bytes of CDR header, then the double)."""
    from flexlink.bag import read_mcap

    files = sorted(bag.glob("*.mcap"))
    return [
        struct.unpack_from("<d", data, 4)[0]
        for topic, _, _, data in read_mcap(files[0])
        if topic.endswith("torque_command")
    ]


def bag_readable(bag: Path) -> tuple[bool, str]:
    done = flexlink("bag", "info", str(bag))
    return done.returncode == 0 and "Traceback" not in done.stderr, (done.stdout + done.stderr).strip()


def finite_bounded(values: list[float], limit: float) -> bool:
    return all(math.isfinite(v) and abs(v) <= limit for v in values)


# --- processes: kill and stop ---------------------------------------------------------------------------
SIM_NODES = ("plant", "eso", "controller", "trajectory")


def _kill_case(mode: str, layout: str, target: str) -> Outcome:
    with recorded("sim_robust_adrc", "--mode", mode, "--layout", layout, "--duration", "60") as (env, g, bag):
        g.until(LOOP_CLOSED)
        time.sleep(2.0)  # the fault's schedule: into the move
        os.kill(g.pid("plant" if target == "sim" else target), signal.SIGKILL)  # sim: the container
        start = time.monotonic()
        code = g.finish()
        stopped = time.monotonic() - start
        left, _ = wait_gone(env["ROS_DOMAIN_ID"], 10.0)
        readable, _ = bag_readable(bag)
        named = f"'{target}'" in g.output and "died" in g.output
        ok = code == 1 and named and not left and readable
        return Outcome(
            f"exit {code}, the launcher named it: {named}, graph stopped {stopped:.2f} s after the "
            f"kill, {len(left)} left, bag readable: {readable}",
            ok,
            {"stop_s": round(stopped, 3), "orphans": len(left)},
        )


for _mode in ("lockstep", "realtime"):
    case(
        "processes",
        f"sim {_mode}, one container: the `sim` container SIGKILLed",
        "graph stops (exit 1) naming the container; no process left; bag closed and readable",
    )(lambda m=_mode: _kill_case(m, "graph", "sim"))
    for _node in SIM_NODES:
        case(
            "processes",
            f"sim {_mode}, one process per node: {_node} SIGKILLed",
            "graph stops (exit 1) naming the node; no process left; bag closed and readable",
        )(lambda m=_mode, n=_node: _kill_case(m, "processes", n))


# s: the run of a stop case. A 5 s stop in realtime lets the arm coast open loop (0.26 m of tip deflection
# in one bag) and the link then rings down with the loop's slowest pole: |z| = 0.99982 at Mc 0.3 by
# `flexlink stability` (mode 1, damping 0.025 at 1.1 Hz), a 5.7 s time constant (5.9 s measured in that
# bag). After a 5 s eso stop, one process per node, the final 5 s q_r RMSE was 3.9 mrad at 48 s, 0.49 at 60
# and 0.037 at 75 (with the ESO's settling gate, eso_node SETTLE: 0.21, 0.026 and 0.0021); after a 500 ms
# stop 0.047 mrad at 24 s.
STOP_RUN_S = {0.05: 24, 0.5: 24, 5.0: 75}
TRACKING_GOAL = 1e-3  # rad: q_r RMSE over the final 5 s after a fault (issue 14)
# rad: the hub's travel while the reference is stale: the controller's stop covers dq T / 2 (rejoin_time T
# = 1 s; 0.15 rad at the move's peak 0.29 rad/s) after stale_timeout; coasting, it travelled 0.9-2.2 rad
HOLD_TRAVEL = 0.5


def _longest_run(mask):
    """The samples of the longest stretch where ``mask`` (a boolean array) holds: the stop, in a run whose
    references are missing also one by one (a loop that misses deadlines)."""
    import numpy as np

    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    starts, ends = edges[::2], edges[1::2]
    k = int(np.argmax(ends - starts)) if len(starts) else 0
    out = np.zeros(len(mask), dtype=bool)
    if len(starts):
        out[starts[k]:ends[k]] = True
    return out


def _stop_case(mode: str, layout: str, target: str, seconds: float) -> Outcome:
    """Judged by the hub's tracking over the final 5 s (q_r RMSE <= TRACKING_GOAL), next to the same run
    without the fault. Lockstep: time stops with the process, so the run is the quiet one (within 2x of it).
    Realtime: the fault is physical (the arm coasted open loop) and its tail rings down at the loop's own
    rate, while the quiet run's error decays to nothing (0.023 mrad at 24 s, 0.0003 at 48 s, one process per
    node): a ratio to it would measure the run's length, so the limit is absolute, and it is a tracking
    error, not a deadline rate: it does not depend on the machine's hour."""
    run_s = STOP_RUN_S[seconds] if mode == "realtime" else 24  # lockstep: time stops with the process
    graph = ("sim_robust_adrc", "--mode", mode, "--layout", layout, "--duration", str(run_s))
    if mode == "realtime" and layout == "processes":
        graph += ("--params-file", str(processes_rate()))
    # realtime: a quiet run of its own, just before (a pair), for the hour's speed swings within a campaign;
    # lockstep runs are the same at any hour
    paired = quiet_run(graph) if mode == "realtime" else None
    quiet = paired.rmse if paired is not None else quiet_rmse(graph)
    with recorded(*graph) as (env, g, bag):
        g.until(LOOP_CLOSED)
        time.sleep(2.0)
        pid = g.pid("plant" if target == "sim" else target)  # sim: the container
        os.kill(pid, signal.SIGSTOP)
        time.sleep(seconds)  # the fault: stopped this long
        os.kill(pid, signal.SIGCONT)
        code = g.finish()
        summary = g.run.summary("plant")
        tau = torques(bag)
        from flexlink.analysis.load import load_run

        m = load_run(bag)
        import numpy as np

        # the reference of a skipped sample is missing (NaN): the error over the samples that have one
        err = np.abs(m.q[:, 0] - m.reference["position"])
        after = float(np.nanmax(err[(m.t > 2.0) & (m.t < 12.0)]))
        end = final_rmse(bag)
        timeouts = summary.get("command_timeouts", 0)
        ok = code == 0 and finite_bounded(tau, 10.0) and end <= TRACKING_GOAL
        if mode == "lockstep":
            ok = ok and end <= 2.0 * quiet
        held = ""
        if mode == "realtime" and target == "trajectory":  # the hub stopped and held, not left to coast
            stop = _longest_run(~m.reference.present)
            travel = float(np.ptp(m.q[stop, 0])) if stop.any() else math.nan  # no gap: the fault missed
            ok = ok and travel <= HOLD_TRAVEL
            held = f"; the hub moved {travel:.3f} rad while the reference was missing"
        observed = (
            f"exit {code}; deadline misses {summary.get('deadline_misses', 0)}, command timeouts {timeouts}"
            f"{held}; "
            f"largest q_r error {after * 1e3:.3g} mrad in the 10 s after the stop; q_r RMSE over the final "
            f"5 s of {run_s} {end * 1e3:.3g} mrad")
        figures = {"deadline_misses": summary.get("deadline_misses", 0), "command_timeouts": timeouts,
                   "error_after_rad": after, "end_rmse_rad": end, "quiet_rmse_rad": quiet}
        if paired is None:
            return Outcome(f"{observed} (without the fault {quiet * 1e3:.3g})", ok, figures)
        figures.update(quiet_cpu_ms_per_s=paired.cpu_ms_per_s, quiet_deadline_hit=paired.deadline_hit)
        return Outcome(f"{observed}; without the fault, just before: {paired.said()}", ok, figures,
                       judged=ok or paired.holds)


#: The control period of a process per node in realtime stop cases [s]: 250 Hz. At 1 kHz that layout
#: holds its loop only on a quiet machine (lockstep 0.7-0.94x real time, 2 cores): its quiet runs missed
#: most deadlines and the cases could not be judged. What they judge, the recovery of each node's stop,
#: is the same at any rate the layout holds; the default set is certified at 4 ms (delay margin 2 samples).
PROCESSES_H = 0.004
_RATE: dict[str, Path] = {}


def processes_rate() -> Path:
    """A params file (written once per campaign) running the sim graph's plant and ESO at PROCESSES_H."""
    if "file" not in _RATE:
        path = Path(tempfile.mkdtemp(prefix="faults_rate_")) / "rate.yaml"
        path.write_text(f"plant:\n  ros__parameters: {{h: {PROCESSES_H}}}\n"
                        f"eso:\n  ros__parameters: {{h: {PROCESSES_H}}}\n")
        _RATE["file"] = path
    return _RATE["file"]


_STOP_EXPECTED = {
    ("realtime", "plant"): "no samples while stopped; on SIGCONT the plant integrates the stopped time with "
    "the motor brake (its command timed out); tracking recovers; run completes (exit 0)",
    ("realtime", "controller"): "after command_timeout (50 ms) the plant brakes the hub (0 V) instead of "
    "holding the last torque; tracking recovers after SIGCONT; run completes (exit 0)",
    ("realtime", "eso"): "the controller's estimate goes stale: zero torque commanded (stale_timeout); "
    "tracking recovers after SIGCONT; run completes (exit 0)",
    ("realtime", "trajectory"): "the controller's reference goes stale: the hub stopped and held (not left "
    "to coast); the reference rejoined after SIGCONT; run completes (exit 0)",
    ("realtime", "sim"): "the whole loop stopped; on SIGCONT the plant integrates the stopped time with the "
    "motor brake; tracking recovers; run completes (exit 0)",
}
for _mode in ("realtime", "lockstep"):
    for _layout, _targets in (("graph", ("sim",)), ("processes", SIM_NODES)):
        for _target in _targets:
            _what = "the `sim` container" if _target == "sim" else _target
            _expect = _STOP_EXPECTED.get(
                (_mode, _target), "time stops with the stopped process and resumes; run completes (exit 0)")
            _expect += f"; q_r RMSE over the final 5 s <= {TRACKING_GOAL * 1e3:g} mrad" + (
                " and within 2x of the run without the fault" if _mode == "lockstep" else "")
            _rate = f" ({1 / PROCESSES_H:g} Hz)" if (_mode, _layout) == ("realtime", "processes") else ""
            for _t in (0.05, 0.5, 5.0):
                case("processes", f"sim {_mode}, {_layout}{_rate}: {_what} SIGSTOPped {_t * 1e3:g} ms",
                     _expect)(
                    lambda m=_mode, la=_layout, n=_target, t=_t: _stop_case(m, la, n, t)
                )


def _rig_case(signame: str, seconds: float) -> Outcome:
    """The virtual rig, a process per node, the controller SIGKILLed or SIGSTOPped: the bridge's command
    timeout (in the shipped container the bridge would share the controller's fate: _rig_container_kill)."""
    with recorded("virtual_robust_adrc", "--layout", "processes",
                  "--duration", "12" if signame == "SIGSTOP" else "60") as (env, g, bag):
        g.until("armed")
        time.sleep(4.0)  # into the move (t0 = 3 s)
        pid = g.pid("controller")
        faulted_at = time.time_ns()  # the statuses' stamps are system time
        if signame == "SIGKILL":
            os.kill(pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(seconds)
            os.kill(pid, signal.SIGCONT)
        code = g.finish()
        st = bridge_statuses(bag)
        stamp = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in st]
        at = next((i for i in range(len(st)) if stamp[i] >= faulted_at), None)
        if at is None:
            return Outcome(f"exit {code}; no bridge status after the fault", False)
        # disarmed at the fault (a command timeout of this layout before it, auto_arm not yet re-armed): at
        # 0 V already, and it must stay there; else the first disarm after the fault
        trip = at if not st[at].armed else next(
            (i for i in range(at + 1, len(st)) if st[i - 1].armed and not st[i].armed), None)
        if trip is None:
            return Outcome(f"exit {code}; the bridge never disarmed after the fault", False)
        age_ms = st[trip].command_age * 1e3 if trip > at else 0.0
        rearm = next((i for i in range(trip, len(st)) if st[i].armed), len(st))
        latched = all(m.voltage_applied == 0.0 for m in st[trip:rearm])
        volts = [m.voltage_applied for m in st]
        ok = age_ms <= 12.0 and latched and finite_bounded(volts, 6.0)
        ok = ok and (code == 1 if signame == "SIGKILL" else code == 0)
        fault = next((m.fault for m in st[trip:rearm] if m.fault), "")
        again = "re-armed by auto_arm" if rearm < len(st) else f"the end, latched: {fault or 'not re-armed'}"
        ok = ok and (rearm < len(st) or bool(fault) or signame == "SIGKILL")
        zero = f"0 V at command age {age_ms:.1f} ms" if trip > at else "0 V already at the fault (disarmed)"
        return Outcome(
            f"exit {code}; {zero}, held until {again} "
            f"({(rearm - trip) * 1e-3:.2f} s), voltages finite and within 6 V",
            ok,
            {"zero_volts_at_ms": round(age_ms, 2)},
        )


case(
    "processes",
    "virtual rig, a process per node: the controller SIGKILLed mid-move",
    "0 V within command_timeout (10 ms) + 2 samples, latched; graph stops (exit 1)",
)(lambda: _rig_case("SIGKILL", 0.0))
for _t in (0.05, 0.5, 5.0):
    case(
        "processes",
        f"virtual rig, a process per node: the controller SIGSTOPped {_t * 1e3:g} ms",
        "0 V within command_timeout + 2 samples, latched until re-armed (auto_arm, virtual board only); "
        "run completes",
    )(lambda t=_t: _rig_case("SIGSTOP", t))


READER_STOPS, READER_STOP_S = 20, 0.3


@case(
    "processes",
    f"virtual rig: a `topic echo` of the bridge's status stopped {READER_STOPS} times for "
    f"{READER_STOP_S:g} s (Ctrl-Z, a debugger)",
    "the bridge never waits for a reader: no gap in its recorded statuses beyond 10 board periods, no fault "
    "latched, run completes (exit 0)",
    injected=READER_STOPS,
)
def _stopped_reader() -> Outcome:
    """A reader process stopped while it holds the mutex of its shared-memory port stalls a Fast DDS writer
    until it resumes (Fast DDS 2.14 SharedMemGlobal::Port::try_push): the bridge's writes must not wait for
    it, so its process uses DDS over UDP only (flexlink.ros.transport). Before that: 308 ms without a write
    and a latched watchdog fault in one of two runs."""
    import numpy as np

    with recorded("virtual_robust_adrc", "--duration", "20") as (env, g, bag):
        g.until("armed")
        echo = subprocess.Popen([FLEXLINK, "topic", "echo", "/hardware_bridge/status"], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            assert echo.stdout is not None
            echo.stdout.readline()  # matched and receiving
            drain = threading.Thread(target=echo.stdout.read, daemon=True)  # a stopped reader's pipe
            drain.start()
            first = time.time_ns()  # the statuses' stamps are system time
            for _ in range(READER_STOPS):
                echo.send_signal(signal.SIGSTOP)
                time.sleep(READER_STOP_S)
                echo.send_signal(signal.SIGCONT)
                time.sleep(0.2)
            last = time.time_ns()
        finally:
            echo.kill()
            echo.wait()
        code = g.finish()
        st = bridge_statuses(bag)
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in st])
    during = stamps[(stamps >= first) & (stamps <= last)] * 1e-9  # the run's end has a gap of its own
    gap = float(np.max(np.diff(during))) if len(during) > 1 else math.inf
    faults = sorted({m.fault for m in st if m.fault})
    # when the first fault came, against the reader's stops (a fault outside them is not the reader's)
    first_fault = next((s for s, m in zip(stamps, st, strict=True) if m.fault), None)
    when = "" if first_fault is None else (
        f" (the first {(first_fault - first) * 1e-9:+.3f} s from the first stop, which ended "
        f"{(last - first) * 1e-9:.3f} s after it)")
    return Outcome(
        f"exit {code}; {len(during)} statuses while the reader was stopped and resumed, the longest gap "
        f"{gap * 1e3:.1f} ms; faults: {'; '.join(faults) or 'none'}{when}",
        code == 0 and gap <= 0.010 and not faults,
        {"longest_gap_s": gap},
    )


@case(
    "processes",
    "virtual rig: the rig container (bridge and control) SIGKILLed mid-move",
    "the board puts 0 V within 12 ms (board time) of the last write (the last command's hold, or its "
    "watchdog); the board process ends; graph stops (exit 1)",
)
def _rig_container_kill() -> Outcome:
    from flexlink.hw.board_process import ZERO_VOLTS_LINE

    with recorded("virtual_robust_adrc", "--duration", "60") as (env, g, bag):
        g.until("armed")
        time.sleep(4.0)  # into the move (t0 = 3 s)
        os.kill(g.pid("hardware_bridge"), signal.SIGKILL)
        code = g.finish()
        left, _ = wait_gone(env["ROS_DOMAIN_ID"], RUN_TIMEOUT)
        found = ZERO_VOLTS_LINE.search("".join(g.run.lines))
        volts = [m.voltage_applied for m in bridge_statuses(bag)]
        ok = found is not None and float(found.group(2)) <= 12.0 and code == 1 and not left
        ok = ok and finite_bounded(volts, 6.0)
        zero = (f"{found.group(1)} put 0 V {found.group(2)} ms after the last write" if found
                else "no 0 V line from the board")
        return Outcome(f"exit {code}; board: {zero}; {len(left)} processes left; recorded voltages finite "
                       f"and within 6 V", ok,
                       {"board_zero_volts_ms": float(found.group(2)) if found else None})


def _launcher_kill(graph: str, marker: str) -> Outcome:
    with recorded(graph, "--mode", "realtime") as (env, g, bag):
        g.until(marker)
        time.sleep(2.0)
        os.kill(g.run.popen.pid, signal.SIGKILL)
        left, waited = wait_gone(env["ROS_DOMAIN_ID"], RUN_TIMEOUT)
        info = flexlink("bag", "info", str(bag))
        recovered = bag.parent / "recovered"
        rec = flexlink("bag", "info", str(bag), "--recover", str(recovered))
        readable, _ = bag_readable(recovered)
        limit = ORPHAN_GOAL_S if TIMING_GOALS else RUN_TIMEOUT  # a test must not fail on a slow machine
        ok = not left and waited <= limit and readable and "Traceback" not in info.stderr + rec.stderr
        return Outcome(
            f"every node gone {waited:.2f} s after the launcher; unclosed bag: `bag info` exit "
            f"{info.returncode}, `--recover` exit {rec.returncode}, recovered bag readable: {readable}",
            ok,
            {"nodes_gone_s": round(waited, 3), "orphans": len(left)},
        )


case(
    "processes",
    "sim realtime: the launcher (and its recorder) SIGKILLed",
    "every node ends within 1 s (parent-death signal); the unclosed bag is recovered by `bag info --recover`",
    quick=True,
)(lambda: _launcher_kill("sim_robust_adrc", LOOP_CLOSED))
case(
    "processes",
    "virtual rig: the launcher SIGKILLed",
    "the bridge and the control container end within 1 s (the bridge puts 0 V in its stop())",
)(lambda: _launcher_kill("virtual_robust_adrc", "armed"))


@case(
    "processes",
    "sim realtime: the recorder stalled 5 s (the launcher SIGSTOPped)",
    "the control loop does not notice (its nodes do not wait for the recorder); the bag closes normally",
)
def _recorder_stall() -> Outcome:
    with recorded("sim_robust_adrc", "--mode", "realtime", "--duration", "15") as (env, g, bag):
        g.until(LOOP_CLOSED)
        time.sleep(2.0)
        os.kill(g.run.popen.pid, signal.SIGSTOP)
        time.sleep(5.0)
        os.kill(g.run.popen.pid, signal.SIGCONT)
        code = g.finish()
        summary = g.run.summary("plant")
        readable, text = bag_readable(bag)
        hit = 1.0 - summary["deadline_misses"] / summary["steps"]
        lost = [line for line in g.output.splitlines() if "missing" in line and "total" in line]
        ok = code == 0 and readable
        return Outcome(
            f"exit {code}; deadline hit rate {hit:.3f}; bag readable: {readable}; "
            f"{lost[0].strip() if lost else 'no loss line'}",
            ok,
            {"hit_rate": round(hit, 4)},
        )


# --- hostile messages -----------------------------------------------------------------------------------
@contextmanager
def foreign_node(env: dict[str, str], name: str) -> Iterator:
    """A node of this process on the case's domain, in a context of its own, shut down on leaving."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    context = Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = Node(name, context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        context.try_shutdown()


def matched(pub, timeout: float = 30.0) -> None:
    """Until the foreign publisher ``pub`` has a subscriber matched: messages sent before discovery reach
    nobody (the stamped floods of 2 s once all did, and their cases judged a run nothing had reached)."""
    end = time.monotonic() + timeout
    while pub.get_subscription_count() == 0:
        if time.monotonic() > end:
            raise RuntimeError(f"no subscriber of {pub.topic_name} matched in {timeout:g} s")
        time.sleep(0.01)  # discovery has no callback in rclpy: polled


def _hostile(env: dict[str, str], topic: str, msgs: list, seconds: float, rate: float) -> int:
    """Publish ``msgs`` in turn on ``topic`` at ``rate`` Hz for ``seconds`` s from a foreign node."""
    from flexlink.ros.qos import CONTROL_QOS

    with foreign_node(env, "hostile") as node:
        pub = node.create_publisher(type(msgs[0]), topic, CONTROL_QOS)
        matched(pub)
        return _paced(lambda k: pub.publish(msgs[k % len(msgs)]), seconds, rate)


def _paced(send: Callable[[int], None], seconds: float, rate: float) -> int:
    """Call ``send(k)`` at ``rate`` Hz for ``seconds`` s; the number of calls."""
    sent, period = 0, 1.0 / rate
    end = time.monotonic() + seconds
    next_t = time.monotonic()
    while time.monotonic() < end:
        send(sent)
        sent += 1
        next_t += period
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)  # pacing the publisher
    return sent


def _joint_states_garbage() -> list:
    from sensor_msgs.msg import JointState

    from flexlink.ros.convert import joint_names

    names = joint_names(2)
    now = time.time_ns()

    def js(q, dq, effort, ns=now, n=names):
        m = JointState(name=list(n), position=list(q), velocity=list(dq), effort=list(effort))
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 10**9)
        return m

    nan, inf = math.nan, math.inf
    return [
        js([nan, 0, 0], [0, 0, 0], [0, 0, 0]),
        js([0, 0, 0], [inf, 0, 0], [0, 0, 0]),
        js([1e308, 0, 0], [0, 0, 0], [1e308, 0, 0]),
        js([0, 0], [0, 0, 0], [0, 0, 0]),
        js([0, 0, 0], [0, 0, 0], [0, 0, 0], n=["a", "b", "c"]),
        js([0, 0, 0], [0] * 3, [0] * 3, ns=1),
        js([0, 0, 0], [0] * 3, [0] * 3, ns=now + 10**15),
        js([0, 0, 0], [0] * 3, [nan, 0, 0]),
    ]


def _float_garbage() -> list:
    from std_msgs.msg import Float64

    return [Float64(data=v) for v in (math.nan, math.inf, -math.inf, 1e308, 1e9, -1e9)]


def _reference_garbage() -> list:
    from flexlink_msgs.msg import Reference

    out = []
    for p, v, a in ((math.nan, 0, 0), (0, math.inf, 0), (1e308, 0, 0), (0, 0, -math.inf)):
        m = Reference(position=p, velocity=v, acceleration=a)
        m.header.stamp.sec = int(time.time())
        out.append(m)
    return out


def _estimate_garbage() -> list:
    from flexlink_msgs.msg import EsoEstimate

    out = []
    for x1, x2, f in ((math.nan, 0, 0), (0, math.inf, 0), (0, 0, 1e308)):
        m = EsoEstimate(x1_hat=x1, x2_hat=x2, f_hat=f, omega0=250.0, b0=46.9)
        m.header.stamp.sec = int(time.time())
        out.append(m)
    return out


HOSTILE = {
    "joint_states": (
        _joint_states_garbage,
        "NaN, inf, 1e308, wrong lengths, wrong names, stamps at 1 ns and +11 days, NaN effort",
    ),
    "torque_command": (_float_garbage, "NaN, +-inf, 1e308, +-1e9 N m: a second publisher"),
    "reference": (_reference_garbage, "NaN, inf, 1e308, -inf"),
    "eso/estimate": (_estimate_garbage, "NaN, inf, 1e308"),
}


def _hostile_case(topic: str) -> Outcome:
    make, _ = HOSTILE[topic]
    with recorded("sim_robust_adrc", "--mode", "realtime", "--duration", str(HOSTILE_RUN_S)) as (env, g, bag):
        g.until(LOOP_CLOSED)
        time.sleep(1.0)
        sent = _hostile(env, topic, make(), seconds=3.0, rate=HOSTILE_RATE)
        code = g.finish()
        summary = g.run.summary("plant")
        from flexlink.analysis.load import load_run

        # the evidence: the torque the plant applied over each period (joint_states effort: tau_prev; tau
        # ends in NaN when the last sample's controller/status is missing), or, when joint_states itself is
        # attacked (the bag then mixes the plant's states with the garbage), every command the controller sent
        commands = torques(bag)
        ours = [t for t in commands if math.isfinite(t) and abs(t) <= 10.0]
        applied = commands if topic == "joint_states" else list(load_run(bag).tau_prev)
        effort_ok = finite_bounded(applied, 10.0)
        reacted = [
            line.split("]: ", 1)[-1][:90]
            for line in g.output.splitlines()
            if "rejected" in line or "ignored" in line or "refused" in line
        ][:1]
        ok = code == 0 and effort_ok and len(ours) > 0
        return Outcome(
            f"{sent} sent ({sent / 3.0:.0f}/s); exit {code}; every applied torque finite and within "
            f"10 N m: {effort_ok}; plant rejected {summary.get('rejected_torques', 0)}, superseded "
            f"{summary.get('superseded_commands', 0)}, unexpected {summary.get('unexpected_commands', 0)}; "
            f"{reacted[0] if reacted else 'no warning'}",
            ok,
            {"sent": sent, "rejected_torques": summary.get("rejected_torques", 0),
             "superseded_commands": summary.get("superseded_commands", 0)},
        )


for _topic, (_, _what) in HOSTILE.items():
    case(
        "messages",
        f"sim realtime: a foreign publisher flooding {_topic}: {_what}",
        "refused and counted, throttled warning; no NaN or out-of-range torque reaches the plant; "
        "nothing crashes (exit 0)",
        quick=_topic == "torque_command",
        injected=len(HOSTILE[_topic][0]()),
    )(lambda t=_topic: _hostile_case(t))


@case(
    "messages",
    "virtual rig: a foreign publisher flooding torque_command: NaN, +-inf, 1e308, +-1e9",
    "refused by the bridge; the applied voltage stays finite and within voltage_limit (6 V)",
    injected=6,
)
def _rig_hostile() -> Outcome:
    with recorded("virtual_robust_adrc", "--duration", "10") as (env, g, bag):
        g.until("armed")
        time.sleep(1.0)
        sent = _hostile(env, "torque_command", _float_garbage(), seconds=3.0, rate=HOSTILE_RATE)
        code = g.finish()
        volts = [m.voltage_applied for m in bridge_statuses(bag)]
        ok = code == 0 and finite_bounded(volts, 6.0)
        return Outcome(
            f"{sent} sent; exit {code}; max |V| {max(abs(v) for v in volts):.2f} V, all finite: "
            f"{all(math.isfinite(v) for v in volts)}",
            ok,
            {"sent": sent},
        )


FLOOD_RATE = 1000.0  # Hz: the flood whose cost is judged (issue 14's goal: one foreign publisher at 1 kHz)
FLOOD_COST = 0.005  # of the deadlines: the median over FLOOD_PAIRS of the cost against the pair's quiet run
# one pair per topic judged one 10 s run against another: a single hiccup of the machine (60 ms of misses
# in either run) decided the verdict (campaign of 34c13b6: torque_command 0.0104, 0.0000-0.0007 elsewhere)
FLOOD_PAIRS = 3


def _hit_rate(flood: str | None) -> float:
    """Deadline hit rate of a recorded realtime run (HOSTILE_RUN_S), flooded on ``flood`` with its garbage
    at FLOOD_RATE from time start to 1 s before the end (None: nobody else publishes)."""
    with recorded("sim_robust_adrc", "--mode", "realtime", "--duration", str(HOSTILE_RUN_S)) as (env, g, _):
        g.until(LOOP_CLOSED)
        if flood is not None:
            _hostile(env, flood, HOSTILE[flood][0](), seconds=HOSTILE_RUN_S - 1.0, rate=FLOOD_RATE)
        if g.finish() != 0:
            raise RuntimeError(f"the {flood or 'quiet'} run failed:\n{g.output[-2000:]}")
        s = g.run.summary("plant")
        return 1.0 - s["deadline_misses"] / s["steps"]


@case(
    "messages",
    f"sim realtime: the cost of a flood: each input flooded with its garbage at {FLOOD_RATE:g} Hz for the "
    f"whole run, {FLOOD_PAIRS} runs each, each paired with a quiet one",
    f"the loop loses <= {FLOOD_COST:g} of its deadlines against the quiet run of its pair (median of the "
    "pairs)",
    injected=len(HOSTILE) * FLOOD_PAIRS,
)
def _flood_cost() -> Outcome:
    costs, rates = {}, {}
    for topic in HOSTILE:
        pairs = [(_hit_rate(None), _hit_rate(topic)) for _ in range(FLOOD_PAIRS)]  # alternated: a pair
        costs[topic] = statistics.median(quiet - flooded for quiet, flooded in pairs)  # shares the hour
        rates[topic] = pairs
    worst = max(costs.values())
    return Outcome(
        "; ".join(f"{t}: median cost {costs[t]:+.4f} (hit flooded vs quiet: "
                  + ", ".join(f"{f:.4f} vs {q:.4f}" for q, f in rates[t]) + ")" for t in HOSTILE),
        worst <= FLOOD_COST,
        {"cost": costs, "hit_rates": rates},
    )


# --- hostile stamps ---------------------------------------------------------------------------------------
STAMPS_RUN_S = 12.0  # the move ends at 5 s; tracking is judged over the final 5 s (settled at the target)
STAMPS_FLOOD_S = 2.0
# the stamps of the foreign samples, from the wall clock (realtime samples are stamped with it): an hour
# ahead and behind, half a second ahead and behind, 5 ms behind the newest (reordered). A foreign sample
# stamped where the plant's next one will be cannot be told from it by its stamp: rclpy 7's message info
# carries no publisher identity (docs/nodes.md, "Time lines")
STAMP_OFFSETS_NS = (3600 * 10**9, -3600 * 10**9, 500_000_000, -500_000_000, -5_000_000)
STAMPS_RUN = ("sim_robust_adrc", "--mode", "realtime", "--duration", str(STAMPS_RUN_S))
_QUIET: dict[str, float] = {}


def final_rmse(bag: Path, seconds: float = 5.0) -> float:
    """q_r RMSE [rad] against the recorded reference over the last ``seconds`` of a recorded run."""
    import numpy as np

    from flexlink.analysis.load import load_run

    run = load_run(bag)
    late = (run.t >= run.t[-1] - seconds) & run.reference.present
    error = run.q[late, 0] - run.reference["position"][late]
    return float(np.sqrt(np.mean(error**2)))


def quiet_rmse(run: tuple[str, ...] = STAMPS_RUN) -> float:
    """The final q_r RMSE of the same run with nobody else publishing, once per campaign and graph."""
    key = " ".join(run)
    if key not in _QUIET:
        quiet = quiet_run(run)
        if quiet.code != 0:
            raise RuntimeError(f"the quiet run failed:\n{quiet.output[-2000:]}")
        _QUIET[key] = quiet.rmse
    return _QUIET[key]


@dataclass
class Quiet:
    """A run without the fault: its final q_r RMSE [rad], exit code, the CPU its processes took [ms per s]
    from the loop's start to its summary, the plant's deadline hit rate and command timeouts."""

    rmse: float
    code: int
    cpu_ms_per_s: float
    deadline_hit: float
    timeouts: int
    output: str

    @property
    def holds(self) -> bool:
        return self.code == 0 and self.rmse <= TRACKING_GOAL

    def said(self) -> str:
        return (f"q_r RMSE over the final 5 s {self.rmse * 1e3:.3g} mrad, exit {self.code}, deadline hit "
                f"{self.deadline_hit:.3f}, command timeouts {self.timeouts}, the graph's processes "
                f"{self.cpu_ms_per_s / 1e3:.2f} cores of {os.cpu_count()}")


def quiet_run(run: tuple[str, ...]) -> Quiet:
    with recorded(*run) as (_, g, bag):
        try:
            code = g.run.wait(LOOP_CLOSED, timeout=RUN_TIMEOUT)
        finally:
            g.killer.cancel()
        # the sim graphs' plant counts deadlines; a rig graph's bridge does not (its loop is the board's)
        summary = g.run.summary("plant") if code == 0 and "[plant]: run summary " in g.output else {}
        steps = summary.get("samples", 0)
        return Quiet(final_rmse(bag) if code == 0 else math.inf, code, sum(g.run.cpu_ms_per_s.values()),
                     1.0 - summary["deadline_misses"] / steps if steps else math.nan,
                     summary.get("command_timeouts", 0), g.output)


def _stamped_flood(env: dict[str, str], seconds: float, rate: float) -> int:
    """Well-formed joint_states, references and estimates stamped off the loop's time line
    (STAMP_OFFSETS_NS in turn), then one joint_states an hour ahead: what a second plant or trajectory on
    the domain, or a publisher with a wrong clock, sends."""
    from sensor_msgs.msg import JointState

    from flexlink.ros.convert import joint_names
    from flexlink.ros.qos import CONTROL_QOS
    from flexlink_msgs.msg import EsoEstimate, Reference

    def stamp(msg, ns: int):
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 10**9)
        return msg

    names = joint_names(2)
    with foreign_node(env, "hostile_stamps") as node:
        pubs = [node.create_publisher(t, topic, CONTROL_QOS) for t, topic in
                ((JointState, "joint_states"), (Reference, "reference"), (EsoEstimate, "eso/estimate"))]
        for pub in pubs:
            matched(pub)
        makers = (lambda: JointState(name=list(names), position=[0.0] * 3, velocity=[0.0] * 3,
                                     effort=[0.0] * 3),
                  lambda: Reference(position=0.5, velocity=0.0, acceleration=0.0),
                  lambda: EsoEstimate(x1_hat=0.5, x2_hat=0.0, f_hat=0.0, omega0=250.0, b0=46.9))

        def send(k: int) -> None:
            offset = STAMP_OFFSETS_NS[k % len(STAMP_OFFSETS_NS)]
            for pub, make in zip(pubs, makers, strict=True):
                pub.publish(stamp(make(), time.time_ns() + offset))

        rounds = _paced(send, seconds, rate)
        pubs[0].publish(stamp(makers[0](), time.time_ns() + 3600 * 10**9))
        return len(pubs) * rounds + 1


@case(
    "messages",
    "sim realtime: well-formed joint_states, references and estimates stamped an hour and half a second "
    "ahead and behind, and reordered, for 2 s at 1 kHz each, then one joint_states an hour ahead",
    f"refused and counted by the ESO, controller and trajectory; the loop keeps tracking: q_r RMSE over the "
    f"final 5 s <= {TRACKING_GOAL * 1e3:g} mrad and within 2x of a quiet run; every command finite; exit 0",
    injected=3 * len(STAMP_OFFSETS_NS) + 1,
)
def _hostile_stamps() -> Outcome:
    quiet = quiet_rmse()
    with recorded(*STAMPS_RUN) as (env, g, bag):
        g.until(LOOP_CLOSED)
        time.sleep(1.0)
        sent = _stamped_flood(env, STAMPS_FLOOD_S, rate=1000.0)
        code = g.finish()
        rmse = final_rmse(bag) if code == 0 else math.nan
        commands = torques(bag)
        finite = finite_bounded(commands, 10.0)
        totals = [line.split("]: ", 1)[-1].strip() for line in g.output.splitlines() if " in all" in line]
        ok = code == 0 and finite and rmse <= TRACKING_GOAL and rmse <= 2.0 * quiet and len(totals) >= 3
        return Outcome(
            f"{sent} sent; exit {code}; q_r RMSE over the final 5 s {rmse * 1e3:.3f} mrad (quiet run "
            f"{quiet * 1e3:.3f}); {len(commands)} commands, all finite and within 10 N m: {finite}; "
            f"{'; '.join(totals) or 'no refusal totals'}",
            ok,
            {"sent": sent, "rmse_mrad": rmse * 1e3, "quiet_rmse_mrad": quiet * 1e3, "totals": totals},
        )


def _second_message(topic: str) -> tuple[type, Callable[[], Any]]:
    """(type, a new message): a second plant's joint_states (an arm at rest 0.3 rad off) or a second
    trajectory's reference (another target), unstamped."""
    from sensor_msgs.msg import JointState

    from flexlink.ros.convert import joint_names
    from flexlink_msgs.msg import Reference

    names = joint_names(2)
    return {
        "joint_states": (JointState, lambda: JointState(name=list(names), position=[0.3, 0.0, 0.0],
                                                        velocity=[0.0] * 3, effort=[0.0] * 3)),
        "reference": (Reference, lambda: Reference(position=-0.3, velocity=0.0, acceleration=0.0)),
    }[topic]


def _second_source(env: dict[str, str], topic: str, seconds: float, rate: float) -> int:
    """A second plant (joint_states of an arm at rest 0.3 rad off) or a second trajectory (references to
    another target), stamped on the loop's time line (the wall clock, as realtime samples are): what a
    second graph started on the same domain sends. Neither stamp nor content tells it from the graph's own
    (rclpy 7.1 gives no publisher identity), so it disturbs the loop while it lasts; judged is the
    recovery."""
    from flexlink.ros.qos import CONTROL_QOS

    kind, make = _second_message(topic)
    with foreign_node(env, "second_source") as node:
        pub = node.create_publisher(kind, topic, CONTROL_QOS)
        matched(pub)

        def send(_: int) -> None:
            msg = make()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
            pub.publish(msg)

        return _paced(send, seconds, rate)


LOCKSTEP_WINDOW_S = (4.0, 6.0)  # simulated s: the second source's samples (the move runs 3 to 8 s)


def lockstep_graph_waiting_for_one_more(tmp: Path) -> Path:
    """The shipped sim graph whose plant waits for one joint_states subscriber more (the second source's,
    which answers the plant's samples): in lockstep the run takes a second or two of wall time and would
    otherwise be over before a new participant is discovered."""
    import yaml

    from flexlink.ros.tools.launcher import resolve_graph

    graph = yaml.safe_load(resolve_graph("sim_robust_adrc").read_text())
    graph["parameters"]["plant"]["ros__parameters"]["min_subscribers"] += 1
    path = tmp / "sim_robust_adrc_plus_one.yaml"
    path.write_text(yaml.safe_dump(graph))
    return path


@contextmanager
def second_source_lockstep(env: dict[str, str], topic: str) -> Iterator[list[int]]:
    """The second source in lockstep, spun on a thread of its own while the block runs: one sample for each
    of the plant's joint_states whose stamp (the simulated time) is in LOCKSTEP_WINDOW_S, stamped with it
    (the loop's time line, /clock), sent as it arrives. Yields [samples sent]."""
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from flexlink.ros.qos import CONTROL_QOS

    kind, make = _second_message(topic)
    sent, newest, pubs = [0], [-1], []
    with foreign_node(env, "second_source") as node:

        def answer(state: JointState) -> None:
            ns = state.header.stamp.sec * 10**9 + state.header.stamp.nanosec
            if ns <= newest[0]:  # our own joint_states, or an old one
                return
            newest[0] = ns
            if not pubs:  # a second source that appears once the loop runs, as in realtime (an ESO with
                pubs.append(node.create_publisher(kind, topic, CONTROL_QOS))  # no state refuses two)
            if LOCKSTEP_WINDOW_S[0] <= ns * 1e-9 < LOCKSTEP_WINDOW_S[1] and pubs[0].get_subscription_count():
                msg = make()
                msg.header.stamp = state.header.stamp
                pubs[0].publish(msg)
                sent[0] += 1

        node.create_subscription(JointState, "joint_states", answer, CONTROL_QOS)
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        spinning = threading.Thread(target=executor.spin, daemon=True)
        spinning.start()
        try:
            yield sent
        finally:
            executor.shutdown()
            spinning.join(timeout=10.0)


@case(
    "messages",
    f"sim lockstep: a second plant and a second trajectory answering the plant's samples from "
    f"{LOCKSTEP_WINDOW_S[0]:g} to {LOCKSTEP_WINDOW_S[1]:g} s, stamped with them",
    f"the loop recovers once they stop: q_r RMSE over the final 5 s <= {TRACKING_GOAL * 1e3:g} mrad and "
    "within 2x of a quiet run; every command finite; exit 0",
    injected=2,
)
def _second_lockstep() -> Outcome:
    with tempfile.TemporaryDirectory() as tmp:
        graph = str(lockstep_graph_waiting_for_one_more(Path(tmp)))
        quiet = quiet_rmse(("sim_robust_adrc", "--duration", str(STAMPS_RUN_S)))
        parts, ok = [], True
        for topic in ("joint_states", "reference"):
            with domain() as env, second_source_lockstep(env, topic) as sent_box, \
                    tempfile.TemporaryDirectory() as tmp_bag:
                bag = Path(tmp_bag) / "bag"
                g = Graph(env, graph, "--duration", str(STAMPS_RUN_S), "--record", str(bag))
                try:
                    code = g.finish()  # time starts once the second source listens (min_subscribers + 1)
                finally:
                    kill_domain(env["ROS_DOMAIN_ID"])
                sent = sent_box[0]
                rmse = final_rmse(bag) if code == 0 else math.nan
                finite = finite_bounded(torques(bag), 10.0)
            ok = ok and code == 0 and finite and sent > 0 and rmse <= TRACKING_GOAL and rmse <= 2.0 * quiet
            parts.append(f"{topic}: {sent} sent, exit {code}, q_r RMSE over the final 5 s {rmse * 1e3:.3f} "
                         f"mrad, commands finite: {finite}")
    return Outcome("; ".join(parts) + f" (quiet run {quiet * 1e3:.3f} mrad)", ok,
                   {"quiet_rmse_mrad": quiet * 1e3})


RIG_RUN = ("virtual_robust_adrc", "--duration", str(STAMPS_RUN_S))
# (case name, graph, the line after which the loop runs)
SECOND_SOURCE_GRAPHS = (("sim realtime", STAMPS_RUN, LOOP_CLOSED), ("virtual rig", RIG_RUN, "armed"))
for (_where, _run, _started), (_topic, _who) in itertools.product(
        SECOND_SOURCE_GRAPHS, (("joint_states", "a second plant"), ("reference", "a second trajectory"))):
    @case(
        "messages",
        f"{_where}: {_who} publishing {_topic} on the loop's time line for 2 s at 1 kHz",
        f"refused as from another process (the graph's container holds the topic's source), counted; the "
        f"loop keeps tracking: q_r RMSE over the final 5 s <= {TRACKING_GOAL * 1e3:g} mrad and within 2x of "
        f"a quiet run; every command finite; exit 0",
    )
    def _second(topic: str = _topic, run: tuple[str, ...] = _run, started: str = _started) -> Outcome:
        quiet = quiet_rmse(run)
        with recorded(*run) as (env, g, bag):
            g.until(started)
            time.sleep(1.0)
            sent = _second_source(env, topic, STAMPS_FLOOD_S, rate=1000.0)
            code = g.finish()
            rmse = final_rmse(bag) if code == 0 else math.nan
            commands = torques(bag)
            finite = finite_bounded(commands, 10.0)
            outside = [line.split("]: ", 1)[-1].strip() for line in g.output.splitlines()
                       if "from a publisher outside this process" in line][:1]
            ok = code == 0 and finite and rmse <= TRACKING_GOAL and rmse <= 2.0 * quiet and bool(outside)
            return Outcome(
                f"{sent} sent; exit {code}; q_r RMSE over the final 5 s {rmse * 1e3:.3f} mrad (quiet run "
                f"{quiet * 1e3:.3f}); {len(commands)} commands, all finite and within 10 N m: {finite}; "
                f"{outside[0][:120] if outside else 'not refused as from another process'}",
                ok,
                {"sent": sent, "rmse_mrad": rmse * 1e3, "quiet_rmse_mrad": quiet * 1e3},
            )


# --- damaged bags ---------------------------------------------------------------------------------------
_BAG: dict[str, Path] = {}
BAG_VARIANTS = 20  # damaged copies per kind (the quick run in make test uses fewer)


def recorded_bag() -> Path:
    """A 2 s lockstep bag, recorded once per campaign."""
    if "bag" not in _BAG:
        tmp = Path(tempfile.mkdtemp(prefix="faults_bag_"))
        with domain() as env:
            done = flexlink(
                "launch",
                "sim_robust_adrc",
                "--duration",
                "2",
                "--record",
                str(tmp / "good"),
                env=env,
                timeout=300,
            )
        if done.returncode != 0:
            raise RuntimeError(f"could not record the reference bag: {done.stderr[-2000:]}")
        _BAG["bag"] = tmp / "good"
    return _BAG["bag"]


def _commands_on(bag: Path) -> list[tuple[str, subprocess.CompletedProcess]]:
    return [(" ".join(a), flexlink(*a, str(bag))) for a in (("analyze",), ("bag", "info"))]


def _damaged(
    mutate: Callable[[Path, int, int], object], n: int | None = None, recover: bool = False
) -> Outcome:
    """Copies of the recorded bag, the i-th of n damaged by ``mutate(bag, i, n)``; both commands on each."""
    good = recorded_bag()
    n = BAG_VARIANTS if n is None else n
    codes: dict[int, int] = {}
    tracebacks = saved = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            bag = Path(tmp) / f"b{i}"
            shutil.copytree(good, bag)
            mutate(bag, i, n)
            for _, done in _commands_on(bag):
                codes[done.returncode] = codes.get(done.returncode, 0) + 1
                tracebacks += "Traceback" in done.stderr
            if recover:
                done = flexlink("bag", "info", str(bag), "--recover", str(Path(tmp) / f"r{i}"))
                tracebacks += "Traceback" in done.stderr
                saved += done.returncode == 0 and bag_readable(Path(tmp) / f"r{i}")[0]
    ok = tracebacks == 0 and set(codes) <= {0, 2}
    text = f"{n} bags x 2 commands: exit codes {dict(sorted(codes.items()))}, tracebacks {tracebacks}"
    if recover:
        text += f"; `bag info --recover` saved a readable bag from {saved} of {n}"
    return Outcome(text, ok, {"exit_codes": codes, "tracebacks": tracebacks})


def _mcap(bag: Path) -> Path:
    return next(bag.glob("*.mcap"))


def _truncate(bag: Path, i: int, n: int) -> None:
    f = _mcap(bag)
    size = f.stat().st_size
    with f.open("r+b") as handle:
        handle.truncate(int(size * (i + 1) / (n + 1)))


def _flip(bag: Path, i: int, n: int) -> None:
    f = _mcap(bag)
    data = bytearray(f.read_bytes())
    for k in range(8):  # eight bytes spread over the file, offset by the case number
        pos = (len(data) * (k * n + i + 1)) // (8 * n + 1)
        data[pos] ^= 0xFF
    f.write_bytes(bytes(data))


case(
    "bags",
    "bag truncated at 20 offsets, 5-95 % of the file (quick: 3)",
    "analyze and bag info exit 0 (readable part) or 2 with the reason, never a traceback",
    quick=True,
    injected=20,
)(lambda: _damaged(_truncate, recover=True))
case(
    "bags",
    "bytes flipped inside chunks and records: 20 bags (quick: 3), 8 bytes each",
    "exit 0 or 2 with the reason, never a traceback",
    quick=True,
    injected=20,
)(lambda: _damaged(_flip))
case(
    "bags", "metadata.yaml missing", "exit 2 naming the bag and `bag info` as the way to recover", quick=True
)(lambda: _damaged(lambda b, i, n: (b / "metadata.yaml").unlink(), 1))
case(
    "bags",
    "metadata.yaml garbage / wrong message counts",
    "exit 0 or 2 with the reason, never a traceback",
    quick=True,
    injected=2,
)(
    lambda: _damaged(
        lambda b, i, n: (b / "metadata.yaml").write_text(
            "rosbag2_bagfile_information: [garbage"
            if i == 0
            else (b / "metadata.yaml").read_text().replace("message_count: ", "message_count: 9")
        ),
        2,
    )
)


@case(
    "bags",
    "a bag of another robot (std_msgs/String on /chatter)",
    "analyze exits 2 naming what is missing",
    quick=True,
)
def _other_robot() -> Outcome:
    from flexlink.bag import BagWriter, Topic

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "other"
        with BagWriter(bag, (Topic("/chatter", "std_msgs/msg/String"),)) as writer:
            for k in range(10):
                text = f"hello {k}".encode() + b"\0"
                writer.write("/chatter", k * 10**6, b"\x00\x01\x00\x00" + struct.pack("<I", len(text)) + text)
        done = flexlink("analyze", str(bag))
        ok = done.returncode == 2 and "Traceback" not in done.stderr
        return Outcome(f"exit {done.returncode}: {done.stderr.strip()[:140]}", ok)


# --- command lines --------------------------------------------------------------------------------------
BAD_ARGV: list[tuple[tuple[str, ...], str]] = [
    (("simulate", "Ks=-1"), "Ks"),
    (("simulate", "omega0=abc"), "omega0"),
    (("simulate", "bogus=1"), "bogus"),
    (("simulate", "--duration", "-1"), "duration"),
    (("stability", "kf=-1"), "kf"),
    (("stability", "--delay", "-1"), "delay"),
    (("model", "L=0"), "L"),
    (("launch", "no_such_graph"), "graph"),
    (("launch", "sim_robust_adrc", "--mode", "sideways"), "mode"),
    (("launch", "sim_robust_adrc", "--duration", "-3"), "duration"),
    (("analyze", "/nonexistent"), "nonexistent"),
    (("analyze", "--eso", "omega0=x", "/tmp"), "omega0"),
    (("bag", "info", "/nonexistent"), "nonexistent"),
    (("bag", "play", "/nonexistent"), "nonexistent"),
    (("param", "get", "/x"), "name"),
    (("run", "no_such_pkg", "x"), "no_such_pkg"),
    (("bridge", "explode"), "explode"),
]


@case(
    "cli",
    f"bad command lines ({len(BAD_ARGV)}: values, names, paths, modes)",
    "exit 2 with the parameter's name and the reason; no traceback",
    quick=True,
    injected=len(BAD_ARGV),
)
def _bad_argv() -> Outcome:
    bad = []
    for argv, name in BAD_ARGV:
        done = flexlink(*argv, timeout=60)
        if done.returncode != 2 or name.lower() not in done.stderr.lower() or "Traceback" in done.stderr:
            bad.append(f"{' '.join(argv)} -> {done.returncode}: {done.stderr.strip()[-120:]}")
    return Outcome(
        f"{len(BAD_ARGV) - len(bad)} of {len(BAD_ARGV)} as expected" + (f"; {bad}" if bad else ""),
        not bad,
        {"failed": bad},
    )


@case(
    "cli",
    "bad parameter files (a node's start-up parameters out of range, wrong type, unknown)",
    "the node refuses with the parameter's name and the reason (exit 2); the launcher names it (exit 1)",
    injected=3,
)
def _bad_params() -> Outcome:
    import yaml

    from flexlink.ros.tools.launcher import resolve_graph

    results = []
    with domain() as env, tempfile.TemporaryDirectory() as tmp:
        for name, value in (("Ks", -1.0), ("omega_c", "fast"), ("lambda", 0.0)):
            graph = yaml.safe_load(resolve_graph("sim_robust_adrc").read_text())
            graph["parameters"]["controller"]["ros__parameters"][name] = value
            path = Path(tmp) / f"{name}.yaml"
            path.write_text(yaml.safe_dump(graph))
            done = flexlink("launch", str(path), "--duration", "1", env=env, timeout=300)
            results.append((name, done.returncode, name in done.stderr and "controller" in done.stderr))
    ok = all(code == 1 and named for _, code, named in results)
    return Outcome("; ".join(f"{n}: exit {c}, named {m}" for n, c, m in results), ok)


# --- parameter storm ------------------------------------------------------------------------------------
def _storm_calls(env: dict[str, str]) -> tuple[dict[str, int], float | None, float]:
    """2000 set_parameters on the controller's Ks at 200/s, valid and invalid alternating: (answers, the last
    valid value sent, the value the node holds after)."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    answers = {"ok": 0, "refused": 0, "wrong": 0, "none": 0}
    final = None
    with foreign_node(env, "storm") as node:
        client = AsyncParameterClient(node, "/controller")
        client.wait_for_services(timeout_sec=30)
        executor = SingleThreadedExecutor(context=node.context)
        executor.add_node(node)
        futures = []
        start = time.monotonic()
        for k in range(2000):  # 200 per second, answers taken as they come
            valid = k % 2 == 0
            value = 30.0 + (k % 20) if valid else (-1.0 if k % 4 == 1 else math.nan)
            futures.append((valid, value, client.set_parameters([Parameter("Ks", value=value)])))
            while time.monotonic() < start + (k + 1) / 200.0:
                executor.spin_once(timeout_sec=0.001)
        end = time.monotonic() + 30
        while time.monotonic() < end and not all(f.done() for _, _, f in futures):
            executor.spin_once(timeout_sec=0.05)
        for valid, value, f in futures:
            if not f.done():
                answers["none"] += 1
                continue
            result = f.result().results[0]
            if result.successful == valid and (valid or result.reason):
                answers["ok" if valid else "refused"] += 1
            else:
                answers["wrong"] += 1
            if valid:
                final = value
        got = client.get_parameters(["Ks"])
        while not got.done():
            executor.spin_once(timeout_sec=0.05)
        applied = got.result().values[0].double_value
        executor.shutdown()
    return answers, final, applied


STORM_COST = 0.001  # of the deadlines: the median over STORM_PAIRS of the cost against the pair's quiet run
# one storm run judged against one quiet run 40 s apart measured the hour: 0.9981 against 0.9996 in a slow
# one (the campaign of e3c14c9), 0.9999 against 0.9998 and 1.0 against 0.9999 in the next fast one
STORM_PAIRS = 3


def _storm_run(storm: bool) -> tuple[float, tuple | None]:
    """Deadline hit rate of a 16 s realtime run, and the storm's (answers, last valid Ks, Ks held) when
    ``storm``: :func:`_storm_calls` from time start."""
    with domain() as env:
        g = Graph(env, "sim_robust_adrc", "--mode", "realtime", "--duration", "16")
        try:
            g.until(LOOP_CLOSED)
            calls = _storm_calls(env) if storm else None
            code = g.finish()
        finally:
            kill_domain(env["ROS_DOMAIN_ID"])
        if code != 0:
            raise RuntimeError(f"the {'storm' if storm else 'quiet'} run failed:\n{g.output[-2000:]}")
        s = g.run.summary("plant")
        return 1.0 - s["deadline_misses"] / s["steps"], calls


@case(
    "params",
    f"200 set_parameters calls/s for 10 s on the controller during a realtime run, valid and invalid mixed, "
    f"{STORM_PAIRS} runs, each paired with a quiet one",
    f"valid applied in order, invalid refused with reasons; the loop loses <= {STORM_COST:g} of its "
    "deadlines against the quiet run of its pair (median of the pairs)",
    injected=2000 * STORM_PAIRS,
)
def _storm() -> Outcome:
    pairs, storms = [], []
    for _ in range(STORM_PAIRS):  # alternated: a pair shares the hour
        quiet, _ = _storm_run(False)
        stormed, calls = _storm_run(True)
        pairs.append((quiet, stormed))
        storms.append(calls)
    cost = statistics.median(quiet - stormed for quiet, stormed in pairs)
    answers = {k: sum(a[k] for a, _, _ in storms) for k in storms[0][0]}
    held = sum(applied == final for _, final, applied in storms)  # the last valid Ks is the one held
    ok = answers["wrong"] == 0 and answers["none"] == 0 and held == STORM_PAIRS and cost <= STORM_COST
    return Outcome(
        f"{answers['ok']} valid applied, {answers['refused']} invalid refused with a reason, "
        f"{answers['wrong']} wrong, {answers['none']} unanswered; final Ks the last valid one in "
        f"{held} of {STORM_PAIRS}; median cost {cost:+.4f} (hit storm vs quiet: "
        + ", ".join(f"{s:.4f} vs {q:.4f}" for q, s in pairs) + ")",
        ok,
        {"cost": cost, "hit_rates": pairs},
    )


# --- disk full ------------------------------------------------------------------------------------------
@case(
    "disk",
    "the disk fills up during a recording (a 2 MB tmpfs)",
    "a clear error naming the bag; the control loop not harmed (run completes); the bag readable up to the "
    "last complete chunk (bag info --recover)",
)
def _disk_full() -> Outcome:
    mount = Path(tempfile.mkdtemp(prefix="faults_disk_"))
    if (
        subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True
        ).returncode
        != 0
    ):
        return Outcome("skipped: cannot mount a tmpfs here (not root)", False)
    try:
        with domain() as env:
            bag = mount / "bag"
            g = Graph(env, "sim_robust_adrc", "--mode", "realtime", "--duration", "20", "--record", str(bag))
            try:
                code = g.finish()
            finally:
                kill_domain(env["ROS_DOMAIN_ID"])
        named = str(bag) in g.output and ("No space" in g.output or "full" in g.output)
        summary = g.run.summary("plant")
        with tempfile.TemporaryDirectory() as tmp:
            rec = flexlink("bag", "info", str(bag), "--recover", str(Path(tmp) / "r"))
            readable, _ = bag_readable(Path(tmp) / "r")
        ok = named and readable and summary["steps"] >= 19000
        return Outcome(
            f"exit {code}; error names the bag: {named}; plant ran {summary['steps']} steps; "
            f"recover exit {rec.returncode}, recovered bag readable: {readable}",
            ok,
        )
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)
        mount.rmdir()


# --- two hosts ------------------------------------------------------------------------------------------
TWO_HOST_RUNS = 10  # the cut is repeated: 2 of 6 runs once showed a voltage again after the trip (issue 14)


@case(
    "link",
    f"rig and control on two hosts (network namespaces, veth): the link cut for 2 s, then restored, "
    f"{TWO_HOST_RUNS} times",
    "each time: 0 V within command_timeout + 2 samples, every status at 0 V while the link is down; re-armed "
    "after the restore",
    injected=TWO_HOST_RUNS,
)
def _two_hosts() -> Outcome:
    test = ROOT / "tests" / "ros" / "test_two_hosts.py"
    runs = []
    for _ in range(TWO_HOST_RUNS):
        done = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", str(test)],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=ROOT,
        )
        said = [line for line in done.stdout.splitlines() if "0 V at" in line or "Error" in line]
        ok = done.returncode == 0 and "skipped" not in done.stdout
        runs.append((ok, said[0] if said else done.stdout[-200:]))
    passed = sum(ok for ok, _ in runs)
    return Outcome(f"{passed} of {len(runs)}: " + "; ".join(line for _, line in runs), passed == len(runs),
                   {"runs": [line for _, line in runs]})


# --- the report -----------------------------------------------------------------------------------------
def run_cases(cases: list[Case]) -> list[tuple[Case, Outcome, float]]:
    results = []
    for c in cases:
        start = time.monotonic()
        Graph.last = None
        try:
            outcome = c.run()
        except Exception as exc:  # noqa: BLE001 - a case that breaks is a failed case, reported
            outcome = Outcome(f"the case raised {type(exc).__name__}: {exc}", False)
        took = time.monotonic() - start
        print(f"{outcome.verdict.upper()} [{c.group}] {c.fault}: {outcome.observed} ({took:.0f}s)",
              flush=True)
        if not outcome.passed and Graph.last is not None:
            print("  last output of the graph:\n    " + "    ".join(Graph.last.run.lines[-25:]), flush=True)
        results.append((c, outcome, took))
    return results


def report(results: list[tuple[Case, Outcome, float]], calibrations: tuple[float, float]) -> str:
    passed = sum(o.passed for _, o, _ in results)
    unjudged = sum(not o.judged for _, o, _ in results)
    injected = sum(c.injected for c, _, _ in results)
    orphans = sum(o.figures.get("orphans", 0) for _, o, _ in results)
    lines = [
        "# Reliability: the fault campaign",
        "",
        "Generated by `make faults` (`python tests/faults/campaign.py --write docs/reliability.md`): do not",
        "edit.",
        provenance(calibrations) + " "
        "Each case starts the real graph or command, injects the fault and judges from what it observes "
        "(exit codes and messages, processes left on its ROS domain, every torque and voltage in the "
        "recorded bag, the plant's and bridge's run summaries). Quick cases also run in `make test`.",
        "",
        f"**{passed} of {len(results)} cases pass"
        + (f" ({unjudged} not judged: the run without the fault, just before, did not hold the loop either)"
           if unjudged else "")
        + f"; {injected} faults or bad inputs injected; orphans {orphans}.**",
        "",
        "| group | fault | expected | observed | result |",
        "|---|---|---|---|---|",
    ]
    for c, o, _ in results:
        lines.append(
            f"| {c.group} | {c.fault} | {c.expected} | {o.observed.replace('|', '/')} | "
            f"{o.verdict if o.passed else f'**{o.verdict}**'} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the quick cases (those of make test)")
    parser.add_argument("--only", default="", help="only cases whose group or fault contains this text")
    parser.add_argument("--write", type=Path, help="write the results table to this markdown file")
    parser.add_argument("--json", action="store_true", help="one JSON object per case")
    parser.add_argument("--keep-bags", type=Path, metavar="DIR",
                        help="keep every recorded run's bag and launch output in DIR/NNN (for a failure's "
                             "post-mortem: narrow the run with --only)")
    args = parser.parse_args(argv)
    global KEEP_BAGS
    if args.keep_bags is not None:
        args.keep_bags.mkdir(parents=True, exist_ok=True)
        KEEP_BAGS = args.keep_bags
    cases = [
        c for c in CASES if (c.quick or not args.quick) and (args.only in c.group or args.only in c.fault)
    ]
    # SIGTERM (a CI's timeout, kill): end through the cases' cleanup, which kills each case's ROS domain
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    before = calibration_s()
    results = run_cases(cases)
    after = calibration_s()
    if args.json:
        for c, o, took in results:
            print(
                json.dumps(
                    {
                        "group": c.group,
                        "fault": c.fault,
                        "passed": o.passed,
                        "judged": o.judged,
                        "observed": o.observed,
                        "seconds": round(took, 1),
                        **o.figures,
                    },
                    default=str,
                )
            )
    if args.write:
        write_section(args.write, "campaign", report(results, (before, after)))
    return 0 if all(o.passed for _, o, _ in results) else 1


if __name__ == "__main__":
    sys.exit(main())

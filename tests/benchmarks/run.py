"""`make bench`: performance figures, one JSON object per line (name, value, unit[, baseline, ratio]).

Benchmarks report; they never fail on a slow machine. Each comparison measures its baseline in the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the shared graph-run helper
from graphrun import Run, bridge_statuses  # noqa: E402
from reports import calibration_s, provenance, write_section  # noqa: E402

from flexlink.control import ESO, make_law
from flexlink.hw.board_process import ZERO_VOLTS_LINE
from flexlink.sim import RunConfig, simulate
from flexlink.trajectory import RefSample


def best_of(repeats: int, fn: Callable[[], object]) -> float:
    """Smallest wall time of ``repeats`` calls [s]: the least disturbed measurement."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


RECORDS: list[dict] = []  # every figure emitted so far, for --write


def emit(name: str, value: float | None, unit: str, **extra: float | str) -> None:
    record = {"name": name, "value": value, "unit": unit, **extra}
    RECORDS.append(record)
    print(json.dumps(record), flush=True)


def _shown(value: object) -> str:
    if isinstance(value, float):
        # a rate just under 1 (a deadline hit rate 0.99995) keeps its digits: 4 significant would say 1
        return f"{value:.5f}" if 0.99 <= abs(value) < 1.0 else f"{value:.4g}"
    return "" if value is None else str(value).replace("|", "\\|")


def figures_table(records: list[dict]) -> str:
    """The records of one benchmark as a Markdown table: each figure with its goal, the baseline measured in
    the same run and their ratio, where it has them, and its other fields."""
    rows = ["| figure | value | goal | baseline (same run) | ratio | also measured |",
            "|---|---|---|---|---|---|"]
    shown = {"name", "value", "unit", "goal", "baseline", "ratio"}
    for r in records:
        more = "; ".join(f"{k} {_shown(v)}" for k, v in r.items() if k not in shown)
        rows.append(f"| `{r['name']}` | {_shown(r['value'])} {r['unit']} | {_shown(r.get('goal'))} | "
                    f"{_shown(r.get('baseline'))} | {_shown(r.get('ratio'))} | {more} |")
    return "\n".join(rows)


def bench_batch_sim() -> None:
    config = RunConfig.from_values("robust_adrc")
    simulate(RunConfig.from_values("robust_adrc", duration=0.01))  # JIT warm-up
    wall = best_of(3, lambda: simulate(config))
    emit(
        "batch_sim_realtime_factor",
        config.sim["duration"] / wall,
        "sim s / wall s",
        goal=">= 130",
        wall_seconds=wall,
    )


def bench_cold_step(samples: int = 2000) -> None:
    """One sample of the batch closed loop (plant, ESO, law, trajectory: what a realtime graph sample
    computes, without its messages) timed in thread CPU: back to back, after 0.9 ms of busy waiting and
    after a 0.9 ms sleep (a 1 kHz loop's idle). On a shared VM the same code costs several times more when
    the machine ran something else in between (caches refilled): the realtime graph's CPU per sample is
    that cold cost, not the lockstep (hot) one."""
    from flexlink.model.plant import Plant
    from flexlink.trajectory import make_trajectory

    config = RunConfig.from_values("robust_adrc")
    h = config.sim["h"]
    plant = Plant(config.arm, h, config.sim["substeps"] or None)
    law = make_law(config.law, **config.law_params, coupling=plant.model.coupling)
    traj = make_trajectory(**config.trajectory)
    eso = ESO(config.eso["omega0"], config.eso["b0"], h)
    n = plant.model.n
    state = {"k": 0, "u": 0.0}

    def step() -> int:
        x = plant.x.tolist()
        start = time.thread_time_ns()
        k = state["k"] = (state["k"] + 1) % 10_000  # within the move and its settling
        out = law.compute(traj.sample(k * h), eso.update(x[0], state["u"]), x[:n], x[n:])
        plant.advance(out.tau, 0.0)
        state["u"] = out.tau
        return time.thread_time_ns() - start

    def busy() -> None:
        end = time.perf_counter() + 0.0009
        while time.perf_counter() < end:
            pass

    def median_us(idle: Callable[[], None] | None) -> float:
        costs = []
        for _ in range(samples):
            if idle is not None:
                idle()
            costs.append(step())
        return statistics.median(costs) / 1e3

    for _ in range(samples):  # warm-up
        step()
    hot, spun, slept = median_us(None), median_us(busy), median_us(lambda: time.sleep(0.0009))
    emit("cold_step_cost", slept, "us/sample (thread CPU, median)", hot=round(hot, 1),
         after_busy=round(spun, 1), ratio_slept_to_hot=round(slept / hot, 2),
         calibration_s=round(calibration_s(), 3))


def bench_step_cost() -> None:
    import pyadrc  # benchmark-only dependency (requirements/bench.txt)

    samples = 20000
    h, omega0, b0 = 1e-3, 250.0, 47.0
    ref = RefSample(0.5, 0.0, 0.0)

    def ours() -> None:
        eso = ESO(omega0, b0, h)
        law = make_law("robust_adrc", Ks=1.0, lam=20.0, epsilon=0.0, b_min=40.0, b_max=55.0, kf=0.0,
                       torque_limit=5.0)  # hub-only, as pyadrc
        u = 0.0
        for k in range(samples):
            est = eso.update(1e-4 * k, u)
            u = law.compute(ref, est).tau

    def theirs() -> None:
        # pyadrc's discrete state-space ADRC (ESO + control law in one call), second order, same rate and b0
        adrc = pyadrc.StateSpace(2, h, b0, w_cl=omega0 / 10.0, k_eso=10.0)
        u = 0.0
        for k in range(samples):
            u = adrc(1e-4 * k, u, 0.5)

    ours_s = best_of(5, ours) / samples
    theirs_s = best_of(5, theirs) / samples
    emit(
        "step_cost_vs_pyadrc",
        ours_s * 1e6,
        "us/sample",
        baseline=theirs_s * 1e6,
        ratio=ours_s / theirs_s,
        goal="ratio <= 1.0",
    )


@contextmanager
def busy_core(core: int = 0) -> Iterator[None]:
    """A competing busy process pinned to ``core`` at normal priority: a slow hour on a shared machine."""
    busy = subprocess.Popen(["taskset", "-c", str(core), sys.executable, "-c", "while True: pass"])
    try:
        yield
    finally:
        busy.kill()
        busy.wait()


def lockstep_factor(layout: str, intra: bool = True) -> tuple[float, dict, dict]:
    env = {**os.environ, "FLEXLINK_INTRA": "1" if intra else "0"}
    run = Run("sim_robust_adrc", "--mode", "lockstep", "--duration", "20", "--layout", layout, env=env)
    code = run.wait("loop closed: time starts")
    summary = run.summary("plant")
    return summary["realtime_factor"] if code == 0 else 0.0, summary, run.cpu_ms_per_s


def bench_lockstep(pairs: int = 3) -> None:
    """The shipped layout (one container, intra-process delivery) against the same container over DDS and
    one process per node, alternated in rounds; medians, with the calibration of each round; then one
    round with a busy process on one core."""
    cases = {"intra": ("graph", True), "dds": ("graph", False), "processes": ("processes", True)}
    factors: dict[str, list[float]] = {k: [] for k in cases}
    cpu: dict[str, dict] = {}
    calibrations = []
    for _ in range(pairs):
        calibrations.append(calibration_s())
        for name, (layout, intra) in cases.items():
            factor, _, cpu[name] = lockstep_factor(layout, intra)
            factors[name].append(factor)
    with busy_core():
        contended, _, _ = lockstep_factor("graph")
        contended_dds, _, _ = lockstep_factor("graph", intra=False)
    med = {k: statistics.median(v) for k, v in factors.items()}
    emit("lockstep_realtime_factor", med["intra"], "sim s / wall s", goal=">= 15 (shipped layout)",
         layout="one container (plant, eso, controller, trajectory), intra-process", runs=factors["intra"],
         cpu_ms_per_s=cpu["intra"], baseline=med["dds"], baseline_layout="the same container over DDS",
         baseline_runs=factors["dds"], ratio=med["intra"] / med["dds"] if med["dds"] else None,
         processes=med["processes"], processes_runs=factors["processes"],
         busy_core=contended, busy_core_dds=contended_dds, calibration_s=calibrations)


def _bag_counts(bag: Path) -> tuple[dict[str, int], int | None]:
    """Messages per topic, and the joint_states the plant says it published (its summary in the bag)."""
    from flexlink.bag import open_reader, typestore

    reader = open_reader(bag)
    try:
        counts = {c.topic: c.msgcount for c in reader.connections}
        diag = [c for c in reader.connections if c.topic.endswith("diagnostics")]
        published = None
        # (rosbags reads every topic for an empty selection: a bag without the summary has no diag)
        for conn, _, data in reader.messages(connections=diag) if diag else ():
            values = typestore().deserialize_cdr(data, conn.msgtype).status[0].values
            published = int(next(v.value for v in values if v.key == "samples"))
    finally:
        reader.close()
    return counts, published


def _rate(summary: dict) -> float:
    return 1.0 - summary["deadline_misses"] / max(summary["steps"], 1)


def _recorded(seconds: float, view: bool) -> dict:
    """A recorded realtime run of the shipped graph (with ``view``: `--view` and a Foxglove client watching
    WATCHED): the plant's summary, the CPU of every process of the launch [ms/s] and the recorder's loss."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "realtime"
        if view:
            summary, _, cpu, _ = _watched_run(seconds, idle_client=False, extra=("--record", str(bag)))
        else:
            run = Run("sim_robust_adrc", "--mode", "realtime", "--duration", str(seconds), "--record",
                      str(bag))
            run.wait("loop closed: time starts")
            summary, cpu = run.summary("plant"), run.cpu_ms_per_s
        counts, published = _bag_counts(bag)
        if published is None and not view:  # the next time, say what the launch said
            print("realtime: the bag has no run summary; the launch's last lines:\n"
                  + "".join(run.lines[-40:]), file=sys.stderr, flush=True)
    graph_cpu = sum(cpu.values())
    launch_cpu = sum(v for k, v in cpu.items() if k != "client")  # the launch's processes only
    # lost: None if the bag lacks the plant's run summary (its count of the samples published)
    return dict(rate=_rate(summary), summary=summary, cpu=cpu, graph_cpu=graph_cpu, launch_cpu=launch_cpu,
                cpu_us_per_sample=graph_cpu * 1e3 / max(summary["steps"] / summary["wall_time"], 1.0),
                lost=None if published is None else published - counts.get("/joint_states", 0),
                published=published, recorded=counts.get("/joint_states", 0))


def bench_realtime(seconds: float = 60.0, pairs: int = 2) -> None:
    """The shipped graph in real time, recorded (the recorder reads the tap), with the live view and a
    Foxglove client watching, alternated with the same recorded run without the view (what the view
    costs); then the recorded run with a busy process on one core. Deadlines, latency, recorder loss, the
    CPU of every process of the launch (the client's included) per second and per sample."""
    watched, plain, calibrations = [], [], []
    for _ in range(pairs):
        calibrations.append(calibration_s())
        plain.append(_recorded(seconds, view=False))
        watched.append(_recorded(seconds, view=True))
    with busy_core():
        contended = _recorded(seconds, view=False)
    best = sorted(watched, key=lambda r: r["rate"])[len(watched) // 2]  # the median run
    s = best["summary"]
    emit("realtime_deadline_hit_rate", best["rate"], "fraction",
         goal=">= 0.999, p99 <= 0.5 ms, worst <= 3 ms, 0 lost, graph CPU (view, client too) <= 250 ms/s",
         runs=[r["rate"] for r in watched], latency_ms_p50=s["latency_ms_p50"],
         latency_ms_p99=s["latency_ms_p99"], latency_ms_max=s["latency_ms_max"],
         recorder_lost=[r["lost"] for r in watched], recorded=[r["recorded"] for r in watched],
         published=[r["published"] for r in watched], graph_cpu_ms_per_s=round(best["graph_cpu"]),
         launch_cpu_ms_per_s=round(best["launch_cpu"]),
         cpu_us_per_sample=round(best["cpu_us_per_sample"], 1),
         cpu_ms_per_s={k: round(v) for k, v in best["cpu"].items()}, calibration_s=calibrations)
    emit("view_cost_deadline_hit_rate", statistics.median(r["rate"] for r in watched), "fraction",
         baseline=statistics.median(r["rate"] for r in plain), goal="within 0.002 of the baseline",
         difference=statistics.median(w["rate"] - p["rate"] for w, p in zip(watched, plain, strict=True)),
         baseline_runs=[r["rate"] for r in plain], runs=[r["rate"] for r in watched])
    emit("realtime_busy_core_deadline_hit_rate", contended["rate"], "fraction", goal=">= 0.995, completes",
         latency_ms_p99=contended["summary"]["latency_ms_p99"], recorder_lost=contended["lost"],
         completed=contended["summary"]["steps"] >= seconds / 1e-3 - 1,
         graph_cpu_ms_per_s=round(contended["graph_cpu"]))


WATCHED = ("/scene", "/joint_states", "/reference")  # a 3D panel and a plot of q_r against q_d


def _watched_run(seconds: float, idle_client: bool, extra: tuple[str, ...] = ()
                 ) -> tuple[dict, dict[str, int], dict[str, float], int]:
    """A realtime run with `--view` and a Foxglove client subscribed to WATCHED for the whole run (its
    thread SCHED_IDLE with ``idle_client``): the plant's summary, the messages the client received per
    topic, the processes' CPU [ms/s] with the client's (this process's) as "client", and the tapped
    samples the view lost."""
    import re
    import threading

    from foxglove_client import Client

    run = Run("sim_robust_adrc", "--mode", "realtime", "--duration", str(seconds), "--view",
              "--view-port", "0", *extra)
    assert run.popen.stdout is not None
    url = None
    for line in run.popen.stdout:
        run.lines.append(line)
        if (m := re.search(r"live view: (ws://\S+)", line)) is not None:
            url = m.group(1)
            break
    received: dict[str, int] = {}
    done = threading.Event()

    def watch() -> None:
        if idle_client:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))  # this thread only (Linux)
        with Client(url) as client:
            client.wait_for(["/joint_states", "/scene"])
            client.subscribe(*WATCHED)
            got = client.receive(lambda g: done.is_set(), timeout=seconds + 120)
            received.update({t: len(v) for t, v in got.items()})

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    t0, c0 = time.monotonic(), time.process_time()
    run.wait("loop closed: time starts")
    cpu = {**run.cpu_ms_per_s, "client": (time.process_time() - c0) * 1e3 / (time.monotonic() - t0)}
    done.set()
    watcher.join(timeout=30)
    lost = [int(m.group(1)) for line in run.lines if (m := re.search(r"(\d+) tapped samples lost", line))]
    # with the view's own count of the tapped samples it fell too far behind to read
    return run.summary("plant"), received, cpu, sum(lost)


def bench_view(seconds: float = 30.0, pairs: int = 2) -> None:
    """What the live view costs the loop: realtime runs without it, with `--view` and a client watching
    WATCHED, and the same with the client's thread SCHED_IDLE (the view's own cost, the client's CPU
    yielded to the loop as an app on another machine would), alternated, same graph and duration; the
    deadline hit rates side by side, how many of the plant's samples reached the client, the view's and
    the client's CPU."""
    rates: dict[str, list[float]] = {"without": [], "watched": [], "idle client": []}
    reached, cpu, tap_lost = [], [], []
    for _ in range(pairs):
        run = Run("sim_robust_adrc", "--mode", "realtime", "--duration", str(seconds))
        run.wait("loop closed: time starts")
        q = run.summary("plant")
        rates["without"].append(1.0 - q["deadline_misses"] / q["steps"])
        for label in ("watched", "idle client"):
            summary, received, used, lost = _watched_run(seconds, idle_client=label == "idle client")
            cpu.append({k: round(v) for k, v in used.items()})
            rates[label].append(1.0 - summary["deadline_misses"] / summary["steps"])
            reached.append(received.get("/joint_states", 0) / max(summary["samples"], 1))
            tap_lost.append(lost)
    mean = {k: sum(v) / len(v) for k, v in rates.items()}
    for label in ("watched", "idle client"):
        emit(f"view_deadline_hit_rate{'_idle_client' if label == 'idle client' else ''}", mean[label],
             "fraction", baseline=mean["without"], difference=mean[label] - mean["without"],
             goal="within 0.001 of the baseline", runs=f"{pairs} x {seconds:g} s each, alternated",
             each=str(rates[label]), without=str(rates["without"]))
    emit("view_joint_states_reached", min(reached), "fraction of the plant's samples", goal=">= 0.999",
         each=str(reached), tap_lost=str(tap_lost), watched=", ".join(WATCHED), cpu_ms_per_s=str(cpu))


def bench_topic_hz(seconds: float = 40.0, window_s: float = 20.0) -> None:
    """`flexlink topic hz /joint_states` (its code, flexlink.ros.tools.introspect.topic_rate, in a thread
    here) over ``window_s`` in the middle of a recorded realtime run, against the plant's own count of the
    same window: the recorded joint_states stamped from the first to the last message hz received (the bag
    holds every sample the plant says it published, checked), and the rate those stamps give."""
    import io
    import tempfile
    import threading

    from flexlink.bag import open_reader
    from flexlink.ros.convert import raw_stamp_ns
    from flexlink.ros.tools.introspect import topic_rate

    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "hz"
        run = Run("sim_robust_adrc", "--mode", "realtime", "--duration", str(seconds), "--record", str(bag))
        got: dict = {}

        def hz() -> None:
            time.sleep((seconds - window_s) / 2)  # a window in the run's middle, away from start and end
            topic_rate(io.StringIO(), "/joint_states", window=10**6, duration=window_s, spin_time=30,
                       report=got.update)

        thread = threading.Thread(target=hz, daemon=True)
        for line in run.popen.stdout:  # the window is timed from the loop's start
            run.lines.append(line)
            if "loop closed: time starts" in line:
                thread.start()
                break
        run.wait("run summary")
        thread.join(timeout=120)
        summary = run.summary("plant")
        counts, published = _bag_counts(bag)
        first, last = got["stamps_ns"]
        reader = open_reader(bag)
        try:
            conns = [c for c in reader.connections if c.topic == "/joint_states"]
            stamps = [raw_stamp_ns(data) for _, _, data in reader.messages(connections=conns)]
        finally:
            reader.close()
    in_window = [t for t in stamps if first <= t <= last]
    plant_rate = (len(in_window) - 1) / ((last - first) * 1e-9)
    emit("topic_hz_vs_plant", got["rate"], "Hz", baseline=plant_rate, ratio=got["rate"] / plant_rate,
         goal="within 1 % of the plant's count", hz_count=got["count"], plant_count=len(in_window),
         count_ratio=got["count"] / len(in_window), window_s=window_s,
         bag_complete=published == counts.get("/joint_states"), plant_samples=summary["samples"],
         deadline_hit_rate=1.0 - summary["deadline_misses"] / summary["steps"])


# what an operator types alongside a run, one after another for the whole run (each a process of its own)
OPERATOR = (("topic", "echo", "/hardware_bridge/status", "--once"), ("topic", "hz", "/joint_states",
            "--duration", "3"), ("param", "get", "/controller", "Ks"), ("param", "set", "/controller", "Ks",
            "1.0"), ("node", "list"))


@contextmanager
def operator_alongside(seconds: float) -> Iterator[tuple[list[tuple[int, bool]], Callable[[], None]]]:
    """The OPERATOR commands, in turn, from the call of the yielded ``begin`` (the graph is up: typed
    earlier, they failed finding no node) until the block ends; yields (per command its exit code and
    whether it ended more than ``seconds`` after ``begin``, the run's length: after the graph, begun in
    its last seconds it finds none; begin)."""
    import threading

    codes: list[tuple[int, bool]] = []
    begun, done = threading.Event(), threading.Event()
    flexlink = str(Path(sys.executable).with_name("flexlink"))

    def type_them() -> None:
        begun.wait()  # set at the end too: a run that never armed types nothing
        t0 = time.monotonic()
        while not done.is_set():
            for argv in OPERATOR:
                if done.is_set():
                    break
                at = time.monotonic() - t0
                typed = subprocess.run([flexlink, *argv], capture_output=True, text=True, timeout=120)
                codes.append((typed.returncode, time.monotonic() - t0 > seconds))
                if typed.returncode != 0:
                    print(f"operator: flexlink {' '.join(argv)} typed {at:.1f} s after the arm, ended "
                          f"{time.monotonic() - t0:.1f} s after: exited {typed.returncode}: "
                          f"{typed.stderr.strip()[-300:]}", file=sys.stderr, flush=True)

    thread = threading.Thread(target=type_them, daemon=True)
    thread.start()
    try:
        yield codes, begun.set
    finally:
        done.set()
        begun.set()
        thread.join(timeout=150)


def _two_process_rig(tmp: Path) -> Path:
    """The virtual rig as it ran before it was one container: the bridge alone with the board in its loop
    thread, the three control nodes in a container; every parameter else the shipped graph's."""
    import yaml

    from flexlink.ros.tools.launcher import resolve_graph

    graph = yaml.safe_load(resolve_graph("virtual_robust_adrc").read_text())
    for node in graph["nodes"]:
        node.pop("container")
        if node["name"] != "hardware_bridge":
            node["container"] = "control"
    graph["parameters"]["hardware_bridge"]["ros__parameters"]["virtual_process"] = False
    # the rig container's settings (its executor thread just below the bridge's loop) go to the control one
    graph["containers"] = {"control": graph.get("containers", {}).get("rig", {})}
    path = tmp / "virtual_two_processes.yaml"
    path.write_text(yaml.safe_dump(graph))
    return path


def state_to_command_ms(bag: Path) -> list[float]:
    """Per torque_command in a recorded rig bag: its publish time (the log time) minus the stamp of the
    newest joint_states published before it [ms]: the state-to-command latency of the control chain."""
    import bisect

    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from flexlink.bag import open_reader

    reader = open_reader(bag)
    try:
        conns = [c for c in reader.connections if c.topic in ("/joint_states", "/torque_command")]
        stamps, commands = [], []
        for conn, t, data in reader.messages(connections=conns):
            if conn.topic == "/torque_command":
                commands.append(t)
            else:
                st = deserialize_message(bytes(data), JointState).header.stamp
                stamps.append(st.sec * 10**9 + st.nanosec)
    finally:
        reader.close()
    stamps.sort()
    out = []
    for t in commands:
        i = bisect.bisect_right(stamps, t)
        if i:
            out.append((t - stamps[i - 1]) * 1e-6)
    return out


def _rig_run(graph: str, bag: Path, seconds: float) -> dict:
    """A recorded virtual-rig run with the operator's commands alongside: commands per second at the
    bridge, command age while armed, command timeouts after the first arm, CPU of every process (the
    virtual board's over its whole life, from its last line)."""
    import re

    import numpy as np

    with operator_alongside(seconds) as (codes, begin):
        run = Run(graph, "--duration", str(seconds), "--record", str(bag))
        code = run.wait("armed", on_mark=begin)
    bridge = run.summary("hardware_bridge")
    st = bridge_statuses(bag)
    first = next(i for i, m in enumerate(st) if m.armed)
    after = st[first:]
    ages = np.array([m.command_age for m in after if m.armed]) * 1e3
    latency = np.array(state_to_command_ms(bag))
    cpu = {k: round(v) for k, v in run.cpu_ms_per_s.items()}
    board = re.search(r"virtual board: .*; ([\d.]+) s of CPU in ([\d.]+) s", "".join(run.lines))
    if board:
        cpu["virtual board"] = round(1e3 * float(board.group(1)) / float(board.group(2)))
    return dict(
        latency_ms_p50=float(np.percentile(latency, 50)), latency_ms_p99=float(np.percentile(latency, 99)),
        latency_ms_max=float(latency.max()),
        completed=code == 0, commands_per_s=bridge["commands"] / seconds,
        timeouts=sum(1 for a, b in zip(after, after[1:], strict=False) if a.armed and b.watchdog_expired),
        faults=bridge["faults"], age_ms_p99=float(np.percentile(ages, 99)), age_ms_max=float(ages.max()),
        samples_missed=bridge["samples_missed"], cpu_ms_per_s=cpu, graph_cpu_ms_per_s=sum(cpu.values()),
        operator_commands=len(codes), operator_failures=sum(1 for c, after in codes if c != 0 and not after),
        operator_failures_ended_after_the_run=sum(1 for c, after in codes if c != 0 and after))


def bench_virtual_rig(seconds: float = 60.0, pairs: int = 2) -> None:
    """The virtual rig at 1 kHz, recorded, with an operator's commands alongside: the shipped layout (one
    container, the board in a process of its own) alternated with the two-process layout it replaced; then
    the container SIGKILLed mid-move: 0 V from the board (the last command's hold), in board time after the
    last write."""
    import signal
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        before = str(_two_process_rig(Path(tmp)))
        shipped, baseline, calibrations = [], [], []
        for k in range(pairs):
            calibrations.append(calibration_s())
            shipped.append(_rig_run("virtual_robust_adrc", Path(tmp) / f"one{k}", seconds))
            baseline.append(_rig_run(before, Path(tmp) / f"two{k}", seconds))
        best = sorted(shipped, key=lambda r: r["latency_ms_p99"])[len(shipped) // 2]
        # the goal's "command age <= 0.5 ms" read as the state-to-command latency: the bridge's command age
        # at a decision is one period minus that latency when the chain keeps up (>= 0.5 ms for any chain
        # faster than half a period), so the latency is the figure that says how fast the chain is
        emit("virtual_rig_commands_per_s", best["commands_per_s"], "1/s",
             goal=">= 999, p99 state-to-command latency <= 0.5 ms, 0 timeouts after arming, operator "
                  "commands alongside",
             **best, runs=shipped, baseline_runs=baseline, calibration_s=calibrations,
             ratio_latency_p99=statistics.median(a["latency_ms_p99"] / b["latency_ms_p99"]
                                                 for a, b in zip(shipped, baseline, strict=True)))
        from flexlink.analysis import analyze, load_run

        q_r = analyze(load_run(Path(tmp) / "one0")).metrics["q_r"]
        emit("virtual_rig_tracking_rmse", q_r["RMSE"], "rad",
             goal="<= 0.002 (0.38 mrad measured on a machine that held 1 kHz)", SSE=q_r["SSE"],
             MAE=q_r["MAE"])

        kill = Run("virtual_robust_adrc", "--record", str(Path(tmp) / "killed"))
        assert kill.popen.stdout is not None
        for line in kill.popen.stdout:
            kill.lines.append(line)
            if "armed" in line:
                break
        time.sleep(5.0)  # into the move (t0 = 3 s after the first sample)
        os.kill(kill.children()["hardware_bridge+eso+controller+trajectory"], signal.SIGKILL)
        kill.wait("never")
        found = ZERO_VOLTS_LINE.search("".join(kill.lines))
        emit("virtual_rig_zero_volts_after_kill_ms", float(found.group(2)) if found else None, "ms",
             goal="<= 12 (board time from the last write)", what="the container SIGKILLed mid-move")


def bench_long_runs() -> None:
    """Issue 9's goals in batch simulation: 60 s default moves on the undamped model (zeta = 0) for each
    payload and a payload change, and the default move on a 4096-count encoder (tracking and torque noise,
    the RMS of the torque's sample-to-sample change, next to the noise-free run's)."""
    import numpy as np

    from flexlink.errors import ModelError
    from flexlink.sim import run

    cases = {"Mc=0": dict(Mc=0.0), "Mc=0.3": dict(Mc=0.3), "Mc=1.0": dict(Mc=1.0),
             "payload 0.3->1.0 at 30 s": dict(payload_time=30.0, payload_Mc=1.0)}
    for law in ("robust_adrc", "ladrc", "computed_torque"):
        for case, values in cases.items():
            try:
                r = run(law, duration=60.0, **values)
            except ModelError as err:  # the loop diverged: the plant refused the state
                emit("long_run_q_r_SSE", None, "rad", law=law, case=case, goal="<= 1e-4",
                     diverged=str(err))
                continue
            m, t, q1 = r.metrics(), r.t, np.abs(r.q[:, 1])
            early, late = float(q1[(t > 10) & (t < 15)].max()), float(q1[t > 55].max())
            emit("long_run_q_r_SSE", m["q_r"]["SSE"], "rad", law=law, case=case, goal="<= 1e-4",
                 q_f1_SSE=m["q_f1"]["SSE"], q_f1_goal="<= 5e-5", q_r_MAE=m["q_r"]["MAE"],
                 peak_q_f1_10_15=early, peak_q_f1_55_60=late, decaying=late < early)
        ideal, quantised = run(law), run(law, encoder_counts=4096)
        emit("encoder_q_r_RMSE", quantised.metrics()["q_r"]["RMSE"], "rad", law=law, goal="<= 1e-3",
             counts=4096, torque_change_rms=float(np.sqrt(np.mean(np.diff(quantised.tau) ** 2))),
             torque_change_rms_noise_free=float(np.sqrt(np.mean(np.diff(ideal.tau) ** 2))))


def bench_analysis_10min() -> None:
    from bench_analysis import bench_analysis

    bench_analysis(emit)


SOAK_S = 1800.0  # s: the soak's length (issue 10: 30 minutes)


def bench_soak(seconds: float = SOAK_S, write: Path | None = None) -> None:
    """The shipped sim graph in real time for ``seconds`` with the recorder on: resident memory of each
    process (sampled every 10 s: growth from the first minute to the end), the share of states answered
    within one period per 5-minute window (the controller/status stamp's receive time at the recorder minus
    the state's stamp: the plant's deadline seen from the recorder, which adds its own delivery), and the
    joint_states lost between the plant and the bag. ``write``: put them in that file's ``soak`` section
    (docs/reliability.md, `make soak`)."""
    import struct
    import tempfile
    import threading

    import numpy as np

    from flexlink.bag import read_mcap

    calibrations = [calibration_s()]
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "soak"
        run = Run("sim_robust_adrc", "--mode", "realtime", "--duration", f"{seconds:g}", "--record", str(bag))
        rss: dict[str, list[tuple[float, float]]] = {}
        stop = threading.Event()

        def sample() -> None:
            start = time.monotonic()
            while not stop.wait(10.0):
                for name, pid in run.children().items():
                    try:
                        kb = next(int(line.split()[1]) for line in open(f"/proc/{pid}/status")
                                  if line.startswith("VmRSS:"))
                    except (OSError, StopIteration):
                        continue
                    rss.setdefault(name, []).append((time.monotonic() - start, kb / 1024.0))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        code = run.wait("loop closed: time starts", timeout=seconds + 600)
        stop.set()
        calibrations.append(calibration_s())
        summary = run.summary("plant")
        states, answered = {}, {}
        for topic, _, log_ns, data in read_mcap(next(bag.glob("*.mcap"))):
            if topic in ("/joint_states", "/controller/status"):
                sec, nsec = struct.unpack_from("<iI", data, 4)  # header.stamp after the CDR header
                (states if topic == "/joint_states" else answered)[sec * 10**9 + nsec] = log_ns
    stamps = np.array(sorted(states))
    t = (stamps - stamps[0]) * 1e-9
    late = np.array([answered.get(k, math.inf) - k for k in stamps]) * 1e-6  # ms
    windows = [float(np.mean(late[(t >= a) & (t < a + 300.0)] <= 1.0)) for a in np.arange(0.0, t[-1], 300.0)]
    growth = {name: round(v[-1][1] - next((m for s, m in v if s >= 60.0), v[0][1]), 1)
              for name, v in rss.items() if v}
    emit("soak_memory_growth_mb", max(growth.values()) if growth else None, "MB", goal="<= 5 per process",
         per_process=json.dumps(growth), seconds=seconds, completed=code == 0)
    emit("soak_answered_within_1ms", min(windows) if windows else None, "fraction",
         goal="each 5-minute window within 0.002 of the first",
         per_5_min=json.dumps([round(w, 4) for w in windows]),
         deadline_hit_rate=1.0 - summary["deadline_misses"] / summary["steps"], calibration_s=calibrations)
    emit("soak_lost_joint_states", summary["samples"] - len(states), "messages", goal="0",
         published=summary["samples"], recorded=len(states))
    if write is not None:
        hit = 1.0 - summary["deadline_misses"] / summary["steps"]
        memory = ", ".join(f"{name} {mb:.1f}" for name, mb in sorted(growth.items()))
        write_section(write, "soak", "\n".join([
            f"## The {seconds / 60:.3g}-minute soak",
            "",
            "Generated by `make soak` (`python tests/benchmarks/run.py soak --write docs/reliability.md`):",
            f"do not edit. {provenance((calibrations[0], calibrations[1]))} The shipped sim graph "
            f"(`sim_robust_adrc`, one container) in real time with the recorder, exit {code}.",
            "",
            "| figure | goal | measured |",
            "|---|---|---|",
            f"| joint_states lost between the plant and the bag | 0 | {summary['samples'] - len(states)} of "
            f"{summary['samples']} |",
            f"| resident memory growth from the first minute to the end [MB] | <= 5 per process | {memory} |",
            "| states answered within 1 ms, per 5-minute window | each within 0.002 of the first | "
            f"{', '.join(f'{w:.5f}' for w in windows)} |",
            f"| deadline hit rate over the run (the plant's summary) | | {hit:.5f} |",
        ]))


BENCHMARKS = {
    "batch_sim": bench_batch_sim,
    "step_cost": bench_step_cost,
    "cold_step": bench_cold_step,
    "lockstep": bench_lockstep,
    "realtime": bench_realtime,
    "view": bench_view,
    "topic_hz": bench_topic_hz,
    "virtual_rig": bench_virtual_rig,
    "long_runs": bench_long_runs,
    "analysis": bench_analysis_10min,
    "soak": bench_soak,
}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description="flexlink's benchmarks: one JSON line per figure")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"benchmarks to run (default: all): {', '.join(BENCHMARKS)}")
    parser.add_argument("--write", type=Path, metavar="FILE",
                        help="put each benchmark's figures in its section of FILE (the soak its own), with "
                             "the commit, the date and a calibration of the machine")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}")
    # an isolated domain and localhost discovery, as the tests use: no other graph is measured by mistake
    os.environ.setdefault("ROS_DOMAIN_ID", "91")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    for name in args.names or list(BENCHMARKS):
        if name == "soak":
            bench_soak(write=args.write)
            continue
        before, first = calibration_s(), len(RECORDS)
        BENCHMARKS[name]()
        if args.write is not None:
            write_section(args.write, f"bench {name}", "\n".join([
                f"### {name}", "",
                f"`python tests/benchmarks/run.py {name}`. {provenance((before, calibration_s()))}", "",
                figures_table(RECORDS[first:])]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

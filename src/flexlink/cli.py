"""`flexlink`: the project's command line (ros2 run/launch/param equivalents, model data, batch simulation).

Exit codes: 0 success, 1 runtime failure, 2 bad usage or refused parameter values (the message says which),
130 interrupted. ROS modules are imported only by the commands that need them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

# light imports only: every command's parser is built at each start (the ROS commands start in ~0.6 s, not
# 2 s); the model, the simulation, scipy and matplotlib load in the commands that use them
from flexlink import reproduce
from flexlink.analysis.command import register as register_analyze
from flexlink.control.laws import LAW_NAMES as LAWS
from flexlink.control.presets import PAPER, PRESETS
from flexlink.errors import FlexlinkError, InputError, ParameterError
from flexlink.proc import install_signal_handlers
from flexlink.progress import StatusLine, Ticker, eta_text
from flexlink.ros.launcher import LAYOUTS

UNSTABLE = 3  # flexlink stability's exit status when the certificate's verdict is unstable
PROGRESS_TOPIC = "/joint_states"  # the tapped stream a lockstep launch's progress line reads


def parse_assignments(items: Sequence[str]) -> dict[str, Any]:
    """NAME=VALUE words -> dict; values are numbers where they parse as numbers, otherwise strings."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ParameterError(f"expected NAME=VALUE, got {item!r}")
        try:
            value: Any = int(text)
        except ValueError:
            try:
                value = float(text)
            except ValueError:
                value = text
        out[name] = value
    return out


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def cmd_model(args: argparse.Namespace) -> int:
    import numpy as np

    from flexlink.control.laws import satisfies_a2
    from flexlink.model.arm import ArmModel, ArmParameters

    params = ArmParameters.from_values(**parse_assignments(args.assignments))
    m = ArmModel(params)
    K = np.zeros((m.n, m.n))
    K[1:, 1:] = m.K_ff
    a2 = satisfies_a2(m.b, PAPER["b_min"], PAPER["b_max"])
    data = {
        "params": params.__dict__,
        "lambda": m.lam,
        "omega_clamped": m.omega_clamped,
        "omega_free": m.omega_free,
        "I_t": m.I_t,
        "M_r_star": m.M_r_star,
        "b": m.b,
        "M": m.mass_matrix(np.zeros(m.n)),
        "K": K,
        "a2_paper_band": a2,
    }
    if args.json:
        print(json.dumps({k: _jsonable(v) for k, v in data.items()}))
        return 0
    print("arm: " + ", ".join(f"{k}={v:g}" for k, v in params.__dict__.items()))
    print(f"{'mode':>4} {'lambda':>10} {'clamped rad/s':>14} {'Hz':>8} {'free rad/s':>11} {'Hz':>8}")
    for i, (lam, wc, wf) in enumerate(zip(m.lam, m.omega_clamped, m.omega_free, strict=True), 1):
        print(f"{i:>4} {lam:10.6f} {wc:14.4f} {wc / (2 * math.pi):8.3f} {wf:11.4f} {wf / (2 * math.pi):8.3f}")
    print(
        f"I_t = {m.I_t:.6g} kg m^2, M_r* = {m.M_r_star:.6g} kg m^2, "
        f"b = 1/M_r* = {m.b:.6g} 1/(kg m^2) (eq. 12)"
    )
    verdict = "contains" if a2 else "does NOT contain"
    print(
        f"the paper's [b_min, b_max] = [{PAPER['b_min']:g}, {PAPER['b_max']:g}] {verdict} b "
        "(assumption A2, eq. 23)"
    )
    return 0


def _sim_progress(status: StatusLine, label: str, duration: float) -> Callable[[float], None]:
    start = time.monotonic()

    def show(t: float) -> None:
        wall = time.monotonic() - start
        status.show(f"{label}: sim time {eta_text(t, duration, t / wall if t > 0 and wall > 0 else None)}")

    return show


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from flexlink.metrics import print_table
    from flexlink.sim import SIM_PARAMS, run

    values = parse_assignments(args.assignments)
    if args.duration is not None:
        values["duration"] = args.duration
    if args.compare:
        runs = [(law, "default") for law in LAWS] + [("robust_adrc", "paper")]
    else:
        runs = [(args.law, args.preset)]
    status = StatusLine("simulate")
    duration = float(values.get("duration", next(p.default for p in SIM_PARAMS if p.name == "duration")))
    results = {}
    for law, preset in runs:
        label = f"{law}, {preset} set" if args.compare else law
        show = _sim_progress(status, label, duration) if status.active else None
        results[label] = run(law, preset, progress=show, **values)
    status.clear()
    if args.json:
        out = [
            {
                "law": r.config.law,
                "preset": r.config.preset,
                "metrics": r.metrics(),
                "estimation": r.estimation(),
                "saturated_fraction": float(np.mean(r.saturated)),
            }
            for r in results.values()
        ]
        print(json.dumps(out[0] if len(out) == 1 else {"runs": out}, default=_jsonable))
        return 0
    first = next(iter(results.values()))
    print(
        f"default experiment: {first.config.trajectory['profile']} {first.config.trajectory['q0']:g} -> "
        f"{first.config.trajectory['q1']:.4g} rad, {first.config.sim['duration']:g} s at "
        f"{1 / first.config.sim['h']:g} Hz; MAE = max |error|, OS and ST (2 % band) of q_r, "
        "SSE = mean |error| "
        "over the last 1 s; modal coordinates in m of tip deflection"
    )
    rows = {name: r.metrics() for name, r in results.items()}
    if args.compare:
        rows.update({"paper Table V, robust ADRC": reproduce.PAPER["V"]["robust_adrc"],
                     "paper Table V, trad. ADRC": reproduce.PAPER["V"]["ladrc"]})
    print_table(rows)
    return 0


def _reproducible(name: str) -> str:
    """One WHAT of ``flexlink reproduce`` (a type, not choices: argparse checks an empty list of a nargs="*"
    positional against its choices, which then had to list [] among them)."""
    if name not in reproduce.WHAT:
        raise argparse.ArgumentTypeError(f"unknown {name!r}; known: {', '.join(reproduce.WHAT)}")
    return name


def cmd_reproduce(args: argparse.Namespace) -> int:
    status = StatusLine("reproduce")
    rep = reproduce.reproduce(args.what, jobs=args.jobs, graph=not args.no_graph,
                              progress=status.show if status.active else None)
    status.clear()
    if args.json:
        print("\n".join(rep.json_lines()))
    else:
        for title, header, rows in rep.tables():
            print(reproduce.text_table(title, header, rows))
        verdicts = rep.verdicts()
        print(reproduce.text_table("Verdicts", ["verdict", "claim", "source", "evidence"],
                                   [[v.verdict, v.claim, v.source, v.evidence] for v in verdicts]))
        print(f"{len(rep.runs)} simulated runs, {len(rep.graph)} graph runs, {rep.seconds:.0f} s")
    if args.report:
        report = reproduce.write_report(rep, args.report)
        print(f"report: {report}", file=sys.stderr)
    return 0  # a report: the verdicts are in the output, not in the exit code


def cmd_stability(args: argparse.Namespace) -> int:
    from flexlink.control.stability import certify
    from flexlink.sim import RunConfig

    config = RunConfig.from_values(args.law, args.preset, **parse_assignments(args.assignments))
    certificate = certify(config, args.delay)
    print(json.dumps(certificate.to_json()) if args.json else certificate.table())
    return 0 if certificate.stable else UNSTABLE  # a script can gate on the verdict


def cmd_run(args: argparse.Namespace) -> int:
    from flexlink.ros.launcher import resolve_executable

    path = resolve_executable(args.package, args.executable)
    os.execv(path, [str(path), *args.args])  # replaces this process, as ros2 run does
    return 1  # pragma: no cover - execv does not return


def cmd_launch(args: argparse.Namespace) -> int:
    from flexlink.ros.launcher import Launch, load_graph

    # SIGINT and SIGTERM (a supervisor, `kill`) stop the nodes and close the bag alike (main's handlers)
    graph = load_graph(args.graph)
    mode = args.mode or graph.modes[0]
    monitor = recorder = None
    extra, env, tap = {}, {}, None
    status = StatusLine("launch")
    simulated = any(n.name == graph.plant and n.package == "flexlink_sim" for n in graph.nodes)
    # the per-sample topics its observers read reach them through shared memory (flexlink.tap): a DDS
    # reader in another process would cost the loop a delivery each sample; the progress line's simulated
    # time is the newest joint_states stamp there (no DDS reader that a short run ends before discovering)
    tapped: dict[str, str] = {}
    if args.record is not None or args.view:
        from flexlink.bag import GRAPH_TOPICS, plant_topics
        from flexlink.ros.tap import RECORDED_ROLES, TAPPED_ROLES, tapped_topics

        tapped = tapped_topics(plant_topics(simulated) if args.record is not None else GRAPH_TOPICS,
                               RECORDED_ROLES if args.record is not None else TAPPED_ROLES)
    if status.active and mode == "lockstep" and simulated:
        tapped.setdefault(PROGRESS_TOPIC, "sensor_msgs/msg/JointState")
    if tapped:
        from flexlink.tap import TAP_ENV, create

        tap = create(tapped)
        env[TAP_ENV] = str(tap)
    if args.metrics:
        from flexlink.ros.monitor import RunMonitor

        monitor = RunMonitor()  # subscribes before the nodes start, so the plant sees it when it waits
    if args.record is not None:
        from flexlink.bag import SYSTEM_TOPICS
        from flexlink.ros.recorder import Recorder

        topics = {**plant_topics(simulated), **SYSTEM_TOPICS}
        recorder = Recorder(args.record, topics, compress=args.compress, gate=True, tap=tap)
    if args.view:  # a process of its own, niced: it yields the CPU to the loop (flexlink view)
        extra["view"] = [sys.executable, "-m", "flexlink", "view", "--host", args.view_host,
                         "--port", str(args.view_port), "--magnification", repr(args.magnification),
                         "--plant", graph.plant]
    ticker = None
    try:
        observers = int(monitor is not None) + int(recorder is not None)
        clock_observers = int(simulated and recorder is not None and recorder.hears_over_dds("/clock"))
        only = [n for n in (args.only or "").split(",") if n]
        ticker = _launch_progress(status, args.duration, tap if mode == "lockstep" and simulated else None)
        with Launch(graph, mode, args.duration, observers=observers, clock_observers=clock_observers,
                    layout=args.layout, only=only,
                    extra=extra, env=env, out=status.wrap(sys.stdout)) as launch:
            result = launch.wait(timeout=args.timeout)
        ticker.stop()
        if recorder is not None:
            _close_recording(recorder, mode)
            recorder = None
        if result.returncode != 0:
            print(f"flexlink launch: {result.message}", file=sys.stderr)
            return result.returncode
        if monitor is not None:
            monitor.settle()
            table, counts = monitor.table()
            if args.json:
                print(
                    json.dumps(
                        {"graph": graph.source.stem, "mode": mode, "metrics": table, "samples": counts},
                        default=_jsonable,
                    )
                )
            else:
                print(
                    f"\nreceived {counts['joint_states']} joint_states, {counts['reference']} reference, "
                    f"{counts['aligned']} aligned by stamp"
                )
                if table:
                    from flexlink.metrics import print_table

                    print_table({f"{graph.source.stem} ({mode})": table})
        return 0
    except KeyboardInterrupt:
        if ticker is not None:
            ticker.stop()  # the status line off before the message
        print("flexlink launch: interrupted, nodes stopped", file=sys.stderr)
        return 130
    finally:
        if tap is not None:
            tap.unlink(missing_ok=True)
        if recorder is not None:  # a node died or Ctrl-C: the bag is still closed properly
            _close_recording(recorder, mode)
        if monitor is not None:
            monitor.close()
        if ticker is not None:
            ticker.stop()


def _launch_progress(status: StatusLine, duration: float | None, tap: Path | None) -> Ticker:
    """On a terminal: simulated time (a lockstep run: the newest state's stamp in the launch's ``tap``) or
    wall time, real-time factor and ETA of the run."""
    if not status.active:
        return Ticker(status, None)
    start = time.monotonic()
    if tap is None:
        return Ticker(status, lambda: "wall time " + eta_text(time.monotonic() - start, duration, 1.0))
    from flexlink.tap import Tap

    reader = Tap(tap)
    states = reader.streams[PROGRESS_TOPIC]
    first: list[tuple[float, float]] = []  # (wall, sim) time of the first state seen

    def tick() -> str:
        now = time.monotonic()
        newest = states.newest()
        if newest is None:
            return "waiting for the graph to connect"
        t = newest.stamp_ns * 1e-9
        first[:] = first or [(now, t)]
        rate = (t - first[0][1]) / (now - first[0][0]) if now > first[0][0] else None
        return "sim time " + eta_text(t, duration, rate)

    return Ticker(status, tick, on_stop=reader.close)


def _close_recording(recorder: Any, mode: str | None = None) -> None:
    """Close the bag and print, per topic, what arrived against one message per sample (see recorder); what
    "missing" means depends on the run's ``mode`` (None: a recording of whatever runs)."""
    recorder.settle()
    recorder.close()
    print(f"\nrecorded {recorder.path}:", file=sys.stderr)
    missing = 0
    for topic, received, expected in recorder.loss_report():
        short = max(0, expected - received) if expected is not None else 0
        missing += short
        versus = f" of {expected} expected, {short} missing" if expected is not None else ""
        print(f"  {topic:<28} {received:>8}{versus}", file=sys.stderr)
    meaning = {"lockstep": "every sample is answered in lockstep: any missing one was lost",
               "realtime": "in realtime, samples the loop did not answer in time count too (the plant's "
                           "summary counts its missed deadlines)"}.get(
        mode or "", "exact in lockstep; in realtime, samples the loop did not answer count too")
    print(f"  missing in total: {missing} (one message per sample expected: {meaning})", file=sys.stderr)


def cmd_bag(args: argparse.Namespace) -> int:
    if args.action == "info":
        return _bag_info(args.bag, args.recover)
    if args.action == "record":
        return _bag_record(args)
    from flexlink.ros.player import play

    view = _start_view(args, subscribe=False, topics=_bag_topics(args.bag)) if args.view else None
    try:
        return play(args.bag, rate=args.rate, topics=args.topics, start=args.start, loop=args.loop,
                    clock=args.clock, view=view)
    finally:
        if view is not None:
            _stop_view(view)


def _bag_topics(path: str) -> dict[str, str]:
    from flexlink.bag import open_reader

    reader = open_reader(path)
    try:
        return {c.topic: c.msgtype for c in reader.connections}
    finally:
        reader.close()


def _view_options(parser: argparse.ArgumentParser, flag: bool) -> None:
    """The live view's options; ``flag`` adds --view (launch, bag play), else they are the command's own."""
    prefix = "--view-" if flag else "--"
    if flag:
        parser.add_argument("--view", action="store_true",
                            help="serve the topics and the arm's 3D scene to Foxglove (see flexlink view)")
    parser.add_argument(f"{prefix}host", dest="view_host", default="127.0.0.1",
                        help="address to serve on (default 127.0.0.1: this machine only; 0.0.0.0: any)")
    parser.add_argument(f"{prefix}port", dest="view_port", type=_port, default=8765,
                        help="WebSocket port (default 8765, the Foxglove app's default; 0: any free port)")
    parser.add_argument("--magnification", type=_gt0, default=20.0,
                        help="drawn deflection over true deflection (default 20: millimetres on a 1 m link)")


def _start_view(args: argparse.Namespace, subscribe: bool, topics: dict[str, str] | None = None,
                plant: str = "plant", namespace: str = "", tap: str | None = None) -> Any:
    from flexlink.bag import GRAPH_TOPICS, SYSTEM_TOPICS
    from flexlink.ros.view import LiveView

    view = LiveView(topics if topics is not None else {**GRAPH_TOPICS, **SYSTEM_TOPICS}, host=args.view_host,
                    port=args.view_port, magnification=args.magnification, namespace=namespace, plant=plant,
                    scene_rate=getattr(args, "scene_rate", 30.0), subscribe=subscribe, tap=tap)
    print(f"live view: {view.url} (Foxglove app: Open connection > Foxglove WebSocket > {view.url})",
          file=sys.stderr, flush=True)
    return view


def _stop_view(view: Any) -> None:
    lost = f", {view.tap_lost} tapped samples lost (the view fell behind)" if view.tap_lost else ""
    print(f"live view: {view.forwarded} messages forwarded, {view.frames} scene frames{lost}",
          file=sys.stderr)
    view.close()


def _yield_cpu(nice: int) -> None:
    """Run this process (its threads yet to start inherit it) only on CPU the others leave: SCHED_IDLE where
    the kernel has it, else ``nice``."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(nice)


def cmd_view(args: argparse.Namespace) -> int:
    from flexlink.ros.view import VIEW_NICE
    from flexlink.tap import TAP_ENV

    _yield_cpu(VIEW_NICE)  # forwarding is for eyes: the loop's processes come first when the CPU is short
    # started by `launch --view`: the loop topics come from the launch's tap (flexlink.ros.tap)
    view = _start_view(args, subscribe=True, plant=args.plant, namespace=args.namespace,
                       tap=os.environ.get(TAP_ENV) or None)
    try:
        end = None if args.duration is None else time.monotonic() + args.duration
        while end is None or time.monotonic() < end:
            time.sleep(0.2)  # serving happens on the view's threads; this only waits for Ctrl-C or the end
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        _stop_view(view)


def _bag_info(path: str, recover_to: str | None) -> int:
    from pathlib import Path

    import yaml

    from flexlink import bag

    root = Path(path)
    if not root.exists():
        raise ParameterError(f"{path}: no such bag")
    if (root / "metadata.yaml").exists() and recover_to is None:
        reader = bag.open_reader(root)
        try:
            meta = yaml.safe_load((root / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
            compression = meta.get("compression_format") or "none"
            print(
                f"bag:       {root}\nstorage:   {meta['storage_identifier']} (rosbag2 version "
                f"{meta['version']}, compression {compression})"
            )
            start = reader.start_time * 1e-9
            utc = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(start))
            # rosbag2's timestamps are receive times: wall clock, also for a lockstep run, whose simulated
            # time is in the message stamps (flexlink analyze)
            print(f"recorded:  {reader.duration * 1e-9:.3f} s of wall-clock receive time, from {utc} UTC "
                  f"({start:.6f} s since the epoch)")
            print(f"messages:  {reader.message_count}")
            for conn in sorted(reader.connections, key=lambda c: c.topic):
                print(f"  {conn.topic:<28} {conn.msgcount:>8}  {conn.msgtype}")
        finally:
            reader.close()
        return 0
    files = sorted(root.glob("*.mcap")) if root.is_dir() else []
    if not files:
        raise ParameterError(f"{path}: not a bag (no metadata.yaml and no .mcap file)")
    if recover_to is not None:
        scan = bag.recover(root, recover_to)
        print(f"recovered {sum(scan.messages.values())} messages into {recover_to}")
    else:
        scan = bag.scan_mcap(files[0])
    why = ("read record by record, as asked (--recover)" if (root / "metadata.yaml").exists()
           else "no metadata.yaml: the recorder did not close it (killed?)")
    print(f"bag:       {root}: {why}")
    state = "complete" if scan.stopped is None else f"then {scan.stopped}: the data after it is skipped"
    print(f"readable:  {scan.chunks} complete chunks, {sum(scan.messages.values())} messages ({state})")
    if scan.first_ns is not None and scan.last_ns is not None:
        print(
            f"time:      {scan.first_ns * 1e-9:.6f} .. {scan.last_ns * 1e-9:.6f} "
            f"({(scan.last_ns - scan.first_ns) * 1e-9:.3f} s)"
        )
    for topic, n in sorted(scan.messages.items()):
        print(f"  {topic:<28} {n:>8}  {scan.types.get(topic, '')}")
    if recover_to is None:
        print(f"recover with: flexlink bag info {path} --recover NEW_BAG")
    return 0


def _bag_record(args: argparse.Namespace) -> int:
    import signal
    import threading

    from flexlink.bag import GRAPH_TOPICS, SYSTEM_TOPICS
    from flexlink.ros.recorder import Recorder

    known = {**GRAPH_TOPICS, **SYSTEM_TOPICS}
    if args.all:
        topics = known
    else:
        # absolute names as ros2 bag record takes them (/torque_command), or the graph's relative ones
        names = {**{"/" + t.lstrip("/"): t for t in known}, **{t: t for t in known}}
        unknown = [t for t in args.topics if t not in names]
        if not args.topics or unknown:
            raise ParameterError(
                f"bag record: name topics from {', '.join('/' + t.lstrip('/') for t in known)} or use --all"
                + (f" (unknown: {', '.join(unknown)})" if unknown else "")
            )
        topics = {names[t]: known[names[t]] for t in args.topics}
    out = args.output or time.strftime("bags/%Y%m%d-%H%M%S_record")
    recorder = Recorder(out, topics, compress=args.compress)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"recording {len(topics)} topics to {out}; Ctrl-C stops", file=sys.stderr)
    stop.wait(args.duration)
    _close_recording(recorder)
    return 0


def cmd_param(args: argparse.Namespace) -> int:
    from flexlink.ros import param_client

    if args.action in ("get", "set", "describe") and args.name is None:
        raise ParameterError(f"param {args.action}: needs a parameter NAME")
    if args.action == "load" and args.name is None:
        raise ParameterError("param load: needs a parameter FILE (YAML, as param dump writes)")
    if args.action == "set" and args.value is None:
        raise ParameterError("param set: needs a VALUE")
    return param_client.run(args.action, args.node, args.name, args.value, args.timeout, sys.stdout)


def cmd_topic(args: argparse.Namespace) -> int:
    from flexlink.ros import introspect as ti

    out, spin = sys.stdout, args.spin_time
    if args.action == "list":
        return ti.topic_list(out, args.show_types, spin)
    if args.action == "info":
        return ti.topic_info(out, args.topic, args.verbose, spin)
    if args.action == "echo":
        return ti.topic_echo(out, args.topic, args.type, args.once, args.times, args.field,
                             args.qos_reliability, args.timeout, spin)
    if args.action in ("hz", "bw"):
        ti.topic_rate(out, args.topic, args.action, args.window, args.duration, args.type,
                      args.qos_reliability, spin)
        return 0
    return ti.topic_pub(out, args.topic, args.type, args.values, args.rate, args.once, args.times,
                        args.qos_reliability, spin)


def cmd_node(args: argparse.Namespace) -> int:
    from flexlink.ros import introspect as ti

    if args.action == "list":
        return ti.node_list(sys.stdout, args.spin_time)
    return ti.node_info(sys.stdout, args.node, args.spin_time)


def cmd_bridge(args: argparse.Namespace) -> int:
    from flexlink.ros import bridge_client

    return bridge_client.call(args.action, args.bridge, args.timeout, sys.stdout)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="flexlink", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run one node executable, as ros2 run (PKG EXE [--ros-args ...])")
    p.add_argument("package")
    p.add_argument("executable")
    p.add_argument("args", nargs=argparse.REMAINDER, help="passed on, e.g. --ros-args -p Ks:=0.02")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("launch", help="start a node graph (its containers, or one process per node)")
    p.add_argument("graph", help="graph file, or the name of an installed graph (e.g. sim_robust_adrc)")
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        help="timing (default: the graph's first mode: lockstep for sim graphs, realtime for hardware ones)",
    )
    p.add_argument("--duration", type=_gt0, help="simulated (lockstep) or wall (realtime) seconds to run")
    p.add_argument(
        "--record",
        metavar="DIR",
        help="record every graph topic, /parameter_events and /rosout to the new bag DIR",
    )
    p.add_argument("--compress", action="store_true", help="with --record: zstd-compress the MCAP chunks")
    p.add_argument("--metrics", action="store_true", help="collect joint_states/reference, print Table V")
    p.add_argument("--json", action="store_true", help="with --metrics: print them as one JSON object")
    p.add_argument("--timeout", type=_gt0, help="give up after this many wall seconds")
    p.add_argument(
        "--layout",
        choices=LAYOUTS,
        default="graph",
        help="graph: the graph file's containers (default); processes: one process per node",
    )
    p.add_argument(
        "--only",
        metavar="NODES",
        help="start only these nodes (comma-separated), the others running on another host on the same "
        "ROS_DOMAIN_ID: the rig PC --only hardware_bridge, the control PC --only eso,controller,trajectory",
    )
    _view_options(p, flag=True)
    p.set_defaults(func=cmd_launch)

    p = sub.add_parser("bag", help="record, play or inspect rosbag2 (MCAP) bags, as ros2 bag")
    bag_sub = p.add_subparsers(dest="action", required=True)
    q = bag_sub.add_parser("record", help="record graph topics until Ctrl-C (or --duration)")
    q.add_argument("topics", nargs="*", help="topics to record (relative names, e.g. joint_states)")
    q.add_argument("--all", action="store_true", help="every graph topic, /parameter_events and /rosout")
    q.add_argument("-o", "--output", help="bag directory to create (default bags/<date-time>_record)")
    q.add_argument("--duration", type=_gt0, help="stop after this many wall seconds")
    q.add_argument("--compress", action="store_true", help="zstd-compress the MCAP chunks")
    q = bag_sub.add_parser("info", help="what a bag holds; recovers the readable part of an unclosed bag")
    q.add_argument("bag")
    q.add_argument("--recover", metavar="NEW_BAG", help="write the readable messages to a new closed bag")
    q = bag_sub.add_parser("play", help="republish a bag's serialized messages with their original spacing")
    q.add_argument("bag")
    q.add_argument("--rate", type=_gt0, default=1.0, help="speed factor (default 1)")
    q.add_argument("--topics", nargs="+", help="only these topics")
    q.add_argument("--start", type=_ge0, default=0.0, help="skip the first S seconds")
    q.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C")
    q.add_argument("--clock", action="store_true", help="publish /clock from the bag's time")
    _view_options(q, flag=True)
    p.set_defaults(func=cmd_bag)

    p = sub.add_parser("view", help="serve the running graph's topics and a 3D scene of the arm to Foxglove")
    _view_options(p, flag=False)
    p.add_argument("--scene-rate", type=_gt0, default=30.0, help="scene frames per second (default 30)")
    p.add_argument("--plant", default="plant", help="the node whose arm parameters draw the scene")
    p.add_argument("--namespace", default="", help="the graph's namespace, e.g. /arm1")
    p.add_argument("--duration", type=_gt0, help="stop after this many s (default: until Ctrl-C)")
    p.set_defaults(func=cmd_view)

    register_analyze(sub)

    p = sub.add_parser("param", help="list, get, set, describe, dump, load parameters, as ros2 param")
    p.add_argument("action", choices=("list", "get", "set", "describe", "dump", "load"))
    p.add_argument("node", help="node name, e.g. /controller")
    p.add_argument("name", nargs="?", help="the parameter (get, set, describe) or the file (load)")
    p.add_argument("value", nargs="?", help="parsed as YAML, as ros2 param set does (1 int, 1.0 double)")
    p.add_argument("--timeout", type=_gt0, default=5.0, help="seconds to wait for the node (default 5)")
    p.set_defaults(func=cmd_param)

    p = sub.add_parser("bridge", help="arm, disarm or reset the hardware bridge (its services)")
    p.add_argument("action", choices=("arm", "disarm", "reset"))
    p.add_argument("--bridge", default="hardware_bridge", help="node name, e.g. /arm1/hardware_bridge")
    p.add_argument("--timeout", type=_gt0, default=5.0, help="seconds to wait for the bridge (default 5)")
    p.set_defaults(func=cmd_bridge)

    p = sub.add_parser("model", help="modal data of the configured arm")
    p.add_argument(
        "assignments",
        nargs="*",
        metavar="NAME=VALUE",
        help="arm parameters: I_M, L, rho, EI, Mc, Ic, rc, modes, zeta (default: Table I)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_model)

    p = sub.add_parser("simulate", help="batch closed loop without ROS")
    _loop_arguments(p, "any arm, ESO, law, trajectory or run parameter, e.g. Ks=0.02 Mc=0.5 noise_std=1e-4")
    p.add_argument("--duration", type=_gt0, help="simulated time [s] (default 10)")
    p.add_argument(
        "--compare",
        action="store_true",
        help="run the three laws and robust ADRC with the paper's set, next to the paper's Table V",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_simulate)

    _topic_parser(sub)
    _node_parser(sub)

    p = sub.add_parser("reproduce", help="the paper's Tables II-VI, Figs. 3-8 and 12 next to ours, verdicts")
    p.add_argument("what", nargs="*", type=_reproducible, metavar="WHAT",
                   help=f"what to reproduce, among {', '.join(reproduce.WHAT)} (default: all)")
    p.add_argument("--report", type=Path, metavar="DIR", help="write DIR/report.md, the tables and figures")
    p.add_argument("--json", action="store_true", help="one JSON object per run, paper value and verdict")
    p.add_argument("--jobs", type=_positive_int, help="processes for the simulated runs (default: the CPUs)")
    p.add_argument("--no-graph", action="store_true",
                   help="leave out the runs through the node graph (the Table V lockstep check, Fig. 12)")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("stability", help="closed-loop stability certificate of the linearised sampled loop",
                       epilog=f"exit status: 0 stable, {UNSTABLE} unstable, 2 refused input")
    _loop_arguments(p, "any arm, ESO or law parameter, and h, as for simulate, e.g. kf=20 zeta=0.03 phi=0.05")
    p.add_argument(
        "--delay", type=int, default=0, help="extra samples of computation delay (0: the batch loop's timing)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=cmd_stability)
    return parser


def _topic_parser(sub: Any) -> None:
    p = sub.add_parser("topic", help="the running graph's topics, as ros2 topic (list info echo hz bw pub)")
    actions = p.add_subparsers(dest="action", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--spin-time", type=_gt0, default=5.0, help="s to wait for discovery (default 5)")
    qos = argparse.ArgumentParser(add_help=False)
    qos.add_argument("--qos-reliability", choices=("reliable", "best_effort"), default="reliable")
    a = actions.add_parser("list", parents=[common], help="the topics and (-t) their types")
    a.add_argument("-t", "--show-types", action="store_true")
    a = actions.add_parser("info", parents=[common], help="type, publishers and subscriptions of a topic")
    a.add_argument("topic")
    a.add_argument("-v", "--verbose", action="store_true", help="each endpoint: node, QoS")
    a = actions.add_parser("echo", parents=[common, qos], help="print the messages as YAML")
    a.add_argument("topic")
    a.add_argument("type", nargs="?", help="pkg/msg/Name (default: the type the publishers offer)")
    a.add_argument("--once", action="store_true", help="one message, then exit")
    a.add_argument("--times", type=_positive_int, default=0, help="this many messages, then exit")
    a.add_argument("--field", help="print only this field, e.g. position or header.stamp")
    a.add_argument("--timeout", type=_gt0, help="with --once/--times: give up after this many s (exit 2)")
    for action, text in (("hz", "receive rate"), ("bw", "bandwidth")):
        a = actions.add_parser(action, parents=[common, qos], help=f"{text} over a window, each second")
        a.add_argument("topic")
        a.add_argument("type", nargs="?", help="pkg/msg/Name (default: the type the publishers offer)")
        a.add_argument("-w", "--window", type=_positive_int, default=10000, help="messages (default 10000)")
        a.add_argument("--duration", type=_gt0, help="stop after this many s and print the last figures")
    a = actions.add_parser("pub", parents=[common, qos], help="publish a message from YAML")
    a.add_argument("topic")
    a.add_argument("type", help="pkg/msg/Name, e.g. std_msgs/msg/Float64")
    a.add_argument("values", nargs="?", default="", help="YAML, e.g. '{data: 0.5}'")
    a.add_argument("-r", "--rate", type=_gt0, default=1.0, help="Hz (default 1)")
    a.add_argument("-1", "--once", action="store_true", help="one message, then exit")
    a.add_argument("-t", "--times", type=_positive_int, default=0, help="this many messages, then exit")
    p.set_defaults(func=cmd_topic)


def _node_parser(sub: Any) -> None:
    p = sub.add_parser("node", help="nodes of the running graph, as ros2 node (list, info)")
    actions = p.add_subparsers(dest="action", required=True)
    for action, text in (("list", "the nodes"), ("info", "a node's publishers, subscribers and services")):
        a = actions.add_parser(action, help=text)
        a.add_argument("--spin-time", type=_gt0, default=5.0, help="s to wait for discovery (default 5)")
        if action == "info":
            a.add_argument("node", help="node name, e.g. /controller")
    p.set_defaults(func=cmd_node)


class _Parser(argparse.ArgumentParser):
    """Refusals on one line (argparse prints its usage first): what, why, and where the help is."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _real(minimum: float, strict: bool) -> Callable[[str], float]:
    """An argparse type: a finite number above ``minimum`` (``strict``) or at least it; refused at parse
    time, so a bad value stops the command before it starts anything."""

    def number(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or value < minimum or (strict and value == minimum):
            raise argparse.ArgumentTypeError(f"must be finite and {'>' if strict else '>='} {minimum:g}, "
                                             f"got {text}")
        return value

    return number


_gt0 = _real(0.0, strict=True)  # durations, timeouts, rates, factors
_ge0 = _real(0.0, strict=False)


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be in 0..65535 (0: any free port), got {value}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _loop_arguments(p: argparse.ArgumentParser, assignments: str) -> None:
    """--law, --preset and NAME=VALUE: the closed loop as flexlink.sim.RunConfig.from_values takes it."""
    p.add_argument("--law", choices=LAWS, default="robust_adrc")
    p.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="default",
        help="parameter set: 'default' (designed for the modelled arm), 'paper' (Section 4) or "
        "'paper_experiment' (Section 5)",
    )
    p.add_argument("assignments", nargs="*", metavar="NAME=VALUE", help=assignments)


def main(argv: Sequence[str] | None = None) -> int:
    # SIGINT and SIGTERM raise KeyboardInterrupt whatever was inherited (a background job of a script
    # starts with SIGINT ignored): every command stops on either (flexlink.proc)
    install_signal_handlers()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("flexlink: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `flexlink bag info B | head`: the reader left; no traceback, as other tools
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit flush must not raise again
        return 141
    except (ParameterError, InputError) as exc:
        print(f"flexlink: error: {exc}", file=sys.stderr)
        return 2
    except FlexlinkError as exc:
        print(f"flexlink: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

"""The commands that run or record a graph: `run`, `launch`, `bag`, `view`."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from flexlink.cli.args import ge0, gt0, jsonable, port
from flexlink.errors import ParameterError
from flexlink.progress import StatusLine, Ticker, eta_text
from flexlink.ros.tools.launcher import LAYOUTS

PROGRESS_TOPIC = "/joint_states"  # the tapped stream a lockstep launch's progress line reads


def cmd_run(args: argparse.Namespace) -> int:
    from flexlink.ros.tools.launcher import resolve_executable

    path = resolve_executable(args.package, args.executable)
    os.execv(path, [str(path), *args.args])  # replaces this process, as ros2 run does
    return 1  # pragma: no cover - execv does not return


def cmd_launch(args: argparse.Namespace) -> int:
    from flexlink.ros.tools.launcher import Launch, load_graph, with_params_files

    # SIGINT and SIGTERM (a supervisor, `kill`) stop the nodes and close the bag alike (main's handlers)
    graph = with_params_files(load_graph(args.graph), args.params_file)
    mode = args.mode or graph.modes[0]
    monitor = recorder = None
    extra, env, tap = {}, {}, None
    status = StatusLine("launch")
    simulated = any(n.name == graph.plant and n.package == "flexlink_sim" for n in graph.nodes)
    only = [n for n in (args.only or "").split(",") if n]
    # the per-sample topics its observers read reach them through shared memory (flexlink.tap): a DDS
    # reader in another process would cost the loop a delivery each sample; the progress line's simulated
    # time is the newest joint_states stamp there (no DDS reader that a short run ends before discovering).
    # Only what this launch's nodes publish: with --only, another host's topics come over DDS
    tapped: dict[str, str] = {}
    if args.record is not None or args.view or args.metrics:
        from flexlink.bag import GRAPH_TOPICS, PUBLISHED_BY, plant_topics
        from flexlink.ros.tap import RECORDED_ROLES, TAPPED_ROLES, tapped_topics

        here = {role for n in graph.nodes if not only or n.name in only
                for role in PUBLISHED_BY.get(n.executable, ())}
        roles = RECORDED_ROLES if args.record is not None else TAPPED_ROLES
        tapped = tapped_topics(plant_topics(simulated) if args.record is not None else GRAPH_TOPICS,
                               [r for r in roles if r in here])
    if status.active and mode == "lockstep" and simulated:
        tapped.setdefault(PROGRESS_TOPIC, "sensor_msgs/msg/JointState")
    if tapped:
        from flexlink.tap import TAP_ENV, create

        tap = create(tapped)
        env[TAP_ENV] = str(tap)
    if args.metrics:
        from flexlink.ros.tools.monitor import RunMonitor, TapMonitor

        if {"/joint_states", "/reference"} <= set(tapped):
            monitor = TapMonitor(str(tap), "/joint_states", "/reference")
        else:  # subscribes before the nodes start, so the plant sees it when it waits
            monitor = RunMonitor()
    if args.record is not None:
        from flexlink.bag import SYSTEM_TOPICS
        from flexlink.ros.tools.recorder import Recorder

        topics = {**plant_topics(simulated), **SYSTEM_TOPICS}
        recorder = Recorder(args.record, topics, compress=args.compress, gate=True, tap=tap)
    if args.view:  # a process of its own, niced: it yields the CPU to the loop (flexlink view)
        extra["view"] = [sys.executable, "-m", "flexlink", "view", "--host", args.view_host,
                         "--port", str(args.view_port), "--magnification", repr(args.magnification),
                         "--plant", graph.plant]
    ticker = None
    try:
        observers = (monitor.observers if monitor is not None else 0) + int(recorder is not None)
        clock_observers = int(simulated and recorder is not None and recorder.hears_over_dds("/clock"))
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
            _print_metrics(monitor, graph.source.stem, mode, args.json)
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


def _print_metrics(monitor: Any, graph: str, mode: str, as_json: bool) -> None:
    """``launch --metrics``: the run's Table V metrics from what the run monitor received."""
    monitor.samples.settle()
    table, counts = monitor.samples.table()
    if as_json:
        out = {"graph": graph, "mode": mode, "metrics": table, "samples": counts}
        print(json.dumps(out, default=jsonable))
        return
    print(f"\nreceived {counts['joint_states']} joint_states, {counts['reference']} reference, "
          f"{counts['aligned']} aligned by stamp")
    if table:
        from flexlink.metrics import print_table

        print_table({f"{graph} ({mode})": table})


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


#: Why a recorded topic may have had no message at all
NOTHING = {"/parameter_events": "no parameter was set during the run"}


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
        if not received and expected is None:  # a topic's connection is written with its first message
            versus = f"  ({NOTHING.get(topic, 'nothing arrived')}: not in the bag)"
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
    from flexlink.ros.tools.player import play

    view = _start_view(args, subscribe=False, topics=_bag_topics(args.bag)) if args.view else None
    try:
        return play(args.bag, rate=args.rate, topics=args.topics, start=args.start, loop=args.loop,
                    clock=args.clock, view=view, stamps=args.stamps)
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
    parser.add_argument(f"{prefix}port", dest="view_port", type=port, default=8765,
                        help="WebSocket port (default 8765, the Foxglove app's default; 0: any free port)")
    parser.add_argument("--magnification", type=gt0, default=20.0,
                        help="drawn deflection over true deflection (default 20: millimetres on a 1 m link)")


def _start_view(args: argparse.Namespace, subscribe: bool, topics: dict[str, str] | None = None,
                plant: str = "plant", namespace: str = "", tap: str | None = None) -> Any:
    from flexlink.bag import GRAPH_TOPICS, SYSTEM_TOPICS
    from flexlink.ros.tools.view import LiveView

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
    from flexlink.ros.tools.view import VIEW_NICE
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
    from flexlink.ros.tools.recorder import Recorder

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


def add_run(sub: Any) -> None:
    p = sub.add_parser("run", help="run one node executable, as ros2 run (PKG EXE [--ros-args ...])")
    p.add_argument("package")
    p.add_argument("executable")
    p.add_argument("args", nargs=argparse.REMAINDER, help="passed on, e.g. --ros-args -p Ks:=0.02")
    p.set_defaults(func=cmd_run)


def add_launch(sub: Any) -> None:
    p = sub.add_parser("launch", help="start a node graph (its containers, or one process per node)")
    p.add_argument("graph", help="graph file, or the name of an installed graph (e.g. sim_robust_adrc)")
    p.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        help="timing (default: the graph's first mode: lockstep for sim graphs, realtime for hardware ones)",
    )
    p.add_argument("--duration", type=gt0, help="simulated (lockstep) or wall (realtime) seconds to run")
    p.add_argument("--params-file", action="append", default=[], metavar="FILE",
                   help="parameters laid over the graph's ({node: {ros__parameters: {...}}}; repeatable, the "
                        "last wins), e.g. the one `flexlink identify --write` gives")
    p.add_argument(
        "--record",
        metavar="DIR",
        help="record every graph topic, /parameter_events and /rosout to the new bag DIR",
    )
    p.add_argument("--compress", action="store_true", help="with --record: zstd-compress the MCAP chunks")
    p.add_argument("--metrics", action="store_true", help="collect joint_states/reference, print Table V")
    p.add_argument("--json", action="store_true", help="with --metrics: print them as one JSON object")
    p.add_argument("--timeout", type=gt0, help="give up after this many wall seconds")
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


def add_bag(sub: Any) -> None:
    p = sub.add_parser("bag", help="record, play or inspect rosbag2 (MCAP) bags, as ros2 bag")
    bag_sub = p.add_subparsers(dest="action", required=True)
    q = bag_sub.add_parser("record", help="record graph topics until Ctrl-C (or --duration)")
    q.add_argument("topics", nargs="*", help="topics to record (relative names, e.g. joint_states)")
    q.add_argument("--all", action="store_true", help="every graph topic, /parameter_events and /rosout")
    q.add_argument("-o", "--output", help="bag directory to create (default bags/<date-time>_record)")
    q.add_argument("--duration", type=gt0, help="stop after this many wall seconds")
    q.add_argument("--compress", action="store_true", help="zstd-compress the MCAP chunks")
    q = bag_sub.add_parser("info", help="what a bag holds; recovers the readable part of an unclosed bag")
    q.add_argument("bag")
    q.add_argument("--recover", metavar="NEW_BAG", help="write the readable messages to a new closed bag")
    q = bag_sub.add_parser("play", help="republish a bag's serialized messages with their original spacing")
    q.add_argument("bag")
    q.add_argument("--rate", type=gt0, default=1.0, help="speed factor (default 1)")
    q.add_argument("--topics", nargs="+", help="only these topics")
    q.add_argument("--start", type=ge0, default=0.0, help="skip the first S seconds")
    q.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C")
    q.add_argument("--clock", action="store_true", help="publish /clock from the bag's time")
    q.add_argument("--stamps", action="store_true",
                   help="pace on the states' stamps (the samples' own time: a lockstep run in simulated "
                        "time), not on the recording's")
    _view_options(q, flag=True)
    p.set_defaults(func=cmd_bag)


def add_view(sub: Any) -> None:
    p = sub.add_parser("view", help="serve the running graph's topics and a 3D scene of the arm to Foxglove")
    _view_options(p, flag=False)
    p.add_argument("--scene-rate", type=gt0, default=30.0, help="scene frames per second (default 30)")
    p.add_argument("--plant", default="plant", help="the node whose arm parameters draw the scene")
    p.add_argument("--namespace", default="", help="the graph's namespace, e.g. /arm1")
    p.add_argument("--duration", type=gt0, help="stop after this many s (default: until Ctrl-C)")
    p.set_defaults(func=cmd_view)

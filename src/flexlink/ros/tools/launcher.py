"""Process launcher for node graphs (what `ros2 launch` would do; launch is not installable here).

A graph file is YAML:

    plant: plant                  # the node that owns time: gets mode/duration, its exit ends the run
    modes: [lockstep, realtime]   # optional: the timing modes the graph supports, first = default
    nodes:
      - {name: plant, package: flexlink_sim, executable: plant}
      - {name: eso, package: flexlink_control, executable: eso, container: control}
      - {name: controller, package: flexlink_control, executable: controller, container: control}
    parameters:                   # ROS 2 params-file format, keyed by node name (or /**)
      controller:
        ros__parameters: {law: robust_adrc}
    containers:                   # optional: the executor thread of a container (flexlink.rt.RT_PARAMS)
      control: {thread_priority: 40, cpu_affinity: "1", lock_memory: true}

A node without ``container`` runs as its own process (`lib/<package>/<executable>` found through the
ament index, as `ros2 run` finds it) with ``--ros-args -r __node:=NAME --params-file FILE``. Nodes with the
same ``container`` run in one process (flexlink.ros.container: one executor, each node keeping its name,
parameters and remaps); layout ``processes`` ignores the containers and runs one process per node. Output
is prefixed with the process's name (the node's, or the container's). The run ends when the process of the
time-owning node exits 0; if any process dies first, the launcher stops the others and reports the node
(inside a container, the node whose callback failed), exit code and last log lines. Ctrl-C (SIGINT) is
forwarded.
"""

from __future__ import annotations

import collections
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

import yaml

from flexlink.errors import FlexlinkError, InputError, ParameterError
from flexlink.params import validate
from flexlink.proc import child_env
from flexlink.rt import RT_PARAMS, RealtimeSettings

MODES = ("lockstep", "realtime")
LAYOUTS = ("graph", "processes")  # the graph file's containers, or one process per node
LOG_TAIL = 20  # lines kept per node for the failure report
STOP_GRACE = 10.0  # s between SIGINT and SIGTERM, and again before SIGKILL


class LaunchError(FlexlinkError):
    """A graph could not be loaded or started, or a node of it died."""


class GraphError(LaunchError, InputError):
    """The graph file, or a package, executable or setting named in it, cannot be used (CLI exit 2)."""


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    args: tuple[str, ...] = ()
    container: str | None = None


@dataclass(frozen=True)
class Graph:
    source: Path
    nodes: tuple[NodeSpec, ...]
    plant: str
    parameters: Mapping[str, Any] = field(default_factory=dict)
    modes: tuple[str, ...] = MODES  # supported timing modes; the first is the default
    containers: Mapping[str, RealtimeSettings] = field(default_factory=dict)  # executor thread settings


def ament_prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", sys.prefix).split(os.pathsep) if p]


def resolve_executable(package: str, executable: str) -> Path:
    """``<prefix>/lib/<package>/<executable>`` of the first ament prefix with the package, as ros2 run."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        raise GraphError(f"package {package!r} not found in the ament index (AMENT_PREFIX_PATH)") from None
    path = prefix / "lib" / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        found = (
            sorted(p.name for p in (prefix / "lib" / package).glob("*")) if (prefix / "lib").exists() else []
        )
        raise GraphError(
            f"no executable {executable!r} in package {package!r} (has: {', '.join(found) or 'none'})"
        )
    return path


def resolve_graph(graph: str) -> Path:
    """A path to a graph file, or the name of a graph installed as ``share/<pkg>/graphs/<name>.yaml``."""
    path = Path(graph)
    if path.suffix in (".yaml", ".yml") or os.sep in graph:
        if not path.is_file():
            raise GraphError(f"graph file {graph!r} does not exist")
        return path
    for prefix in ament_prefixes():
        matches = sorted((prefix / "share").glob(f"*/graphs/{graph}.yaml"))
        if matches:
            return matches[0]
    raise GraphError(
        f"no graph named {graph!r} installed ({', '.join(installed_graphs()) or 'none installed'})"
    )


def installed_graphs() -> list[str]:
    return sorted({p.stem for prefix in ament_prefixes() for p in (prefix / "share").glob("*/graphs/*.yaml")})


def load_graph(graph: str) -> Graph:
    """Parse and check a graph file (see the module docstring); errors name the file and the key."""
    path = resolve_graph(graph)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise GraphError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), list) or not data["nodes"]:
        raise GraphError(f"{path}: needs a non-empty 'nodes' list")
    nodes = []
    for i, entry in enumerate(data["nodes"]):
        missing = [
            k for k in ("name", "package", "executable") if not isinstance(entry, dict) or k not in entry
        ]
        if missing:
            raise GraphError(f"{path}: nodes[{i}] lacks {', '.join(missing)}")
        container = entry.get("container")
        if container is not None and (not isinstance(container, str) or not container):
            raise GraphError(f"{path}: nodes[{i}].container must be a non-empty name, got {container!r}")
        if container is not None and entry.get("args"):
            raise GraphError(f"{path}: nodes[{i}] is in container {container!r} and cannot have 'args'")
        nodes.append(
            NodeSpec(
                str(entry["name"]),
                str(entry["package"]),
                str(entry["executable"]),
                tuple(str(a) for a in entry.get("args", ())),
                container,
            )
        )
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise GraphError(f"{path}: node names must be unique, got {names}")
    clash = sorted({n.container for n in nodes if n.container} & set(names))
    if clash:
        raise GraphError(f"{path}: container names must differ from node names, got {clash}")
    plant = str(data.get("plant", names[0]))
    if plant not in names:
        raise GraphError(f"{path}: 'plant: {plant}' is not one of the nodes {names}")
    params = data.get("parameters") or {}
    if not _params_format(params):
        raise GraphError(
            f"{path}: 'parameters' must be in the params-file format ({{node: {{ros__parameters: {{...}}}}}})"
        )
    modes = tuple(data.get("modes") or MODES)
    if not set(modes) <= set(MODES):
        raise GraphError(f"{path}: 'modes' must be a list of {', '.join(MODES)}, got {list(modes)}")
    containers = data.get("containers") or {}
    named = {n.container for n in nodes if n.container}
    if not isinstance(containers, dict) or not set(containers) <= named:
        raise GraphError(f"{path}: 'containers' maps container names ({', '.join(sorted(named)) or 'none'}) "
                          f"to their settings, got {containers!r}")
    settings = {}
    for name, values in containers.items():
        try:
            settings[name] = RealtimeSettings.of(validate(RT_PARAMS, values or {}))
        except ParameterError as err:
            raise GraphError(f"{path}: containers.{name}: {err}") from None
    return Graph(path, tuple(nodes), plant, params, modes, settings)


def _params_format(data: object) -> bool:
    """Whether ``data`` is in the params-file format, {node: {ros__parameters: {...}}}."""
    return isinstance(data, dict) and all(
        isinstance(v, dict) and isinstance(v.get("ros__parameters") or {}, dict) and "ros__parameters" in v
        for v in data.values())


def with_params_files(graph: Graph, files: Sequence[str | Path]) -> Graph:
    """``graph`` with the parameters of each params file (``{node: {ros__parameters: {...}}}``, as the
    graph's own ``parameters``) laid over its own, a later file over an earlier one; a file naming a node
    the graph does not have is refused, so a typo does not go unnoticed."""
    params = {name: dict(v["ros__parameters"] or {}) for name, v in graph.parameters.items()}
    names = [n.name for n in graph.nodes]
    for file in files:
        try:
            data = yaml.safe_load(Path(file).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise GraphError(f"params file {file}: cannot read it: {exc}") from None
        if not _params_format(data):
            raise GraphError(f"params file {file}: must be in the params-file format "
                             "({node: {ros__parameters: {name: value, ...}}})")
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise GraphError(f"params file {file}: {', '.join(map(str, unknown))} not in the graph "
                             f"{graph.source.name} (its nodes: {', '.join(names)})")
        for node, values in data.items():
            params.setdefault(node, {}).update(values["ros__parameters"] or {})
    return replace(graph, parameters={name: {"ros__parameters": v} for name, v in params.items()})


def graph_parameters(graph: Graph, mode: str, duration: float | None, observers: int = 0,
                     clock_observers: int = 0) -> dict[str, Any]:
    """The graph's parameters with the run's timing applied: the plant gets ``mode`` (and ``duration``);
    in lockstep every other node follows the plant's /clock (``use_sim_time``). ``observers`` extra
    joint_states subscribers outside the graph (a monitor, a recorder) are added to the plant's
    ``min_subscribers``, so time starts only when they listen too; the plant's ``min_clock_subscribers``
    counts the nodes on sim time and the ``clock_observers`` (those of them that subscribe to /clock)."""
    if mode not in graph.modes:
        raise ParameterError(
            f"mode: graph {graph.source.stem} runs in {', '.join(graph.modes)}, not {mode!r}"
            if mode in MODES
            else f"mode: {mode!r} is not one of {', '.join(MODES)}"
        )
    if duration is not None and not duration > 0:
        raise ParameterError(f"duration: must be > 0 s, got {duration!r}")
    out = {name: {"ros__parameters": dict(v["ros__parameters"])} for name, v in graph.parameters.items()}
    plant = out.setdefault(graph.plant, {"ros__parameters": {}})["ros__parameters"]
    plant["mode"] = mode
    if observers:
        plant["min_subscribers"] = int(plant.get("min_subscribers", 0)) + observers
    if duration is not None:
        plant["duration"] = float(duration)
    on_sim_time = 0
    for node in graph.nodes:
        if node.name != graph.plant:
            params = out.setdefault(node.name, {"ros__parameters": {}})["ros__parameters"]
            on_sim_time += bool(params.setdefault("use_sim_time", mode == "lockstep"))
    if on_sim_time + clock_observers:
        plant["min_clock_subscribers"] = on_sim_time + clock_observers
    return out


# a container's report of the node that ended it (flexlink.ros.executor, flexlink.ros.container)
FAILED_NODE = re.compile(r"node '([^']+)' (?:failed in a |refused its parameters)")


class _Process:
    """One process (a node, or a container of ``members``) with a thread copying its output (prefixed with
    ``name``) and keeping the last lines."""

    def __init__(self, name: str, members: tuple[str, ...], argv: list[str], out: TextIO,
                 lock: threading.Lock, env: Mapping[str, str]) -> None:
        self.name = name
        self.members = members
        self.tail: collections.deque[str] = collections.deque(maxlen=LOG_TAIL)
        # own process group: a terminal's Ctrl-C reaches the launcher only, which forwards it in order;
        # FLEXLINK_PARENT_PID: the node ends with the launcher however it dies (flexlink.proc)
        self.popen = subprocess.Popen(
            argv,
            env=child_env({**os.environ, **env}),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        self._thread = threading.Thread(target=self._pump, args=(out, lock), daemon=True)
        self._thread.start()

    def _pump(self, out: TextIO, lock: threading.Lock) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            self.tail.append(line)
            with lock:
                print(f"[{self.name}] {line}", file=out, flush=True)

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                pass

    def join_output(self) -> None:
        self._thread.join(timeout=5.0)


@dataclass
class LaunchResult:
    returncode: int
    failed: str | None = None
    message: str = ""
    exit_codes: dict[str, int | None] = field(default_factory=dict)


class Launch:
    """Start a graph's processes, supervise them, stop them in order. Use as a context manager."""

    def __init__(
        self,
        graph: Graph,
        mode: str = "lockstep",
        duration: float | None = None,
        observers: int = 0,
        extra_ros_args: Sequence[str] = (),
        clock_observers: int = 0,
        out: TextIO = sys.stdout,
        layout: str = "graph",
        only: Sequence[str] = (),
        extra: Mapping[str, list[str]] | None = None,
        env: Mapping[str, str] | None = None,
    ) -> None:
        """``extra``: processes started (first) and stopped with the graph's, name -> argv, such as the live
        view; supervised alike (one that dies ends the run, named). ``env``: set for every process.
        ``observers``, ``clock_observers``: subscribers outside the graph the plant waits for
        (:func:`graph_parameters`)."""
        if layout not in LAYOUTS:
            raise ParameterError(f"layout: {layout!r} is not one of {', '.join(LAYOUTS)}")
        names = [n.name for n in graph.nodes]
        unknown = [n for n in only if n not in names]
        if unknown:
            raise ParameterError(f"only: {', '.join(unknown)} not in graph {graph.source.stem} "
                                 f"(its nodes: {', '.join(names)})")
        self.only = tuple(only)  # the nodes this host runs (empty: all); the others run elsewhere
        self.graph = graph
        self.mode = mode
        self.layout = layout
        self.parameters = graph_parameters(graph, mode, duration, observers, clock_observers)
        self.extra_ros_args = list(extra_ros_args)
        self.out = out
        self.extra = dict(extra or {})
        self.env = dict(env or {})
        self.processes: dict[str, _Process] = {}
        self._lock = threading.Lock()
        self._tmp = tempfile.TemporaryDirectory(prefix="flexlink-launch-")
        self._stopping = False

    def __enter__(self) -> Launch:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
        self._tmp.cleanup()

    def groups(self) -> dict[str, tuple[NodeSpec, ...]]:
        """Process name -> the nodes it runs, in graph order (a container, or a node alone)."""
        out: dict[str, list[NodeSpec]] = {}
        for n in self.graph.nodes:
            if self.only and n.name not in self.only:
                continue
            out.setdefault(n.container if n.container and self.layout == "graph" else n.name, []).append(n)
        return {name: tuple(specs) for name, specs in out.items()}

    def start(self) -> None:
        from flexlink.ros.container import Component, component_class

        params = Path(self._tmp.name) / "params.yaml"
        params.write_text(yaml.safe_dump(self.parameters, sort_keys=True))
        ros_args = ["--params-file", str(params), *self.extra_ros_args]
        groups = self.groups()
        argvs = {}
        for name, specs in groups.items():  # resolve all first: a typo fails before anything starts
            if len(specs) == 1 and specs[0].name == name:
                n = specs[0]
                argvs[name] = [str(resolve_executable(n.package, n.executable)), *n.args,
                               "--ros-args", "-r", f"__node:={n.name}", *ros_args]
            else:
                for n in specs:
                    resolve_executable(n.package, n.executable)
                    component_class(n.package, n.executable)
                members = [str(Component(n.package, n.executable, n.name)) for n in specs]
                rt = self.graph.containers.get(name)
                options = rt.as_args() if rt is not None else []
                argvs[name] = [sys.executable, "-m", "flexlink.ros.container", *options, *members,
                               "--ros-args", *ros_args]
        for name, argv in self.extra.items():
            self.processes[name] = _Process(name, (), argv, self.out, self._lock, self.env)
        for name, specs in groups.items():
            self.processes[name] = _Process(name, tuple(n.name for n in specs), argvs[name], self.out,
                                            self._lock, self.env)

    def wait(self, timeout: float | None = None, poll: float = 0.05) -> LaunchResult:
        """Until the plant exits 0 (success), any node dies (failure) or ``timeout`` s pass (failure). Without
        the plant (``only`` leaves it to another host) a node's clean exit ends the run too."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            for name, proc in self.processes.items():
                code = proc.popen.poll()
                if code is None:
                    continue
                if code == 0 and (self.graph.plant in proc.members
                                  or (self.only and self.graph.plant not in self.only)):
                    return LaunchResult(0, exit_codes=self._codes())
                proc.join_output()
                tail = "\n".join(f"    {line}" for line in proc.tail) or "    (no output)"
                what = "exited early" if code == 0 else f"died with exit code {code}"
                failed = next((m.group(1) for line in proc.tail if (m := FAILED_NODE.search(line))), None)
                if failed is None and len(proc.members) == 1:
                    failed = proc.members[0]
                where = f"node {failed!r}" if failed else f"container {name!r}"
                if not proc.members:
                    where = f"process {name!r}"  # one of the extra processes (the live view)
                elif failed and failed != name:
                    where += f" (container {name!r}: {', '.join(proc.members)})"
                elif not failed:
                    where += f" ({', '.join(proc.members)})"
                return LaunchResult(
                    1, failed or name, f"{where} {what}; its last log lines:\n{tail}", self._codes()
                )
            if deadline is not None and time.monotonic() > deadline:
                return LaunchResult(1, None, f"timed out after {timeout:g} s", self._codes())
            time.sleep(poll)  # supervising processes: there is no condition to wait on but their exit

    def stop(self) -> None:
        """SIGINT to every live node, then SIGTERM, then SIGKILL, each after STOP_GRACE seconds."""
        if self._stopping:
            return
        self._stopping = True
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            live = [p for p in self.processes.values() if p.popen.poll() is None]
            if not live:
                break
            for proc in live:
                proc.signal(sig)
            end = time.monotonic() + STOP_GRACE
            for proc in live:
                try:
                    proc.popen.wait(timeout=max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for proc in self.processes.values():
            proc.join_output()

    def _codes(self) -> dict[str, int | None]:
        return {name: p.popen.poll() for name, p in self.processes.items()}

"""Composition: several flexlink nodes in one process on one executor, as a ROS 2 component container.

``python -m flexlink.ros.container [--thread-priority=N] [--cpu-affinity=CPUS] [--lock-memory] PKG/EXE:NAME
... [--ros-args ...]`` runs the node class that package PKG registers for executable EXE (entry point group
``flexlink.components`` of the package's distribution, beside its ``console_scripts``) under the name NAME.
The ``--ros-args`` apply to every node (a params file keyed by node name gives each its own parameters; ``-r
__ns:=`` namespaces them all); each node gets its own ``__node`` remap. One process means one DDS participant
and one executor: a sample from one node to another in the container costs no process switch (issue 8: 3x the
lockstep throughput of one process per node, measured with trivial nodes). A node whose callback raises ends
the container with exit 1, the traceback and ``node 'NAME' failed ...``, which the launcher reports
(flexlink.ros.tools.launcher). The options apply flexlink.rt's settings to the executor thread once the nodes
exist (so the middleware's threads, made with the nodes, keep normal scheduling); a graph file gives them
under ``containers:``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from importlib.metadata import entry_points

from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

from flexlink.errors import FlexlinkError, ParameterError
from flexlink.params import validate
from flexlink.ros.node_main import run_nodes, udp_only
from flexlink.rt import RT_PARAMS, RealtimeSettings

GROUP = "flexlink.components"


class ComponentError(FlexlinkError):
    """A component could not be found or was named wrongly."""


@dataclass(frozen=True)
class Component:
    package: str
    executable: str
    name: str

    @classmethod
    def parse(cls, text: str) -> Component:
        pkg, sep, rest = text.partition("/")
        exe, sep2, name = rest.partition(":")
        if not (sep and sep2 and pkg and exe and name):
            raise ComponentError(f"component {text!r}: expected PACKAGE/EXECUTABLE:NAME")
        return cls(pkg, exe, name)

    def __str__(self) -> str:
        return f"{self.package}/{self.executable}:{self.name}"


def component_class(package: str, executable: str) -> Callable[..., Node]:
    """The node class ``package`` registers for ``executable`` in the ``flexlink.components`` group."""
    found = [ep for ep in entry_points(group=GROUP) if ep.dist is not None
             and ep.dist.name.replace("-", "_") == package]
    for ep in found:
        if ep.name == executable:
            return ep.load()
    raise ComponentError(
        f"package {package!r} registers no component {executable!r} "
        f"(has: {', '.join(sorted(ep.name for ep in found)) or 'none'})")


def _construct(name: str, cls: Callable[..., Node]) -> Node:
    """``cls`` under ``name``; a refused start-up parameter names the node (the launcher reports it)."""
    try:
        return cls(cli_args=["--ros-args", "-r", f"__node:={name}"])
    except (ParameterError, InvalidParameterValueException, InvalidParameterTypeException) as err:
        raise ParameterError(f"node {name!r} refused its parameters: {err}") from err


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m flexlink.ros.container",
                                description="several flexlink nodes in one process (ROS 2 composition)")
    p.add_argument("--thread-priority", type=int, default=0, help="SCHED_FIFO priority, executor thread")
    p.add_argument("--cpu-affinity", default="", help="CPUs of the executor thread, e.g. '1' or '0,2-3'")
    p.add_argument("--lock-memory", action="store_true", help="mlockall for the process")
    p.add_argument("components", nargs="+", metavar="PACKAGE/EXECUTABLE:NAME")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    ros_at = argv.index("--ros-args") if "--ros-args" in argv else len(argv)
    args = _parser().parse_args(argv[1:ros_at])  # exits 2 with the usage on a bad option
    try:
        settings = RealtimeSettings.of(validate(RT_PARAMS, {"thread_priority": args.thread_priority,
                                                            "cpu_affinity": args.cpu_affinity,
                                                            "lock_memory": args.lock_memory}))
        components = [Component.parse(a) for a in args.components]
        classes = [component_class(c.package, c.executable) for c in components]
    except (ComponentError, ParameterError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    factories = [partial(_construct, c.name, cls) for c, cls in zip(components, classes, strict=True)]
    return run_nodes(factories, argv, settings, udp=udp_only(classes))


if __name__ == "__main__":
    sys.exit(main())

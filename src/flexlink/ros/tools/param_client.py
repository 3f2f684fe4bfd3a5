"""`flexlink param list|get|set`: the standard rcl_interfaces parameter services, as `ros2 param` uses them.

Either tool works against our nodes, and this one against any ROS 2 node. Values given on the command line
are parsed as YAML, as `ros2 param set` does: `1` is an integer, `1.0` a double, `true` a bool, `[1, 2]` an
array, anything else a string.
"""

from __future__ import annotations

import difflib
import time
from collections.abc import Callable, Mapping
from typing import Any, TextIO

import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, get_parameter_value, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future

from flexlink.errors import FlexlinkError, InputError, ParameterError

RESEND_S = 1.0  # s before the first resend of an unanswered request (then doubling)

_TYPE_NAMES = {
    1: "Boolean",
    2: "Integer",
    3: "Double",
    4: "String",
    5: "Byte array",
    6: "Boolean array",
    7: "Integer array",
    8: "Double array",
    9: "String array",
}


class ParamError(FlexlinkError):
    """The node did not answer; the message says which request."""


class ParamNodeUnknown(ParamError, InputError):
    """No node of that name on the graph (CLI exit 2, with the names there are)."""


class ParamRefused(ParamError, ParameterError):
    """The node refused the request (an undeclared name, a value out of range): bad input, exit 2."""


def _unknown(names: list[str], declared: list[str], remote: str) -> str:
    """Which of ``names`` ``remote`` does not declare, with the declared names that look like them."""
    parts = []
    for name in names:
        same = [d for d in declared if d.lower() == name.lower()]  # a wrong case first: ks -> Ks
        like = difflib.get_close_matches(name, declared, n=3, cutoff=0.5)
        close = same + [d for d in like if d not in same]
        parts.append(f"{name!r}" + (f" (did you mean {', '.join(close)}?)" if close else ""))
    return f"{remote} has no parameter {', '.join(parts)}; it has: {', '.join(declared)}"


class ParamClient:
    """A short-lived client node (own context) talking to one remote node's parameter services."""

    def __init__(self, remote: str, timeout: float = 5.0) -> None:
        self.remote = remote
        self.timeout = timeout
        self._context = Context()
        rclpy.init(context=self._context)
        self._node = Node("flexlink_param_client", context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._client = AsyncParameterClient(self._node, remote)

    def __enter__(self) -> ParamClient:
        if not self._client.wait_for_services(timeout_sec=self.timeout):
            nodes = sorted({"/".join((ns.rstrip("/"), name)) for name, ns in
                            self._node.get_node_names_and_namespaces()} - {"/flexlink_param_client"})
            self.close()
            remote = self.remote if self.remote.startswith("/") else "/" + self.remote
            if remote not in nodes:  # a name that is not on the graph: the user's input (exit 2)
                raise ParamNodeUnknown(
                    f"node {self.remote!r} not found within {self.timeout:g} s; nodes: "
                    f"{', '.join(nodes) or 'none'} (check the name, namespace and ROS_DOMAIN_ID)")
            raise ParamError(f"node {self.remote!r} is on the graph but its parameter services did not "
                             f"answer within {self.timeout:g} s")
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._executor.shutdown()
        self._node.destroy_node()
        self._context.try_shutdown()

    def _result(self, call: Callable[[], Future], what: str) -> Any:
        """Send the request ``call()`` makes; resend it after RESEND_S, 2 RESEND_S... without an answer.

        The service can be discovered (wait_for_services) before the server has discovered the client's
        response reader; the server's rmw then drops the answer (Fast DDS waits 100 ms for the match). A
        new client on a loaded machine hit it in CI. Every request here is idempotent, so asking again is
        safe; the first answer wins.
        """
        deadline = time.monotonic() + self.timeout
        wait = RESEND_S
        while True:
            future = call()
            left = deadline - time.monotonic()
            self._executor.spin_until_future_complete(future, timeout_sec=min(wait, max(left, 0.0)))
            if future.done() and future.result() is not None:
                return future.result()
            if time.monotonic() >= deadline:
                raise ParamError(f"{what} on {self.remote!r}: no answer within {self.timeout:g} s")
            wait *= 2

    def list(self) -> list[str]:
        return sorted(self._result(self._client.list_parameters, "list_parameters").result.names)

    def get(self, name: str) -> tuple[str, Any]:
        """(type name, value) of parameter ``name``."""
        values = self._result(lambda: self._client.get_parameters([name]), "get_parameters").values
        if not values or values[0].type == 0:
            declared = self.list()
            if name not in declared:
                raise ParamRefused(_unknown([name], declared, self.remote))
            raise ParamRefused(f"parameter {name!r} is not set on {self.remote!r}")
        return _TYPE_NAMES.get(values[0].type, str(values[0].type)), parameter_value_to_python(values[0])

    def descriptors(self, names: list[str]) -> list[Any]:
        return list(
            self._result(lambda: self._client.describe_parameters(names), "describe_parameters").descriptors
        )

    def describe(self, name: str) -> str:
        """What `ros2 param describe` prints: type, description, constraints (range, read-only)."""
        declared = self.list()
        if name not in declared:
            raise ParamRefused(_unknown([name], declared, self.remote))
        d = self.descriptors([name])[0]
        lines = [
            f"Parameter name: {name}",
            f"  Type: {_TYPE_NAMES.get(d.type, str(d.type)).lower()}",
            f"  Description: {d.description}",
            "  Constraints:",
        ]
        if d.read_only:
            lines.append("    Read only: true")
        for r in (*d.floating_point_range, *d.integer_range):
            lines += [f"    Min value: {r.from_value}", f"    Max value: {r.to_value}"]
            if r.step:
                lines.append(f"    Step: {r.step}")
        if d.additional_constraints:
            lines.append(f"    Additional constraints: {d.additional_constraints}")
        return "\n".join(lines)

    def values(self, names: list[str]) -> dict[str, Any]:
        got = self._result(lambda: self._client.get_parameters(names), "get_parameters").values
        return {n: parameter_value_to_python(v) for n, v in zip(names, got, strict=True) if v.type != 0}

    def dump(self) -> str:
        """The node's parameters as a parameter file (`ros2 param dump`): {node: {ros__parameters: ...}}."""
        nested: dict[str, Any] = {}
        for name, value in self.values(self.list()).items():  # dotted names nested, as ros2 writes them
            *parents, leaf = name.split(".")
            level = nested
            for part in parents:
                level = level.setdefault(part, {})
            level[leaf] = value
        return yaml.safe_dump({self.remote: {"ros__parameters": nested}}, sort_keys=True)

    def load(self, text: str, source: str) -> list[str]:
        """Set the parameters of a parameter file (the node's key, or ``/**``) in one atomic request: all
        or none. Read-only ones are skipped where they hold the file's value already (a dump loads back);
        a different read-only value refuses the whole file. Returns the names set."""
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ParameterError(f"{source}: not YAML: {exc}") from None
        keys = [
            k for k in (self.remote, self.remote.lstrip("/"), "/**") if isinstance(data, dict) and k in data
        ]
        if not keys or not isinstance(data[keys[0]], dict) or "ros__parameters" not in data[keys[0]]:
            raise ParamError(f"{source}: no '{self.remote}: ros__parameters:' (or '/**') section")
        wanted = _flatten(data[keys[0]]["ros__parameters"] or {})
        names = sorted(wanted)
        declared = self.list()
        unknown = [n for n in names if n not in declared]
        if unknown:
            raise ParamRefused(f"{source}: {_unknown(unknown, declared, self.remote)}; nothing set")
        described = dict(zip(names, self.descriptors(names), strict=True))
        current = self.values(names)
        fixed = [n for n in names if described[n].read_only]
        changed = [n for n in fixed if current.get(n) != wanted[n]]
        if changed:
            raise ParamRefused(
                f"{source}: read-only parameter(s) {', '.join(changed)} differ from the node's "
                "(set at start-up only); nothing set"
            )
        todo = [Parameter(n, value=wanted[n]) for n in names if n not in fixed]
        result = self._result(
            lambda: self._client.set_parameters_atomically(todo), "set_parameters_atomically"
        )
        if not result.result.successful:
            raise ParamRefused(f"{source}: refused by {self.remote}: {result.result.reason}; nothing set")
        return [p.name for p in todo]

    def set(self, name: str, text: str) -> None:
        """Set ``name`` from its command-line text; a refusal raises ParamError with the node's reason."""
        declared = self.list()
        if name not in declared:
            raise ParamRefused(f"setting {name}: {_unknown([name], declared, self.remote)}")
        value = get_parameter_value(text)
        param = Parameter(name=name, value=parameter_value_to_python(value))
        result = self._result(lambda: self._client.set_parameters([param]), "set_parameters").results[0]
        if not result.successful:
            raise ParamRefused(
                f"setting {name} on {self.remote!r} failed: {result.reason or 'no reason given'}"
            )


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested parameter-file mappings to dotted names (``model: {Mc: 1}`` -> ``model.Mc``), as rclpy does."""
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def run(action: str, node: str, name: str | None, value: str | None, timeout: float, out: TextIO) -> int:
    """The `flexlink param` command; prints as `ros2 param` does."""
    with ParamClient(node, timeout) as client:
        if action == "list":
            print(f"{node}:", file=out)
            for param in client.list():
                print(f"  {param}", file=out)
        elif action == "get":
            assert name is not None
            kind, val = client.get(name)
            print(f"{kind} value is: {val}", file=out)
        elif action == "set":
            assert name is not None and value is not None
            client.set(name, value)
            print("Set parameter successful", file=out)
        elif action == "describe":
            assert name is not None
            print(client.describe(name), file=out)
        elif action == "dump":
            print(client.dump(), end="", file=out)
        elif action == "load":
            assert name is not None  # the file
            try:
                text = open(name).read()
            except OSError as exc:
                raise ParameterError(f"param load: cannot read {name}: {exc.strerror}") from None
            for param in client.load(text, name):
                print(f"Set parameter {param} successful", file=out)
    return 0

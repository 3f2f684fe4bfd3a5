"""`flexlink param list|get|set`: the standard rcl_interfaces parameter services, as `ros2 param` uses them.

Either tool works against our nodes, and this one against any ROS 2 node. Values given on the command line
are parsed as YAML, as `ros2 param set` does: `1` is an integer, `1.0` a double, `true` a bool, `[1, 2]` an
array, anything else a string.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, TextIO

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, get_parameter_value, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future

from flexlink.errors import FlexlinkError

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
    """The node did not answer, or refused the request; the message says which and why."""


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
            self.close()
            raise ParamError(
                f"node {self.remote!r} not found: its parameter services did not appear "
                f"within {self.timeout:g} s (check the name, namespace and ROS_DOMAIN_ID)"
            )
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
            raise ParamError(f"parameter {name!r} is not set on {self.remote!r}")
        return _TYPE_NAMES.get(values[0].type, str(values[0].type)), parameter_value_to_python(values[0])

    def describe(self, name: str) -> str:
        return (
            self._result(lambda: self._client.describe_parameters([name]), "describe_parameters")
            .descriptors[0]
            .description
        )

    def set(self, name: str, text: str) -> None:
        """Set ``name`` from its command-line text; a refusal raises ParamError with the node's reason."""
        value = get_parameter_value(text)
        param = Parameter(name=name, value=parameter_value_to_python(value))
        result = self._result(lambda: self._client.set_parameters([param]), "set_parameters").results[0]
        if not result.successful:
            raise ParamError(
                f"setting {name} on {self.remote!r} failed: {result.reason or 'no reason given'}"
            )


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
            print(f"Parameter name: {name}\n  Description: {client.describe(name)}", file=out)
    return 0

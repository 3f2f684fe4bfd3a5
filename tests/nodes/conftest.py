"""Harness of the node tests: real rclpy nodes over real DDS, in-process or as subprocesses.

In-process: each test gets its own rclpy Context on a ROS_DOMAIN_ID reserved by domain_coordinator,
with discovery limited to localhost; every node spins in its own executor on its own thread, like a node
in its own process: flexlink's LeanExecutor, what the node processes use (``Ros.executor_class``; the
executor tests switch it to rclpy's SingleThreadedExecutor to compare). (One MultiThreadedExecutor for all
nodes was measured here at ~12 ms per lockstep step with a p99 of 200 ms, against ~4 ms for
executor-per-node: rclpy rebuilds the wait set of every node it serves on each wake-up, and its thread
pool adds hand-offs.) Tests wait on
conditions (``ros.wait_for``) with generous timeouts, never on fixed sleeps. Teardown order:
executor.shutdown(), join the spin thread, destroy the node; then context.try_shutdown().

Subprocesses: ``ros.start(pkg, exe, *ros_args)`` runs ``<prefix>/lib/<pkg>/<exe>`` (found through the
ament index, as ``ros2 run`` does) on the same isolated domain; teardown stops it with SIGINT and, if it
does not end within 10 s, SIGKILL.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from ament_index_python import get_package_prefix
from domain_coordinator import domain_id
from procs import Proc
from rcl_interfaces.msg import Log
from rcl_interfaces.msg import Parameter as ParameterMsg
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flexlink.ros.executor import LeanExecutor
from flexlink.ros.qos import CLOCK_QOS, CONTROL_QOS
from flexlink_control.controller_node import ControllerNode
from flexlink_control.eso_node import EsoNode
from flexlink_control.trajectory_node import TrajectoryNode
from flexlink_msgs.msg import ControllerStatus, EsoEstimate, Reference
from flexlink_sim.plant_node import PlantNode

TIMEOUT_S = 60.0  # generous: discovery and JIT loading on a loaded 2-core CI machine can take seconds
POLL_S = 0.01  # polling interval of a condition, not a synchronisation sleep


def wait_for(condition: Callable[[], Any], timeout: float = TIMEOUT_S, what: str = "condition") -> Any:
    """Poll ``condition`` until it returns a truthy value (returned), or fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(POLL_S)


class Recorder:
    """Messages received on a topic, in arrival order; ``raw`` keeps the serialized CDR payloads."""

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile = CONTROL_QOS,
                 raw: bool = False) -> None:
        self.messages: list[Any] = []
        self._lock = threading.Lock()
        self.sub = node.create_subscription(msg_type, topic, self._on, qos, raw=raw)

    def _on(self, msg: Any) -> None:
        with self._lock:
            self.messages.append(msg)

    def __len__(self) -> int:
        with self._lock:
            return len(self.messages)

    def snapshot(self) -> list[Any]:
        with self._lock:
            return list(self.messages)


def executable(pkg: str, exe: str) -> Path:
    """``<prefix>/lib/<pkg>/<exe>`` with the prefix from the ament index: what ``ros2 run`` executes."""
    return Path(get_package_prefix(pkg)) / "lib" / pkg / exe


class Ros:
    """One test's ROS world: context, domain, executor thread, nodes and processes."""

    executor_class: type = LeanExecutor

    def __init__(self, context: Context, domain: int) -> None:
        self.context = context
        self.domain = domain
        self.env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        self.env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        self.procs: list[Proc] = []
        self._spinners: dict[Node, tuple[Any, threading.Thread]] = {}
        self.helper = self.add(Node("test_helper", context=context))
        self._clients: dict[str, AsyncParameterClient] = {}

    # --- nodes ----------------------------------------------------------------------------------------
    def add(self, node: Node) -> Node:
        """Spin ``node`` in its own executor thread."""
        executor = self.executor_class(context=self.context)
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, name=f"spin-{node.get_name()}", daemon=True)
        thread.start()
        self._spinners[node] = (executor, thread)
        return node

    def remove(self, node: Node) -> None:
        """Stop spinning ``node`` and destroy it, in the safe order."""
        executor, thread = self._spinners.pop(node)
        executor.shutdown()
        thread.join(TIMEOUT_S)
        assert not thread.is_alive(), f"executor thread of {node.get_name()} did not stop"
        node.destroy_node()

    def container(self, nodes: list[Node], audit: bool = False) -> None:
        """Spin ``nodes`` together on one executor thread, as a container process does (intra-process
        delivery between them; ``audit``: a callback that modifies a shared message fails the spin)."""
        executor = LeanExecutor(context=self.context, audit=audit)
        for node in nodes:
            executor.add_node(node)
        thread = threading.Thread(target=executor.spin, name="spin-container", daemon=True)
        thread.start()
        for node in nodes:
            self._spinners[node] = (executor, thread)

    def node(self, cls: type, name: str | None = None, namespace: str | None = None, **params: Any) -> Any:
        """Create node class ``cls`` in this context with start-up parameters ``params`` and spin it."""
        return self.add(self.make(cls, name, namespace, **params))

    def make(self, cls: type, name: str | None = None, namespace: str | None = None, **params: Any) -> Any:
        """Node class ``cls`` in this context with start-up parameters ``params``, not yet spinning."""
        kwargs: dict[str, Any] = dict(context=self.context,
                                      parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        if name is not None or namespace is not None:
            cli = ["--ros-args"] + (["-r", f"__node:={name}"] if name else []) + \
                (["-r", f"__ns:={namespace}"] if namespace else [])
            kwargs["cli_args"] = cli
        return cls(**kwargs)

    def recorder(self, msg_type: type, topic: str, **kwargs: Any) -> Recorder:
        return Recorder(self.helper, msg_type, topic, **kwargs)

    def rosout(self) -> Recorder:
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        return Recorder(self.helper, Log, "/rosout", qos)

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile = CONTROL_QOS):
        return self.helper.create_publisher(msg_type, topic, qos)

    timeout = TIMEOUT_S

    def wait_for(self, condition: Callable[[], Any], timeout: float = TIMEOUT_S, what: str = "condition"):
        return wait_for(condition, timeout, what)

    executable = staticmethod(executable)

    # --- parameters through the real services ---------------------------------------------------------
    def params(self, node_name: str) -> AsyncParameterClient:
        if node_name not in self._clients:
            client = AsyncParameterClient(self.helper, node_name)
            assert client.wait_for_services(timeout_sec=TIMEOUT_S), f"no parameter services of {node_name}"
            self._clients[node_name] = client
        return self._clients[node_name]

    def _call(self, call: Callable[[], Any]) -> Any:
        """Send ``call()``'s request, again every 2 s unanswered: a server that has not yet discovered the
        helper's response reader drops the answer (flexlink.ros.tools.param_client does the same)."""
        futures = [call()]

        def answered() -> bool:
            if any(f.done() for f in futures):
                return True
            if time.monotonic() - sent[-1] > 2.0:
                futures.append(call())
                sent.append(time.monotonic())
            return False

        sent = [time.monotonic()]
        wait_for(answered, what="a parameter service response")
        return next(f for f in futures if f.done()).result()

    def set_param(self, node_name: str, name: str, value: Any):
        """SetParameters (what ``ros2 param set`` calls); returns the SetParametersResult."""
        params = [Parameter(name, value=value)]
        return self._call(lambda: self.params(node_name).set_parameters(params)).results[0]

    def set_params_atomically(self, node_name: str, **values: Any):
        params = [Parameter(k, value=v) for k, v in values.items()]
        return self._call(lambda: self.params(node_name).set_parameters_atomically(params)).result

    def get_param(self, node_name: str, name: str) -> Any:
        value = self._call(lambda: self.params(node_name).get_parameters([name])).values[0]
        return Parameter.from_parameter_msg(ParameterMsg(name=name, value=value)).value

    def get_param_msg(self, node_name: str, name: str):
        return self._call(lambda: self.params(node_name).get_parameters([name])).values[0]

    def describe(self, node_name: str, name: str):
        return self._call(lambda: self.params(node_name).describe_parameters([name])).descriptors[0]

    # --- the simulated graph, in-process ----------------------------------------------------------------
    def lockstep(self, duration: float, plant: dict | None = None, eso: dict | None = None,
                 controller: dict | None = None, trajectory: dict | None = None,
                 during: Callable[[Any], None] | None = None, container: bool = False,
                 audit: bool = False) -> dict[str, list]:
        """Run plant + eso + controller + trajectory in lockstep for ``duration`` s of simulated time and
        return the messages of every topic (``raw`` CDR payloads under ``raw/<topic>``). ``during(plant)``
        runs on this thread while the loop runs (retuning through the parameter services, ...). Each node
        spins on its own executor (over DDS), or with ``container`` all four on one (intra-process)."""

        topics = {"joint_states": JointState, "reference": Reference, "eso/estimate": EsoEstimate,
                  "torque_command": Float64, "controller/status": ControllerStatus, "/clock": Clock}
        recs = {}
        for topic, msg_type in topics.items():
            qos = CLOCK_QOS if topic == "/clock" else CONTROL_QOS
            recs[topic] = self.recorder(msg_type, topic, qos=qos)
            recs["raw/" + topic] = self.recorder(msg_type, topic, qos=qos, raw=True)
        sim_time = {"use_sim_time": True}
        nodes = [self.make(EsoNode, **sim_time, **(eso or {})),
                 self.make(ControllerNode, **sim_time, **(controller or {})),
                 self.make(TrajectoryNode, **sim_time, **(trajectory or {})),
                 self.make(PlantNode, duration=duration, min_subscribers=5, **(plant or {}))]
        node = nodes[-1]
        if container:
            self.container(nodes, audit)
        else:
            for n in nodes:
                self.add(n)
        if during is not None:
            during(node)
        self.wait_for(node.done.done, what="the end of the lockstep run")
        assert node.done.result() == 0
        samples = node.stats["samples"]
        # the topics the loop waits on: computed torque does not use the estimate, so under load the eso can
        # fall behind the plant and drop states from its depth-10 input (it acts on the newest, by design)
        awaited = [t for t in topics if t != "/clock"
                   and not (t == "eso/estimate" and (controller or {}).get("law") == "computed_torque")]
        try:
            self.wait_for(lambda: all(len(recs[t]) >= samples for t in awaited),
                          what=f"{samples} samples on every topic")
        except AssertionError as err:
            counts = {t: len(recs[t]) for t in topics}
            raise AssertionError(f"{err}; received {counts}, plant stats {node.stats}") from None
        out = {name: rec.snapshot() for name, rec in recs.items()}
        for rec in recs.values():
            self.helper.destroy_subscription(rec.sub)
        for n in nodes:  # a later run in the same test must not meet this graph
            self.remove(n)
        self._clients.clear()
        return out | {"plant": node}

    # --- processes ------------------------------------------------------------------------------------
    def start(self, pkg: str, exe: str, *ros_args: str) -> Proc:
        argv = [str(executable(pkg, exe))] + (["--ros-args", *ros_args] if ros_args else [])
        proc = Proc(argv, self.env)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for proc in self.procs:
            proc.stop()
        for node in list(self._spinners):
            self.remove(node)
        self.context.try_shutdown()


@pytest.fixture
def ros(monkeypatch: pytest.MonkeyPatch) -> Iterator[Ros]:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    with domain_id() as did:
        context = Context()
        rclpy.init(context=context, domain_id=did)
        world = Ros(context, did)
        try:
            yield world
        finally:
            world.close()

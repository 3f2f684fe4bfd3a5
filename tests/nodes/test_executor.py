"""LeanExecutor (flexlink.ros.executor): the rclpy internals it relies on, and the behaviour the nodes rely on
(same lockstep payloads as rclpy's SingleThreadedExecutor, parameter services, timers, clients, guard
conditions, QoS events, raw and coroutine callbacks, a persistent wait set, errors naming the node,
shutdown)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from importlib.metadata import version

import pytest
from conftest import TIMEOUT_S, wait_for
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from flexlink.ros.executor import RCLPY_VERSION, CallbackError, LeanExecutor, newest_only, superseded


def test_rclpy_is_the_version_whose_internals_are_used():
    # an upgrade must be a conscious change: re-check flexlink.ros.executor against the new executors.py
    assert version("ros-jazzy-rclpy") == RCLPY_VERSION
    for name in ("clear_entities", "add_subscription", "add_timer", "add_service", "add_client",
                 "add_guard_condition", "add_event", "wait", "get_ready_entities", "is_ready"):
        assert hasattr(_rclpy.WaitSet, name), name


class Spun:
    """A node on its own LeanExecutor thread (the node tests' harness spins the others)."""

    def __init__(self, ros, name: str) -> None:
        self.node = Node(name, context=ros.context)
        self.executor = LeanExecutor(context=ros.context)
        self.executor.add_node(self.node)
        self.errors: list[BaseException] = []
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except BaseException as exc:  # the test reads it
            self.errors.append(exc)

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(TIMEOUT_S)
        assert not self.thread.is_alive()
        self.node.destroy_node()


@pytest.fixture
def spun(ros):
    made: list[Spun] = []

    def make(name: str = "lean") -> Spun:
        made.append(Spun(ros, name))
        return made[-1]

    yield make
    for s in made:
        s.close()


def test_lockstep_payloads_equal_those_under_single_threaded_executor(ros):
    runs = {}
    for cls in (SingleThreadedExecutor, LeanExecutor):
        ros.executor_class = cls
        out = ros.lockstep(0.3)
        runs[cls.__name__] = {t: [bytes(m) for m in out[t]] for t in out if t.startswith("raw/")}
    stock, lean = runs["SingleThreadedExecutor"], runs["LeanExecutor"]
    assert len(lean["raw/torque_command"]) == 301
    assert lean == stock


def test_parameter_services_answer_and_refuse(ros, spun):
    s = spun("lean_params")
    s.node.declare_parameter("gain", 1.0, ParameterDescriptor(description="a gain"))
    s.node.add_on_set_parameters_callback(lambda params: SetParametersResult(
        successful=all(p.value >= 0 for p in params), reason="gain must be >= 0"))
    assert ros.get_param("lean_params", "gain") == 1.0
    assert ros.set_param("lean_params", "gain", 2.5).successful
    refused = ros.set_param("lean_params", "gain", -1.0)
    assert not refused.successful and refused.reason == "gain must be >= 0"
    assert ros.get_param("lean_params", "gain") == 2.5
    assert ros.describe("lean_params", "gain").description == "a gain"


def test_timer_fires_and_never_faster_than_its_period(spun):
    s = spun("lean_timer")
    calls: list[float] = []
    s.node.create_timer(0.01, lambda: calls.append(time.monotonic()))
    wait_for(lambda: len(calls) >= 30, what="30 timer calls")
    assert calls[29] - calls[0] >= 29 * 0.01 * 0.9  # rcl keeps the period: no burst of queued calls


def test_wait_set_is_built_once_and_rebuilt_when_entities_change(ros, spun):
    s = spun("lean_ws")
    got: list[float] = []
    s.node.create_subscription(Float64, "ws_topic", lambda m: got.append(m.data), 10)
    pub = ros.publisher(Float64, "ws_topic", QoSProfile(depth=10))
    wait_for(lambda: pub.get_subscription_count() == 1, what="the subscription matched")
    pub.publish(Float64(data=-1.0))
    wait_for(lambda: got == [-1.0], what="the first message")  # the wait set holds the subscription
    before = s.executor.rebuilds
    for i in range(200):
        pub.publish(Float64(data=float(i)))
        wait_for(lambda i=i: got and got[-1] == i, what=f"message {i}")
    assert s.executor.rebuilds == before  # 200 wakes, no rebuild
    late: list[float] = []
    s.node.create_subscription(Float64, "ws_topic", lambda m: late.append(m.data), 10)
    wait_for(lambda: pub.get_subscription_count() == 2, what="the second subscription matched")
    pub.publish(Float64(data=-1.0))
    wait_for(lambda: late == [-1.0], what="the new subscription's message")
    assert s.executor.rebuilds > before


def test_raw_and_message_info_subscriptions(ros, spun):
    s = spun("lean_raw")
    raw: list[bytes] = []
    infos: list[dict] = []
    s.node.create_subscription(Float64, "raw_topic", lambda d: raw.append(d), 10, raw=True)
    s.node.create_subscription(Float64, "raw_topic", lambda m, info: infos.append(info), 10)
    pub = ros.publisher(Float64, "raw_topic", QoSProfile(depth=10))
    wait_for(lambda: pub.get_subscription_count() == 2, what="two subscriptions matched")
    pub.publish(Float64(data=3.25))
    wait_for(lambda: raw and infos, what="both callbacks")
    assert raw == [serialize_message(Float64(data=3.25))]
    assert infos[0]["publication_sequence_number"] >= 1


def test_client_future_completes_and_service_answers(ros, spun):
    server = spun("lean_server")

    def answer(request, response):
        response.success, response.message = True, "ok"
        return response

    server.node.create_service(Trigger, "lean_trigger", answer)
    with trigger_client(ros, "lean_trigger") as call:
        result = call()
        assert result.success and result.message == "ok"


@contextmanager
def trigger_client(ros, service: str) -> Iterator[Callable[[], Trigger.Response]]:
    """A call of ``service`` (Trigger) from a node on a LeanExecutor of its own, spun until answered."""
    client_node = Node(f"{service}_client", context=ros.context)
    executor = LeanExecutor(context=ros.context)
    executor.add_node(client_node)
    client = client_node.create_client(Trigger, service)

    def call() -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=TIMEOUT_S)
        assert future.done()
        return future.result()

    try:
        assert client.wait_for_service(timeout_sec=TIMEOUT_S)
        yield call
    finally:
        executor.shutdown()
        client_node.destroy_node()


def test_guard_condition_and_coroutine_callbacks_run(spun):
    s = spun("lean_gc")
    fired: list[str] = []
    gc = s.node.create_guard_condition(lambda: fired.append("gc"))

    async def later():
        fired.append("coroutine")

    s.node.create_timer(0.01, later)
    gc.trigger()
    wait_for(lambda: "gc" in fired and "coroutine" in fired, what="guard condition and coroutine callbacks")


def test_qos_event_handlers_are_polled(ros, spun):
    s = spun("lean_events")
    events = []
    s.node.create_subscription(
        Float64, "qos_topic", lambda m: None, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=events.append))
    ros.publisher(Float64, "qos_topic", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    wait_for(lambda: events, what="the incompatible QoS event")
    assert events[0].total_count >= 1


def test_callback_exception_ends_the_spin_naming_the_node(ros, spun):
    s = spun("lean_fail")

    def boom(msg):
        raise ValueError(f"bad {msg.data}")

    s.node.create_subscription(Float64, "fail_topic", boom, 10)
    pub = ros.publisher(Float64, "fail_topic", QoSProfile(depth=10))
    wait_for(lambda: pub.get_subscription_count() == 1, what="the subscription matched")
    pub.publish(Float64(data=1.0))
    wait_for(lambda: s.errors, what="the spin to end")
    err = s.errors[0]
    assert isinstance(err, CallbackError) and err.node == "lean_fail"
    assert "node 'lean_fail' failed in a subscription callback: ValueError: bad 1.0" in str(err)
    assert isinstance(err.__cause__, ValueError)
    s.thread.join(TIMEOUT_S)
    assert not s.thread.is_alive()


def test_idle_spin_once_returns_and_shutdown_from_another_thread_ends_spin(spun):
    s = spun("lean_idle")
    executor = LeanExecutor(context=s.node.context, max_wait=0.05)
    node = Node("lean_idle2", context=s.node.context)
    executor.add_node(node)
    start = time.monotonic()
    executor.spin_once()  # nothing ready: returns after at most max_wait
    assert time.monotonic() - start < TIMEOUT_S
    executor.shutdown()
    node.destroy_node()
    s.executor.shutdown()
    s.thread.join(TIMEOUT_S)
    assert not s.thread.is_alive() and not s.errors


def test_a_parameter_set_from_a_callback_is_not_lost(ros, spun):
    # a node that changes its own parameters in a callback (the plant's payload change) keeps serving
    s = spun("lean_self")
    s.node.declare_parameter("x", 0)
    s.node.create_timer(0.01, lambda: s.node.set_parameters([Parameter("x", value=7)]))
    wait_for(lambda: s.node.get_parameter("x").value == 7, what="the parameter set by the timer")
    assert ros.get_param("lean_self", "x") == 7



def test_shutdown_from_another_thread_waits_for_a_wait_set_build_in_progress(ros):
    # CI found a spin building its wait set while shutdown() from another thread destroyed the executor's
    # guard conditions: the spin thread died adding None. Shut down from inside the first build: shutdown()
    # must wait for the spin to leave, then end it.
    class ShutdownDuringBuild(LeanExecutor):
        closer: threading.Thread | None = None

        def _build(self):
            if self.closer is None:
                self.closer = threading.Thread(target=self.shutdown, daemon=True)
                self.closer.start()
                self.closer.join(0.5)  # the old shutdown() finished here, destroying the guards
                self.finished_during_build = not self.closer.is_alive()
            return super()._build()

    node = Node("lean_build_shutdown", context=ros.context)
    executor = ShutdownDuringBuild(context=ros.context)
    executor.add_node(node)
    errors: list[BaseException] = []

    def spin() -> None:
        try:
            executor.spin()
        except BaseException as exc:  # the test reads it
            errors.append(exc)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    thread.join(TIMEOUT_S)
    assert not thread.is_alive(), "shutdown() did not end the spin"
    assert executor.closer is not None
    executor.closer.join(TIMEOUT_S)
    assert not executor.closer.is_alive()
    assert not executor.finished_during_build
    assert not errors, errors
    node.destroy_node()


def test_a_newest_only_subscription_gets_the_newest_queued_message_and_counts_the_rest(ros):
    # a node that fell behind answers the present, not its backlog (flexlink.ros.qos INPUT_QOS)
    node = Node("lean_newest", context=ros.context)
    got: list[float] = []
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    sub = newest_only(node.create_subscription(Float64, "lean_newest", lambda m: got.append(m.data), qos))
    executor = LeanExecutor(context=ros.context)
    executor.add_node(node)
    pub = ros.helper.create_publisher(Float64, "lean_newest", qos)
    wait_for(lambda: sub.get_publisher_count() == 1 and pub.get_subscription_count() == 1, what="matching")
    for k in range(5):
        pub.publish(Float64(data=float(k)))
    wait_for(lambda: pub.wait_for_all_acked(), what="the five messages delivered")
    while not got:
        executor.spin_once(0.05)
    assert got == [4.0] and executor.skipped == 4 and superseded(sub) == 4
    executor.shutdown()
    node.destroy_node()


def test_every_ticks_at_absolute_deadlines_on_the_executor_thread_and_its_publishes_are_local(ros, spun):
    s = spun("lean_every")
    got: list[float] = []
    s.node.create_subscription(Float64, "every_topic", got.append, 100)
    pub = s.node.create_publisher(Float64, "every_topic", 100)
    ticks: list[tuple[int, int, float, int]] = []

    def tick(k: int, periods: int) -> bool:
        ticks.append((k, periods, time.monotonic(), threading.get_ident()))
        pub.publish(Float64(data=float(k)))  # on the executor's own thread: handed over without a wake
        return k < 20  # False ends it

    periodic = s.executor.every(0.005, tick, s.node)
    wait_for(lambda: len(ticks) >= 1, what="the first tick")
    waits = s.executor.rcl_waits
    wait_for(lambda: ticks[-1][0] >= 20 and len(got) == len(ticks), what="20 periods")
    # the executor slept to each deadline on a lock, not in rcl_wait (about 100 us of CPU each with Fast DDS)
    assert s.executor.rcl_waits - waits <= 1
    assert all(t[3] == s.thread.ident for t in ticks)
    # never before its deadline start + k h; a late tick skips the missed deadlines, counting them
    assert all(at >= periodic.start_time + k * 0.005 for k, _, at, _ in ticks)
    assert sum(p for _, p, _, _ in ticks) == ticks[-1][0] and periodic.overruns == ticks[-1][0] - len(ticks)
    assert [m.data for m in got] == [float(k) for k, _, _, _ in ticks]
    assert periodic.done and ticks[-1][0] == max(k for k, _, _, _ in ticks)  # ended at its False


def test_while_ticks_sleep_the_wait_thread_hands_dds_messages_over_and_ends_at_shutdown(ros):
    node = Node("lean_wait_thread", context=ros.context)
    got: list[float] = []
    sub = node.create_subscription(Float64, "lean_wait_thread", lambda m: got.append(m.data), 10)
    before = set(threading.enumerate())
    executor = LeanExecutor(context=ros.context)
    executor.add_node(node)
    ticks: list[int] = []
    executor.every(0.02, lambda k, periods: ticks.append(k) or True, node)
    pub = ros.helper.create_publisher(Float64, "lean_wait_thread", 10)  # another node: over DDS
    wait_for(lambda: sub.get_publisher_count() == 1 and pub.get_subscription_count() == 1, what="matching")
    pub.publish(Float64(data=1.5))
    while not got:
        executor.spin_once(0.05)
    started = [t for t in set(threading.enumerate()) - before if t.name == "flexlink-rcl-wait"]
    assert got == [1.5] and executor.rcl_waits >= 1 and len(started) == 1
    executor.shutdown()
    assert not started[0].is_alive()
    node.destroy_node()


def test_a_tick_that_raises_ends_the_spin_naming_the_node(spun):
    s = spun("lean_every_raises")

    def tick(k: int, periods: int) -> bool:
        raise RuntimeError("integration diverged")

    s.executor.every(0.001, tick, s.node)
    wait_for(lambda: s.errors, what="the spin to end")
    assert isinstance(s.errors[0], CallbackError)
    assert "node 'lean_every_raises' failed in a timer callback: RuntimeError: integration diverged" in str(
        s.errors[0])


def test_while_ticks_run_a_service_waits_for_the_slack_after_a_tick_and_is_answered(ros, spun):
    # a request that came in the second half of a period waits for the next tick to pass: a service
    # callback (a parameter set: 0.2 ms in a slow hour) never delays a tick
    server = spun("lean_slack_server")
    periodic = server.executor.every(0.02, lambda k, periods: True, server.node)
    slack: list[float] = []
    judged = server.executor._slack
    decisions: list[tuple[float, bool]] = []  # (slack when the executor judged it, its verdict)

    def judging() -> bool:
        # the slack measured just before the executor's own reading (which is later, so no larger): what the
        # executor decided on, not the time a busy machine took from there to the callback
        before = (periodic.next_deadline() - time.monotonic()) / periodic.period
        ok = judged()
        decisions.append((before, ok))
        return ok

    server.executor._slack = judging

    def answer(request, response):
        slack.append(decisions[-1][0] if decisions and decisions[-1][1] else -1.0)  # the verdict it ran on
        response.success = True
        return response

    server.node.create_service(Trigger, "lean_slack", answer)
    with trigger_client(ros, "lean_slack") as call:
        for k in range(20):  # sent at times spread over the period: about half of them in its second half
            time.sleep(0.0037 * (k % 5))  # (not a synchronisation: where in the period the request lands)
            assert call().success
    assert len(slack) == 20 and min(slack) >= 0.5, slack
    assert server.executor.deferred >= 1

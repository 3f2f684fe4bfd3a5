"""Intra-process delivery (flexlink.ros.intra) on the LeanExecutor, with real rclpy nodes over real DDS.

A local subscription gets the publisher's own message object, once, in publish order; DDS carries a
message only while a subscriber outside the executor is matched; what the local path cannot honour takes
its copy from DDS. The executor is spun on the test's thread (``spin_once``) where the order matters, on a
thread of its own where a publish from another thread must wake it.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import rclpy
from conftest import wait_for
from domain_coordinator import domain_id
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64

from flexlink.ros.convert import float64
from flexlink.ros.executor import (
    CallbackError,
    LeanExecutor,
    newest_only,
    one_source,
    sole_source,
    superseded,
)
from flexlink.ros.intra import SharedMessageModified
from flexlink.ros.qos import CONTROL_QOS, reliable

TIMEOUT_S = 60.0


class World:
    """One context; nodes on a local executor (spun by the test) and an outside one (its own thread)."""

    def __init__(self, context: Context) -> None:
        self.context = context
        self.local = LeanExecutor(context=context)
        self.outside = LeanExecutor(context=context)
        self.far = self.node("far")
        self.outside.add_node(self.far)
        self._thread = threading.Thread(target=self.outside.spin, daemon=True)
        self._thread.start()
        self._nodes = [self.far]

    def node(self, name: str) -> Node:
        node = Node(name, context=self.context)
        if name != "far":
            self._nodes.append(node)
        return node

    def spin_until(self, condition: Callable[[], bool], what: str,
                   executor: LeanExecutor | None = None) -> None:
        executor = executor or self.local
        deadline = time.monotonic() + TIMEOUT_S
        while not condition():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            executor.spin_once(0.01)

    def close(self) -> None:
        self.local.shutdown()
        self.outside.shutdown()
        self._thread.join(TIMEOUT_S)
        for node in self._nodes:
            node.destroy_node()


@pytest.fixture
def world(monkeypatch: pytest.MonkeyPatch) -> Iterator[World]:
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    with domain_id() as did:
        context = Context()
        rclpy.init(context=context, domain_id=did)
        w = World(context)
        try:
            yield w
        finally:
            w.close()
            context.try_shutdown()


def test_a_local_subscription_gets_the_published_object_once_in_publish_order(world):
    a, b = world.node("a"), world.node("b")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    log: list[tuple[str, object]] = []
    b.create_subscription(Float64, "x", lambda m: log.append(("b1", m)), 10)
    b.create_subscription(Float64, "x", lambda m: log.append(("b2", m)), 10)
    # a callback that publishes: its message is delivered after those already queued, in the same chain
    relay = b.create_publisher(Float64, "y", CONTROL_QOS)
    a.create_subscription(Float64, "y", lambda m: log.append(("a", m)), 10)
    b.create_subscription(Float64, "x", lambda m: relay.publish(float64(-m.data)), 10)
    for node in (a, b):
        world.local.add_node(node)
    world.spin_until(lambda: pub.get_subscription_count() == 3, "the local subscriptions matched")
    sent = [float64(float(k)) for k in range(3)]
    for msg in sent:
        pub.publish(msg)
    world.spin_until(lambda: len(log) == 9, "every delivery")
    world.local.spin_once(0.05)  # nothing more arrives, over DDS or locally
    assert len(log) == 9
    assert [(who, m.data) for who, m in log] == [
        ("b1", 0.0), ("b2", 0.0), ("b1", 1.0), ("b2", 1.0), ("b1", 2.0), ("b2", 2.0),
        ("a", -0.0), ("a", -1.0), ("a", -2.0)]
    assert [m for who, m in log if who == "b1"] == sent and all(
        got is msg for got, msg in zip([m for who, m in log if who == "b1"], sent, strict=True))


def test_dds_carries_a_message_only_while_a_subscriber_outside_is_matched(world):
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    local: list = []
    a.create_subscription(Float64, "x", local.append, CONTROL_QOS)
    world.local.add_node(a)
    for k in range(100):  # nobody outside: no DDS write
        pub.publish(float64(k))
    world.spin_until(lambda: len(local) == 100, "the local deliveries")
    infos: list = []
    world.far.create_subscription(Float64, "x", lambda m, info: infos.append((m.data, info)), CONTROL_QOS)
    world.spin_until(lambda: pub.get_subscription_count() == 2, "the outside subscriber matched")
    for k in range(100, 110):
        pub.publish(float64(k))
    world.spin_until(lambda: len(infos) == 10 and len(local) == 110, "both copies")
    # the outside reader's first message is the publisher's first DDS write: the 100 before were not written
    assert [d for d, _ in infos] == [float(k) for k in range(100, 110)]
    assert [info["publication_sequence_number"] for _, info in infos] == list(range(1, 11))
    world.local.spin_once(0.05)
    assert [m.data for m in local] == [float(k) for k in range(110)]  # the DDS copies were dropped


def test_a_foreign_publishers_messages_still_reach_a_local_subscription(world):
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    got: list = []
    a.create_subscription(Float64, "x", got.append, CONTROL_QOS)
    world.far.create_subscription(Float64, "x", lambda m: None, CONTROL_QOS)  # so the local one writes DDS
    foreign = world.far.create_publisher(Float64, "x", CONTROL_QOS)
    world.local.add_node(a)
    world.spin_until(lambda: pub.get_subscription_count() == 2 and foreign.get_subscription_count() == 2,
                     "both publishers matched")
    for k in range(20):
        pub.publish(float64(k))
        foreign.publish(float64(1000 + k))
    world.spin_until(lambda: len(got) >= 40, "40 messages")
    world.local.spin_once(0.05)
    data = [m.data for m in got]
    assert sorted(data) == sorted([float(k) for k in range(20)] + [1000.0 + k for k in range(20)])


def test_a_one_source_input_fed_in_its_process_refuses_every_message_from_outside(world):
    # a loop input (one_source) with its publisher in the process: a second publisher elsewhere on the
    # domain (a second plant) is refused, each message through the mark's callback, and the local ones
    # arrive once each, in order; once the local publisher is gone, the outside one is its source
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    got: list = []
    refused: list[str] = []
    sub = one_source(a.create_subscription(Float64, "x", got.append, CONTROL_QOS), refused.append)
    world.far.create_subscription(Float64, "x", lambda m: None, CONTROL_QOS)  # so the local one writes DDS
    foreign = world.far.create_publisher(Float64, "x", CONTROL_QOS)
    world.local.add_node(a)
    world.spin_until(lambda: pub.get_subscription_count() == 2 and foreign.get_subscription_count() == 2,
                     "both publishers matched")
    assert sole_source(sub)
    for k in range(20):
        pub.publish(float64(k))
        foreign.publish(float64(1000 + k))
    world.spin_until(lambda: len(refused) == 20, "the outside messages refused")
    world.local.spin_once(0.05)
    assert [m.data for m in got] == [float(k) for k in range(20)] and len(refused) == 20
    assert "from a publisher outside this process" in refused[0] and "/x" in refused[0]
    a.destroy_publisher(pub)
    world.spin_until(lambda: not sole_source(sub), "the executor has seen the local publisher go")
    foreign.publish(float64(2000))
    world.spin_until(lambda: len(got) == 21, "the outside message, now the only source's")
    assert got[-1].data == 2000.0 and len(refused) == 20


def test_newest_only_gets_the_newest_and_keep_last_its_depth(world):
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    newest: list = []
    deep: list = []
    sub = newest_only(a.create_subscription(Float64, "x", newest.append, 10))
    a.create_subscription(Float64, "x", deep.append, reliable(3))
    world.local.add_node(a)
    for k in range(5):
        pub.publish(float64(k))
    world.spin_until(lambda: newest and len(deep) == 3, "the deliveries")
    world.local.spin_once(0.05)
    assert [m.data for m in newest] == [4.0] and superseded(sub) == 4
    assert [m.data for m in deep] == [2.0, 3.0, 4.0]


def test_what_the_local_path_cannot_honour_takes_its_copy_from_dds(world):
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    raw: list = []
    with_info: list = []
    a.create_subscription(Float64, "x", raw.append, 10, raw=True)
    a.create_subscription(Float64, "x", lambda m, info: with_info.append(info), 10)
    # a deadline to enforce, on the publisher (1 s offered) and on a subscription (5 s requested)
    timed_pub = a.create_publisher(Float64, "d", QoSProfile(depth=10, deadline=Duration(seconds=1)))
    timed: list = []
    plain: list = []
    a.create_subscription(Float64, "d", timed.append, QoSProfile(depth=10, deadline=Duration(seconds=5)))
    a.create_subscription(Float64, "d", plain.append, 10)
    # a best-effort publisher and a reliable subscription do not match in DDS: nothing locally either
    loose = a.create_publisher(Float64, "z", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    strict: list = []
    a.create_subscription(Float64, "z", strict.append, reliable(10))
    world.local.add_node(a)
    world.spin_until(lambda: pub.get_subscription_count() == 2 and timed_pub.get_subscription_count() == 2,
                     "the subscriptions matched")
    pub.publish(float64(1.5))
    timed_pub.publish(float64(0.5))
    loose.publish(float64(2.5))
    world.spin_until(lambda: raw and with_info and timed and plain, "the DDS deliveries")
    world.local.spin_once(0.05)
    assert len(raw) == 1 and isinstance(raw[0], bytes) and len(with_info) == 1
    assert [m.data for m in timed] == [0.5] and [m.data for m in plain] == [0.5]
    assert strict == []


def test_a_late_transient_local_subscription_gets_the_history_once_and_then_each_message_once(world):
    a = world.node("a")
    latched = reliable(2, DurabilityPolicy.TRANSIENT_LOCAL)
    pub = a.create_publisher(Float64, "x", latched)
    world.local.add_node(a)
    for k in range(3):
        pub.publish(float64(k))
    got: list = []
    a.create_subscription(Float64, "x", got.append, latched)
    world.spin_until(lambda: len(got) == 2, "the history")
    pub.publish(float64(3))  # the subscription is local now: handed over, its DDS copy dropped
    world.spin_until(lambda: len(got) == 3, "the next message")
    world.local.spin_once(0.05)
    assert [m.data for m in got] == [1.0, 2.0, 3.0]


def test_a_publish_from_another_thread_wakes_the_spinning_executor_without_an_rcl_wait(world):
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    got: list = []
    a.create_subscription(Float64, "x", got.append, 10)
    heard: list = []
    a.create_subscription(Float64, "y", heard.append, 10)
    far = world.far.create_publisher(Float64, "y", CONTROL_QOS)
    executor = LeanExecutor(context=world.context, max_wait=30.0)  # only a wake ends its wait early
    executor.add_node(a)
    spinning = threading.Thread(target=executor.spin, daemon=True)
    spinning.start()
    try:
        pub.publish(float64(0))
        wait_for(lambda: len(got) == 1, what="message 0")
        waits = executor.rcl_waits
        for k in range(1, 21):
            pub.publish(float64(k))
            wait_for(lambda k=k: len(got) == k + 1, what=f"message {k}")
        # asleep on the wait thread's condition, a publish from this thread pokes it: no rcl_wait returns
        # for it (each costs about 100 us of CPU, once per sample on the bridge's loop thread)
        assert executor.rcl_waits - waits <= 1
        # and the wait thread still hands a DDS message over
        wait_for(lambda: far.get_subscription_count() == 1, what="the far publisher matched")
        far.publish(float64(99))
        wait_for(lambda: len(heard) == 1, what="the DDS message")
    finally:
        executor.shutdown()
        spinning.join(TIMEOUT_S)
    assert [m.data for m in got] == [float(k) for k in range(21)] and [m.data for m in heard] == [99.0]


def test_an_endless_chain_of_local_deliveries_leaves_dds_to_the_wait_thread(world):
    # a lockstep container's chain never ends by itself: it polled DDS with an rcl_wait(0) on its own thread
    # every DDS_POLL (1 ms), about 100 us each, 9 % of the container's time; the wait thread waits instead
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    relayed: list = []

    def relay(msg: Float64) -> None:
        relayed.append(msg.data)
        pub.publish(float64(msg.data + 1.0))

    a.create_subscription(Float64, "x", relay, 10)
    heard: list = []
    a.create_subscription(Float64, "y", heard.append, 10)
    far = world.far.create_publisher(Float64, "y", CONTROL_QOS)
    world.local.add_node(a)
    world.spin_until(lambda: far.get_subscription_count() == 1, "the far publisher matched")
    pub.publish(float64(0.0))
    world.spin_until(lambda: len(relayed) >= 1, "the chain's start")
    start, waits = time.monotonic(), world.local.rcl_waits
    world.spin_until(lambda: time.monotonic() - start > 0.2, "0.2 s of the chain")
    assert world.local.rcl_waits - waits <= 10  # 200 polls before; a DDS event (discovery) may wake it
    far.publish(float64(99.0))  # and DDS is still heard while the chain runs
    world.spin_until(lambda: len(heard) == 1, "the far message during the chain")
    assert relayed == [float(k) for k in range(len(relayed))] and heard[0].data == 99.0


def test_audit_names_a_callback_that_modifies_a_shared_message(world):
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)

    def vandal(msg: Float64) -> None:
        msg.data = 0.0

    a.create_subscription(Float64, "x", vandal, 10)
    executor = LeanExecutor(context=world.context, audit=True)
    executor.add_node(a)
    pub.publish(float64(1.0))
    with pytest.raises(CallbackError, match="node 'a' failed in a subscription callback") as err:
        for _ in range(100):
            executor.spin_once(0.01)
    assert isinstance(err.value.__cause__, SharedMessageModified)
    assert "modified a Float64 it received on /x" in str(err.value.__cause__)
    executor.shutdown()


def test_dds_numbers_a_writers_samples_from_one_and_stamps_them_inside_the_publish(world):
    """The behaviour the drop of a local publisher's DDS copies relies on (Fast DDS under rmw_fastrtps)."""
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    infos: list = []
    world.far.create_subscription(Float64, "x", lambda m, info: infos.append(info), CONTROL_QOS)
    world.spin_until(lambda: pub.get_subscription_count() == 1, "the reader matched", world.outside)
    calls = []
    for k in range(5):
        msg = float64(k)
        start = time.time_ns()
        pub.publish(msg)  # rclpy's own: node a is on no executor
        calls.append((start, time.time_ns()))
    deadline = time.monotonic() + TIMEOUT_S
    while len(infos) < 5:
        assert time.monotonic() < deadline
        time.sleep(0.001)
    assert [i["publication_sequence_number"] for i in infos] == [1, 2, 3, 4, 5]
    assert all(s <= i["source_timestamp"] <= e for i, (s, e) in zip(infos, calls, strict=True))
    assert np.all(np.diff([i["source_timestamp"] for i in infos]) > 0)


def test_a_publisher_on_another_thread_races_no_echo_check(world):
    """The bridge's loop thread publishes joint_states while the executor's thread drops the DDS copies
    of what it handed over (a recorder outside matched): every message is delivered once, and the check
    never sees the list of copies change under it (it did: "deque mutated during iteration" ended a rig
    container). Thread switches every microsecond make the interleaving likely."""
    a = world.node("a")
    pub = a.create_publisher(Float64, "x", CONTROL_QOS)
    local: list = []
    sub = a.create_subscription(Float64, "x", local.append, reliable(5000))
    world.local.add_node(a)
    outside: list = []
    world.far.create_subscription(Float64, "x", outside.append, reliable(5000))
    world.spin_until(lambda: pub.get_subscription_count() == 2, "the outside subscriber matched")
    n = 3000
    echoes = world.local.intra.local(sub).echoes

    def publish() -> None:
        deadline = time.monotonic() + TIMEOUT_S
        for k in range(n):
            while len(echoes) >= 32:  # the copies to drop stay within the 64 the check keeps
                if time.monotonic() > deadline:
                    return  # the executor stopped taking them: the test fails on the count
                time.sleep(1e-4)
            pub.publish(float64(float(k)))

    publisher = threading.Thread(target=publish, daemon=True)
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        publisher.start()
        world.spin_until(lambda: not publisher.is_alive() and len(local) >= n, "the local deliveries")
        world.spin_until(lambda: len(outside) == n, "the DDS copies")
    finally:
        sys.setswitchinterval(interval)
        publisher.join(TIMEOUT_S)
    world.local.spin_once(0.05)
    assert [m.data for m in local] == [float(k) for k in range(n)]

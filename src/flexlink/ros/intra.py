"""Intra-process delivery: the nodes of one :class:`~flexlink.ros.executor.LeanExecutor` (a container, or a
single node that talks to itself) hand each other message objects, as rclcpp's intra-process manager does.

A publish appends the message object to the queue of every local subscription of its topic (KEEP_LAST with
the subscription's depth) and puts an entry on one ready list, in publish order; the executor runs those
callbacks without a wait-set wake, serialization or take (:meth:`IntraProcess.dispatch`), so a sample's
path through a container is a chain of Python calls, in a fixed order (lockstep stays deterministic). A
``newest_only`` subscription gets the newest queued message and counts the ones it skips, as on the DDS
path. DDS is written only while a subscriber outside the executor is matched: the publisher's matched
count minus its local subscriptions (a raw, message-info or filtered subscription in the process is not
local: it takes its copy from DDS). A transient-local publisher writes DDS always: its history reaches a
late subscriber, local ones included, from DDS (a copy taken before the subscription became local is not
dropped, as it was not delivered locally).

A local subscription also stays a DDS reader, for publishers outside the process. A local publisher's DDS
copy of a message it already handed over is dropped when taken (:meth:`IntraProcess.is_echo`): the copy is
known by its publication sequence number (the writer's count of writes, from 1) and a source timestamp
inside the publish call (tests/nodes/test_intra.py pins both).

One source: a subscription marked :func:`one_source` (a loop input) takes nothing from outside the process
while a local publisher feeds it (:attr:`LocalSubscription.fed`): what DDS brings it then is either a local
message's copy (an echo) or a second source's (a second plant or trajectory on the domain, a bag played on
it), which the mark's callback refuses. Content and stamp cannot tell a second plant from the graph's own
(rclpy 7.1's message info has no publisher identity); the process it comes from can.

What the local path cannot honour stays on DDS, where its QoS means what it says: a publisher or
subscription with a deadline, lifespan or liveliness lease, or a subscription that takes raw bytes or
message info. Pairs whose QoS DDS would not match (a best-effort publisher for a reliable subscription, a
volatile one for a transient-local subscription) get nothing locally either.

Messages are shared, not copied: a callback must not modify a message it receives (docs/nodes.md).
``audit=True`` checks that, by comparing each message's repr before and after each callback (tests).

Uses rclpy 7.1 internals (``Publisher.publish`` shadowed on the instance, ``Subscription._callback_type``,
the QoS profile attributes), as flexlink.ros.executor does; tests/nodes/test_intra.py pins them.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from flexlink.errors import FlexlinkError

_UNSET = Duration()  # rclpy's "default" deadline, lifespan and lease: 0 ns
_OPEN = 2**63  # the end [ns] of a publish still in progress


class SharedMessageModified(FlexlinkError):
    """A callback changed a message that other subscriptions share (``audit`` mode)."""


def _honoured(qos: QoSProfile) -> bool:
    """The local path honours this QoS: no deadline, lifespan or liveliness lease to enforce."""
    return qos.deadline == _UNSET and qos.lifespan == _UNSET and qos.liveliness_lease_duration == _UNSET


def _matches(pub: QoSProfile, sub: QoSProfile) -> bool:
    """DDS would match the pair (request-offered: the publisher offers at least what the reader asks)."""
    if sub.reliability == ReliabilityPolicy.RELIABLE and pub.reliability == ReliabilityPolicy.BEST_EFFORT:
        return False
    return not (sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and pub.durability != DurabilityPolicy.TRANSIENT_LOCAL)


def _depth(qos: QoSProfile) -> int | None:
    return None if qos.history == HistoryPolicy.KEEP_ALL else max(1, qos.depth)


@dataclass(eq=False)
class LocalSubscription:
    """A subscription served by the local path: its queue and the DDS copies it is to drop."""

    sub: Subscription
    node: Node
    newest: bool
    queue: deque
    refuse: Callable[[str], None] | None = None  # one_source's callback: None takes outside messages
    fed: bool = False  # a local publisher delivers to it
    # [publisher, sequence number, publish start, end [ns]] of local messages also written to DDS; the
    # lock because a publisher's thread (the bridge's loop) appends while the executor's thread rebuilds
    echoes: deque = field(default_factory=lambda: deque(maxlen=64))
    echoes_lock: threading.Lock = field(default_factory=threading.Lock)


@dataclass(eq=False)
class _LocalPublisher:
    publisher: Publisher
    write: Callable[[Any], None]  # the DDS publish (rclpy's, or what wrapped it before)
    subs: tuple = ()  # LocalSubscription; replaced whole, as a publishing thread may be iterating it
    writes: int = 0  # DDS writes so far: the next one's sequence number is writes + 1


class IntraProcess:
    """The local publishers and subscriptions of one executor, and the ready list it dispatches."""

    def __init__(self, wake: Callable[[], None], *, audit: bool = False) -> None:
        self._wake = wake  # wakes the executor's wait (a publish from another thread)
        self.audit = audit
        self.owner: int | None = None  # thread ident of the spinning thread
        self.foreign = False  # another thread has published to a local subscription (the bridge's loop)
        self.ready: deque = deque()  # LocalSubscription, one entry per message queued, in publish order
        self._pubs: dict[Publisher, _LocalPublisher] = {}
        self._subs: dict[Subscription, LocalSubscription] = {}
        self.skipped = 0  # newest_only messages never handed to their callback (also counted on the sub)

    # --- the entity set -------------------------------------------------------------------------------
    def update(self, nodes: Iterable[Node]) -> None:
        """Match the publishers and subscriptions of ``nodes`` (their entity set changed)."""
        nodes = list(nodes)
        subs: dict[Subscription, LocalSubscription] = {}
        for node in nodes:
            for sub in node.subscriptions:
                if sub.raw or sub._callback_type is not Subscription.CallbackType.MessageOnly \
                        or not _honoured(sub.qos_profile):
                    continue
                known = self._subs.get(sub)
                subs[sub] = known or LocalSubscription(
                    sub, node, getattr(sub, "_flexlink_newest", False), deque(maxlen=_depth(sub.qos_profile)),
                    getattr(sub, "_flexlink_one_source", None))
        by_topic: dict[str, list[LocalSubscription]] = {}
        for ls in subs.values():
            by_topic.setdefault(ls.sub.topic_name, []).append(ls)
        pubs: dict[Publisher, _LocalPublisher] = {}
        for node in nodes:
            for pub in node.publishers:
                if not _honoured(pub.qos_profile):
                    continue
                lp = self._pubs.get(pub) or self._install(pub)
                matched = [ls for ls in by_topic.get(pub.topic_name, ()) if ls.sub.msg_type is pub.msg_type
                           and _matches(pub.qos_profile, ls.sub.qos_profile)]
                lp.subs = tuple(matched)
                pubs[pub] = lp
        for pub, lp in self._pubs.items():
            if pub not in pubs:
                lp.subs = ()  # destroyed or gone with its node: it publishes to DDS only
        fed = {ls for lp in pubs.values() for ls in lp.subs}
        for ls in subs.values():
            ls.fed = ls in fed
            if ls.refuse is not None:
                ls.sub._flexlink_sole = ls.fed  # type: ignore[attr-defined]  # read by sole_source
        self._pubs, self._subs = pubs, subs

    def local(self, sub: Subscription) -> LocalSubscription | None:
        return self._subs.get(sub)

    def _install(self, pub: Publisher) -> _LocalPublisher:
        lp = _LocalPublisher(pub, pub.publish)
        transient = pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        msg_type, write, ready = pub.msg_type, lp.write, self.ready
        # the handle's own count (0.15 us; rclpy's method 0.65 us): after a destroy it raises RCLError
        count = pub.handle.get_subscription_count

        def publish(msg: Any) -> None:
            if not isinstance(msg, msg_type):  # bytes (serialized): DDS only, as rclpy; else its TypeError
                write(msg)
                lp.writes += 1
                return
            subs = lp.subs
            external = count() - len(subs)
            if external > 0 or transient:
                # the copy is known before the write: the executor's thread may take it before write returns
                echo = [pub, lp.writes + 1, time.time_ns(), _OPEN]
                for ls in subs:
                    with ls.echoes_lock:
                        ls.echoes.append(echo)
                write(msg)
                echo[3] = time.time_ns()
                lp.writes += 1
            if subs:
                for ls in subs:
                    ls.queue.append(msg)
                    ready.append(ls)
                if threading.get_ident() != self.owner:
                    self.foreign = True
                    self._wake()

        pub.publish = publish  # type: ignore[method-assign]
        return lp

    # --- delivery ---------------------------------------------------------------------------------------
    def is_echo(self, ls: LocalSubscription, info: dict) -> bool:
        """The message ``ls`` took from DDS with ``info`` is a local publisher's copy, delivered already."""
        echoes = ls.echoes
        if not echoes:
            return False
        seq, src = info["publication_sequence_number"], info["source_timestamp"]
        with ls.echoes_lock:
            for i, (pub, n, start, end) in enumerate(echoes):
                if n == seq and start <= src <= end:
                    # DDS delivers one writer's samples in order: its older copies were lost in the reader's
                    # queue
                    kept = [e for j, e in enumerate(echoes) if j > i or e[0] is not pub]
                    echoes.clear()
                    echoes.extend(kept)
                    return True
        return False

    @staticmethod
    def outside(ls: LocalSubscription) -> bool:
        """A message ``ls`` took from DDS (not an echo) is refused: a second source (module docstring)."""
        if ls.refuse is None or not ls.fed:
            return False
        ls.refuse(f"from a publisher outside this process: {ls.sub.topic_name} has its source in this "
                  "process (a second publisher on the domain, or a bag played on it?)")
        return True

    def dispatch(self, call: Callable[..., Any], limit: int) -> None:
        """Run at most ``limit`` queued deliveries in publish order through ``call(node, entity, callback,
        msg)`` (an entry whose message was superseded or whose subscription is gone counts as one)."""
        ready, subs = self.ready, self._subs
        done = 0
        while ready and done < limit:
            ls = ready.popleft()
            done += 1
            queue = ls.queue
            if not queue or subs.get(ls.sub) is not ls:
                continue  # taken with a newer one (newest_only), dropped by the depth, or destroyed
            msg = queue.popleft()
            if ls.newest and queue:
                skipped = 0
                while queue:  # one pop at a time: another thread may be appending a newer one
                    msg = queue.popleft()
                    skipped += 1
                self.skipped += skipped
                ls.sub._flexlink_superseded += skipped  # type: ignore[attr-defined]
            call(ls.node, "subscription", self._audited(ls) if self.audit else ls.sub.callback, msg)

    @staticmethod
    def _audited(ls: LocalSubscription) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            # repr, not CDR: rclpy leaves CDR padding uninitialised (two serializations of one message can
            # differ); a float's repr is exact and a NaN's equal to itself
            before = repr(msg)
            ls.sub.callback(msg)
            if repr(msg) != before:
                raise SharedMessageModified(
                    f"node {ls.node.get_name()!r} modified a {type(msg).__name__} it received on "
                    f"{ls.sub.topic_name}: intra-process messages are shared, not copied")

        return callback

"""Recorder: raw (serialized CDR) subscriptions written to a rosbag2 v9 MCAP bag by rosbags.

What `ros2 bag record` does, which is not installable here. Each topic's connection is added to the bag
when its first message arrives, with the QoS profiles and the type hash its publishers offer (as rosbag2
stores them). Timestamps are receive times (wall clock), as rosbag2's default, so a replay keeps the original
spacing. The writer runs in the subscription callbacks: one thread, no copies besides the CDR bytes.

Loss accounting (printed at the end of every recorded run): stamped graph topics carry the sample time
t_k, so the recorder counts the distinct stamps it received per topic. In lockstep every node answers every
state, so each stamped topic must have one message per sample stamp seen on any of them (joint_states
itself may be the one that lost samples) and torque_command one per controller/status: anything short is
missing from the recording (a topic that never arrived, as /clock behind the hardware bridge, is listed
without an expectation: its publisher is not in the graph). In realtime a node that skips a state (it
acts on the newest) also shows as missing, which is the loop's miss, not the recorder's; the plant's own
count of published states (its run summary on `diagnostics`, recorded too) checks joint_states exactly.
DDS's message_lost event is no help here: Fast DDS did not raise it when a keep-last writer overwrote
samples a slow reader never got (measured: 997 of 2000 lost, 0 events).

From a tap (``tap``: a launch's shared-memory sample tap, flexlink.tap): the per-sample topics the tap
carries are read from it every :data:`TAP_POLL` s instead of being subscribed, so the loop's process
writes each sample to shared memory (a few microseconds) instead of delivering it to a reader in another
process over DDS. The bag is the same: every sample, the publisher's CDR rebuilt from the template and the
values (flexlink.ros.tap.TapReader), log times the publish times; a poll's records are rebuilt and written
as one batch (flexlink.bag.BagWriter.write_blocks), with no Python object per message. A stream its writer
found untappable is subscribed instead. Samples the recorder fell too far behind to read (more than the
tap's 8 s ring) are counted and reported as missing. With ``gate``, such a recorder still subscribes to
joint_states over DDS until time has started (the plant counts it among its ``min_subscribers``, so time
starts only once the recorder's DDS readers, /rosout's among them, have discovered the graph), and only
then drops it.
"""

from __future__ import annotations

import importlib
import struct
import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rosbags.rosbag2.metadata import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from flexlink.bag import BagWriter, Topic
from flexlink.ros.qos import CLOCK_QOS, CONTROL_QOS, reliable
from flexlink.ros.tools.drain import wait_until_quiet
from flexlink.ros.tools.observer import ObserverNode

if TYPE_CHECKING:
    from flexlink.ros.tap import TapReader

# reliable and deep: a recorder that falls briefly behind a 1 kHz burst must not lose samples; volatile so
# it matches every publisher (transient-local ones such as /rosout included)
RECORD_QOS = reliable(10000)
# /rosout writers are transient-local (rcl's rosout profile: depth 1000, lifespan 10 s): a transient-local
# reader, as rosbag2's adapted QoS, also gets lines a node logged before discovery matched the recorder
ROSOUT_RECORD_QOS = reliable(1000, DurabilityPolicy.TRANSIENT_LOCAL)
# topics whose CDR starts with a builtin_interfaces/Time (a Header's stamp, or /clock's time) after the
# 4-byte encapsulation header: one message per sample stamp t_k
STAMPED = (
    "joint_states", "reference", "eso/estimate", "controller/status", "/clock", "hardware_bridge/status"
)
# the topics every flexlink graph's control side publishes, whatever drives joint_states
GATED = ("reference", "eso/estimate", "controller/status", "torque_command")
_STAMP = struct.Struct("<iI")


def graph_role(topic: str) -> str | None:
    """The graph topic (as in STAMPED, or torque_command) that a resolved topic name is, if any."""
    for name in (*STAMPED, "torque_command"):
        if topic == name or topic.endswith(name if name.startswith("/") else "/" + name):
            return name
    return None


def message_class(msgtype: str) -> type:
    """The rclpy message class of 'pkg/msg/Name'."""
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _qos_time(duration: object) -> QosTime:
    ns = int(getattr(duration, "nanoseconds", 0))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def rosbag_qos(profile: QoSProfile) -> Qos:
    """rclpy QoSProfile -> the rosbags record of it (the enum values are rmw's in both)."""
    return Qos(
        QosHistory(int(profile.history)),
        profile.depth,
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        _qos_time(profile.deadline),
        _qos_time(profile.lifespan),
        QosLiveliness(int(profile.liveliness)),
        _qos_time(profile.liveliness_lease_duration),
        bool(profile.avoid_ros_namespace_conventions),
    )


# s between reads of the tap (its ring holds 8 s): a bag needs no haste, and a read's numpy work costs
# about as much for 20 records as for 100
TAP_POLL = 0.1
STAMP_WINDOW_NS = 10 * 1_000_000_000  # a stamp arriving this long after a newer one counts again (late)
STAMP_WINDOW_MAX = 20_000  # held stamps before a sweep: 10 s of a 1 kHz graph, about 2 MB


class Recorder(ObserverNode):
    """Records ``topics`` ({name: type}, relative names resolve in ``namespace``) until :meth:`close`.

    An observer node (see flexlink.ros.tools.observer), so it can record a graph started elsewhere. With
    ``gate`` (a launch whose plant counts this recorder among its ``min_subscribers``) joint_states is
    subscribed last, once each of the control side's topics (GATED) and /clock, if recorded, has a
    publisher matched, so that time starts only when the recorder hears them. /clock is a writer of its
    own: on a slow machine its first sample went out before the plant's /clock writer had matched the
    recorder's reader (1000 of 1001 recorded), so a launch also counts such a recorder among the plant's
    ``min_clock_subscribers`` (:meth:`hears_over_dds`).
    """

    def __init__(
        self,
        bag: Path | str,
        topics: Mapping[str, str],
        namespace: str = "",
        compress: bool = False,
        gate: bool = False,
        tap: Path | str | None = None,
    ) -> None:
        super().__init__("flexlink_recorder", namespace)
        self.path = Path(bag)
        self._writer = BagWriter(self.path, (), compress=compress)
        self._lock = threading.Lock()
        self._shut = False  # close() has run (_closed alone: no more writes, also after a failure)
        self.failure: str | None = None  # why the bag could not be written, once it could not
        # distinct sample stamps per stamped topic, in bounded memory: stamps within STAMP_WINDOW_NS of
        # the newest are held (stamp -> bit mask of the topics that carried it); older ones are counted
        # into the totals and dropped (sets of every stamp grew the recorder by 690 MB in a 30-minute soak)
        self._recent: dict[int, int] = {}
        self._newest = 0
        self._distinct: dict[str, int] = {}  # per topic, stamps counted out of the window
        self._samples = 0  # distinct stamps over all stamped topics, counted out of the window
        self._bit: dict[str, int] = {}
        self._stamped: dict[str, bool] = {}
        self._subscriptions = {}
        self._tap: TapReader | None = None
        self._tap_lock = threading.Lock()
        self._from_tap: dict[str, str] = {}  # resolved topic -> type, read from the tap
        if tap is not None:
            from flexlink.ros.tap import TapReader

            self._tap = TapReader(str(tap))
            for name, msgtype in topics.items():
                resolved = self.node.resolve_topic_name(name)
                if resolved in self._tap.topics:
                    self._track(resolved)
                    self._from_tap[resolved] = msgtype
        held = {n: m for n, m in topics.items() if gate and graph_role(n) == "joint_states"
                and self.node.resolve_topic_name(n) not in self._from_tap}
        for name, msgtype in topics.items():
            if name not in held and self.node.resolve_topic_name(name) not in self._from_tap:
                self._subscribe(name, msgtype)
        self._closed = False
        self._gate: Subscription | None = None
        tapped_states = [n for n in topics if graph_role(n) == "joint_states"
                         and self.node.resolve_topic_name(n) in self._from_tap]
        if gate and tapped_states:  # counted by the plant until time starts; best effort, nothing kept
            self._gate = self.node.create_subscription(
                message_class(topics[tapped_states[0]]), tapped_states[0], lambda _: None,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        if self._from_tap:
            self.node.create_timer(TAP_POLL, self._on_tap_timer)
        if held:
            graph = [s for t, s in self._subscriptions.items() if graph_role(t) in GATED or t == "/clock"]
            self.when_matched(graph, lambda: [self._subscribe(n, m) for n, m in held.items()])
        self.start()

    def _on_tap_timer(self) -> None:
        self.poll_tap()
        if self._gate is not None and any(
                graph_role(t) == "joint_states" and self._writer.counts.get(t) for t in self._from_tap):
            self.node.destroy_subscription(self._gate)  # time has started: the tap has the samples
            self._gate = None

    def _track(self, resolved: str) -> None:
        if resolved in self._bit:  # a tapped topic subscribed after all (its writer refused it): counts kept
            return
        self._distinct[resolved] = 0
        self._bit[resolved] = 1 << len(self._bit)
        self._stamped[resolved] = graph_role(resolved) in STAMPED  # decided once, not per message

    def _subscribe(self, name: str, msgtype: str) -> None:
        resolved = self.node.resolve_topic_name(name)
        self._track(resolved)
        self._subscriptions[resolved] = self.node.create_subscription(
            message_class(msgtype),
            name,
            lambda data, t=resolved, m=msgtype: self._on_message(t, m, data),
            ROSOUT_RECORD_QOS if resolved == "/rosout" else RECORD_QOS,
            raw=True,
        )

    def _on_message(self, topic: str, msgtype: str, data: bytes) -> None:
        now = time.time_ns()
        with self._lock:
            if self._closed or not self._write(topic, msgtype, now, data):
                return
            if self._stamped[topic]:
                sec, nsec = _STAMP.unpack_from(data, 4)
                self._count_stamp(self._bit[topic], sec * 1_000_000_000 + nsec)

    def _write(self, topic: str, msgtype: str, log_ns: int, data: bytes) -> bool:
        """One message into the bag (its topic added first); False once the bag cannot be written (the
        recording has stopped: :meth:`_failed`). Called with the lock held."""
        try:
            self._connect(topic, msgtype)
            self._writer.write(topic, log_ns, data)
        except OSError as err:
            self._failed(err)
            return False
        return True

    def _connect(self, topic: str, msgtype: str) -> None:
        """Add ``topic`` to the bag before its first message. Called with the lock held."""
        if topic not in self._writer.connections:
            self._writer.add_topic(self._describe(topic, msgtype))

    def _failed(self, err: OSError) -> None:
        """The bag cannot be written (a full disk): say so once, naming the bag, and record no more; the
        graph goes on (the recorder is an observer). Called with the lock held."""
        self._closed = True
        self.failure = (f"recording to {self.path} failed: {err.strerror or err}; the run goes on "
                        f"unrecorded; the bag is readable up to its last complete chunk (flexlink bag info "
                        f"{self.path} --recover NEW_BAG)")
        print(f"flexlink: {self.failure}", file=sys.stderr, flush=True)

    def poll_tap(self) -> None:
        """Write what the tapped publishers wrote since the last poll (the timer's, and a last one at
        :meth:`settle`); a stream found untappable is subscribed from then on."""
        with self._tap_lock:  # the timer's thread and settle's: one reader of the tap at a time
            if not self._closed:
                self._poll_tap()

    def _poll_tap(self) -> None:
        tap = self._tap
        assert tap is not None
        blocks, stamps = [], []
        for topic, msgtype in list(self._from_tap.items()):
            if topic not in tap.topics:  # its writer refused it: over DDS from now on
                del self._from_tap[topic]
                self._subscribe(topic, msgtype)
                continue
            records = tap.poll(topic)
            if not len(records):
                continue
            blocks += [(topic, records.wall_ns[index], rows) for index, rows in tap.rows(topic, records)]
            if self._stamped[topic]:
                stamps.append((self._bit[topic], records.stamp_ns))
        with self._lock:
            if self._closed or not blocks:
                return
            try:
                for topic, _, _ in blocks:
                    self._connect(topic, self._from_tap[topic])
                self._writer.write_blocks(blocks)  # the streams' batches merged by publish time
            except OSError as err:
                self._failed(err)
                return
            if stamps:
                self._count_stamps(stamps)

    def _count_stamps(self, stamps: list[tuple[int, np.ndarray]]) -> None:
        """:meth:`_count_stamp` of each distinct stamp of a tap poll (topic bit, stamps per topic) once,
        with the bits of the topics that carried it."""
        ns = np.concatenate([s for _, s in stamps])
        bits = np.concatenate([np.full(s.size, bit, np.int64) for bit, s in stamps])
        distinct, which = np.unique(ns, return_inverse=True)
        masks = np.zeros(distinct.size, np.int64)
        np.bitwise_or.at(masks, which, bits)
        for stamp, mask in zip(distinct.tolist(), masks.tolist(), strict=True):
            self._count_stamp(mask, stamp)

    def hears_over_dds(self, topic: str) -> bool:
        """``topic`` is subscribed over DDS now (not read from the tap, not held for the gate): a
        subscription the plant's start gate can count (``min_clock_subscribers`` for /clock)."""
        return self.node.resolve_topic_name(topic) in self._subscriptions

    def tap_lost(self) -> dict[str, int]:
        """Per tapped topic, samples the recorder fell too far behind to read."""
        return {t: self._tap.lost(t) for t in self._from_tap} if self._tap is not None else {}

    def _count_stamp(self, bits: int, ns: int) -> None:
        """Stamp ``ns`` carried by the topics of ``bits``."""
        self._recent[ns] = self._recent.get(ns, 0) | bits
        if ns > self._newest:
            self._newest = ns
            if len(self._recent) > STAMP_WINDOW_MAX:  # rarely: sweep what left the window
                self._flush_stamps(self._newest - STAMP_WINDOW_NS)

    def _flush_stamps(self, before: int) -> None:
        old = [k for k in self._recent if k < before]
        for k in old:
            mask = self._recent.pop(k)
            self._samples += 1
            for t, bit in self._bit.items():
                if mask & bit:
                    self._distinct[t] += 1

    def stamp_counts(self) -> tuple[dict[str, int], int]:
        """(distinct stamps per stamped topic, distinct stamps over them all) received so far."""
        with self._lock:
            self._flush_stamps(self._newest + 1)
            return {t: n for t, n in self._distinct.items() if self._stamped[t]}, self._samples

    def _describe(self, topic: str, msgtype: str) -> Topic:
        infos = self.node.get_publishers_info_by_topic(topic)
        type_hash = next(
            (str(i.topic_type_hash) for i in infos if str(i.topic_type_hash).startswith("RIHS01_")), None
        )
        offered = tuple(rosbag_qos(i.qos_profile) for i in infos)
        if not offered and topic in self._from_tap:  # a tapped topic before its writer was discovered
            offered = (rosbag_qos(CLOCK_QOS if topic == "/clock" else CONTROL_QOS),)
        return Topic(topic, msgtype, offered, type_hash)

    def received(self, topic: str) -> int:
        """Messages of ``topic`` written to the bag so far."""
        return self._writer.counts.get(topic, 0)

    def settle(self, quiet: float = 1.0, timeout: float = 10.0) -> None:
        """Wait until nothing has arrived for ``quiet`` s (queues drained), at most ``timeout`` s."""

        def total() -> int:
            if self._from_tap:
                self.poll_tap()
            with self._lock:
                return sum(self._writer.counts.values())

        wait_until_quiet(total, quiet, timeout)

    def close(self) -> None:
        """Stop recording and close the bag properly (metadata.yaml written); idempotent. After a write
        failure (:attr:`failure`) the bag is closed as far as the disk allows."""
        with self._lock:
            if self._closed and self._shut:
                return
            self._closed = self._shut = True
        self.stop()
        try:
            self._writer.close()
        except OSError as err:
            if self.failure is None:
                with self._lock:
                    self._failed(err)
        if self._tap is not None:
            with self._tap_lock:
                self._tap.close()

    def loss_report(self) -> list[tuple[str, int, int | None]]:
        """(topic, received, expected or None) per topic, as the module docstring explains: stamped topics
        count distinct stamps against every sample stamp seen on any stamped topic, torque_command counts
        messages against the controller/status stamps."""
        distinct, samples = self.stamp_counts()
        status = next((n for t, n in distinct.items() if graph_role(t) == "controller/status"), None)
        rows: list[tuple[str, int, int | None]] = []
        for topic in sorted(self._distinct):
            if distinct.get(topic):
                rows.append((topic, distinct[topic], samples))
            elif graph_role(topic) == "torque_command":
                rows.append((topic, self.received(topic), status))
            else:
                rows.append((topic, self.received(topic), None))
        return rows

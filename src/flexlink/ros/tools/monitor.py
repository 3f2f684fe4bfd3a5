"""Run monitors: collect joint_states and reference of a live graph and compute the Table V metrics.

Used by `flexlink launch --metrics` (and so by `make run`): the same metric functions as `flexlink
simulate`, with samples aligned by header stamp. Samples that never arrive are counted, not hidden.

Where the launch's own nodes publish both topics, :class:`TapMonitor` reads them from the launch's
shared-memory sample tap (flexlink.tap), as the recorder does: a DDS reader in the launcher's process
would cost the loop's process a delivery of each sample (on the virtual rig, 12-16 s runs had 0-39
command timeouts without such a reader and 117-300 with it, the hub off the move by up to 0.4 rad).
:class:`RunMonitor` subscribes over DDS: for a topic another host publishes (`--only`), or one its writer
could not tap.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
from sensor_msgs.msg import JointState

from flexlink import metrics
from flexlink.ros.qos import reliable
from flexlink.ros.tools.drain import wait_until_quiet
from flexlink.ros.tools.observer import ObserverNode
from flexlink_msgs.msg import Reference

# keep_last deep enough for a lockstep burst: a lagging monitor must not lose samples
MONITOR_QOS = reliable(10000)
TAP_POLL = 0.02  # s between reads of the tap (its ring holds 8 s of a 1 kHz stream)


def _stamp(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Samples:
    """The hub-and-modes positions of joint_states and the reference's position, by header stamp."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.states: dict[int, tuple[float, ...]] = {}
        self.references: dict[int, float] = {}

    def add(self, states: dict[int, tuple[float, ...]], references: dict[int, float]) -> None:
        with self._lock:
            self.states.update(states)
            self.references.update(references)

    def settle(self, quiet: float = 1.0, timeout: float = 10.0) -> None:
        """Wait until no sample has arrived for ``quiet`` s (the graph has drained), at most ``timeout`` s."""

        def total() -> int:
            with self._lock:
                return len(self.states) + len(self.references)

        wait_until_quiet(total, quiet, timeout)

    def table(self) -> tuple[dict[str, dict[str, float | None]], dict[str, int]]:
        """Table V metrics over the stamps that have both a state and a reference, and the counts."""
        with self._lock:
            common = sorted(set(self.states) & set(self.references))
            counts = {
                "joint_states": len(self.states),
                "reference": len(self.references),
                "aligned": len(common),
            }
            if len(common) < 2:
                return {}, counts
            t = np.array(common, dtype=float) * 1e-9
            q = np.array([self.states[k] for k in common])
            q_d = np.array([self.references[k] for k in common])
        return metrics.table_v(t - t[0], q_d, q), counts


class RunMonitor(ObserverNode):
    """Over DDS: an observer node (see flexlink.ros.tools.observer); ``samples`` holds what arrived."""

    observers = 1  # joint_states subscribers it adds to the plant's start condition

    def __init__(self, namespace: str = "") -> None:
        super().__init__("flexlink_monitor", namespace)
        self.samples = Samples()
        reference = self.node.create_subscription(Reference, "reference", self._on_reference, MONITOR_QOS)
        # joint_states last: the plant counts this subscription before it starts time (see observer)
        self.when_matched(
            [reference],
            lambda: self.node.create_subscription(JointState, "joint_states", self._on_state, MONITOR_QOS),
        )
        self.start()

    def _on_state(self, msg: JointState) -> None:
        self.samples.add({_stamp(msg): tuple(msg.position)}, {})

    def _on_reference(self, msg: Reference) -> None:
        self.samples.add({}, {_stamp(msg): msg.position})

    def close(self) -> None:
        self.stop()


class TapMonitor:
    """From the sample tap at ``path``, whose streams ``joint_states`` and ``reference`` (resolved topic
    names) the launch's nodes write; a thread reads them every TAP_POLL s from before the nodes start, so
    it needs no place in the plant's start condition. ``lost`` counts the records the reader missed."""

    observers = 0

    def __init__(self, path: str, joint_states: str, reference: str) -> None:
        from flexlink.ros.tap import TapReader

        self.samples = Samples()
        self._reader = TapReader(path)
        self._topics = (joint_states, reference)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="flexlink-tap-monitor", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(TAP_POLL):
            self.poll()

    def poll(self) -> None:
        """Take what the tap holds since the last read."""
        reader, (states, refs) = self._reader, self._topics
        s, r = reader.poll(states), reader.poll(refs)
        self.samples.add(
            dict(zip(s.stamp_ns.tolist(), map(tuple, reader.field(states, s, "position")), strict=True)),
            dict(zip(r.stamp_ns.tolist(), map(float, reader.field(refs, r, "position")), strict=True)))

    @property
    def lost(self) -> int:
        return sum(self._reader.lost(t) for t in self._topics)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join()
        self._reader.close()

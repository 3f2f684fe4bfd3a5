"""Run monitor: collects joint_states and reference of a live graph and computes the Table V metrics.

Used by `flexlink launch --metrics` (and so by `make run`): the same metric functions as `flexlink
simulate`, with samples aligned by header stamp. Samples that never arrive are counted, not hidden.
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


def _stamp(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class RunMonitor(ObserverNode):
    """An observer node (see flexlink.ros.tools.observer); ``table()`` gives the metrics of what arrived."""

    def __init__(self, namespace: str = "") -> None:
        super().__init__("flexlink_monitor", namespace)
        self._lock = threading.Lock()
        self.states: dict[int, tuple[float, ...]] = {}
        self.references: dict[int, float] = {}
        reference = self.node.create_subscription(Reference, "reference", self._on_reference, MONITOR_QOS)
        # joint_states last: the plant counts this subscription before it starts time (see observer)
        self.when_matched(
            [reference],
            lambda: self.node.create_subscription(JointState, "joint_states", self._on_state, MONITOR_QOS),
        )
        self.start()

    def _on_state(self, msg: JointState) -> None:
        with self._lock:
            self.states[_stamp(msg)] = tuple(msg.position)

    def _on_reference(self, msg: Reference) -> None:
        with self._lock:
            self.references[_stamp(msg)] = msg.position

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

    def close(self) -> None:
        self.stop()

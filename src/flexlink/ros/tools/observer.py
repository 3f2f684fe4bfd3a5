"""Observer nodes (the recorder, the run monitor): an rclpy node on its own context and spin thread, so it
watches a graph started elsewhere.

Start-up: in a launch the plant starts time once ``min_subscribers`` subscriptions on joint_states are
matched, the observers' included. An observer that subscribed to joint_states at once would count before
it had discovered the other nodes' writers and miss their first samples (on a loaded CI machine the
recorder got only the last 352 of 1001 controller/status). So an observer subscribes to joint_states
last, once each of its other subscriptions has a publisher matched (:meth:`ObserverNode.when_matched`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.subscription import Subscription

from flexlink.ros.executor import LeanExecutor

MATCH_POLL = 0.02  # s: discovery has no callback in rclpy, so matching is polled


class ObserverNode:
    """Owns ``node`` (named ``name``), its context and the thread spinning it. Subclasses create their
    subscriptions on ``node`` and then call :meth:`start`."""

    def __init__(self, name: str, namespace: str = "") -> None:
        self._context = Context()
        rclpy.init(context=self._context)
        self.node = Node(name, namespace=namespace or None, context=self._context)
        self._executor = LeanExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def when_matched(self, subscriptions: Iterable[Subscription], then: Callable[[], None]) -> None:
        """Call ``then`` (in the spin thread) as soon as each of ``subscriptions`` has a publisher matched."""
        pending = list(subscriptions)

        def check() -> None:
            if all(s.get_publisher_count() > 0 for s in pending):
                self.node.destroy_timer(timer)
                then()

        timer = self.node.create_timer(MATCH_POLL, check)

    def stop(self) -> None:
        """Stop spinning and release the node and its context."""
        self._executor.shutdown()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self.node.destroy_node()
        self._context.try_shutdown()

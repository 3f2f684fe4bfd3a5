"""A node's log at the cost of the message it writes: what the flexlink nodes log with on their loop.

rclpy's ``RcutilsLogger.log`` finds its caller with ``inspect.getframeinfo`` (source lines read, paths
resolved with a ``stat`` per component) before it checks a throttle: about 0.4-0.9 ms a call on these
machines, printed or not. A loop that falls behind logs (no command, stale input, disarmed, re-armed), and
at a millisecond a line its notes cost it the periods it is short of: a slow hour turns into a starved rig.
This logger hands the same record to the same rcutils call (console and /rosout, the node's logger name,
severity, the caller's function, file and line) with the caller taken from its frame, and throttles per call
site on the steady clock before it builds anything.

Uses rclpy 7.1's ``_rclpy.rclpy_logging_rcutils_log`` and ``rclpy_logging_logger_is_enabled_for`` (the calls
``RcutilsLogger.log`` ends in), as of rclpy 7.1.6 (Jazzy), pinned in requirements/runtime.txt;
tests/nodes/test_log.py pins the behaviour relied on (the record reaches /rosout with the node's name,
severity and caller; a throttled call costs no rcutils call).
"""

from __future__ import annotations

import sys
import time
from types import CodeType

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.impl.logging_severity import LoggingSeverity
from rclpy.node import Node

DEBUG, INFO, WARN, ERROR = (int(LoggingSeverity[s]) for s in ("DEBUG", "INFO", "WARN", "ERROR"))


class NodeLog:
    """``debug`` / ``info`` / ``warning`` / ``error`` of one node's logger; ``throttle`` (s): say a call
    site's line at most once per that time (the steady clock), as rclpy's ``throttle_duration_sec`` does."""

    def __init__(self, node: Node) -> None:
        self.name: str = node.get_logger().name
        self._next: dict[tuple[CodeType, int], float] = {}  # call site -> steady time it may speak again
        self.calls = 0  # records handed to rcutils (a test counts them)

    def debug(self, message: str, *, throttle: float | None = None) -> bool:
        return self._log(DEBUG, message, throttle)

    def info(self, message: str, *, throttle: float | None = None) -> bool:
        return self._log(INFO, message, throttle)

    def warning(self, message: str, *, throttle: float | None = None) -> bool:
        return self._log(WARN, message, throttle)

    def error(self, message: str, *, throttle: float | None = None) -> bool:
        return self._log(ERROR, message, throttle)

    def _log(self, severity: int, message: str, throttle: float | None) -> bool:
        """True if the record was handed on (enabled and not throttled)."""
        if not _rclpy.rclpy_logging_logger_is_enabled_for(self.name, severity):
            return False
        caller = sys._getframe(2)  # noqa: SLF001 - the frame of the call site (not this module's)
        if throttle is not None:
            site = (caller.f_code, caller.f_lasti)
            now = time.monotonic()
            if now < self._next.get(site, 0.0):
                return False
            self._next[site] = now + throttle
        self.calls += 1
        code = caller.f_code
        _rclpy.rclpy_logging_rcutils_log(severity, self.name, message, code.co_name, code.co_filename,
                                         caller.f_lineno)
        return True

"""The ``main()`` of every flexlink node: init with the command line, spin, shut down safely.

Exit codes: 0 normal end (Ctrl-C / SIGTERM, external shutdown, or the node finished its run), 1 the node
failed at run time, 2 refused start-up parameters (the message says which and why).

Shutdown order: stop spinning, flush the publishers (:func:`flush_publishers`), destroy the node, shut the
context down. rclpy's own signal handlers would shut the context down at the signal, before anything can
be flushed, so they are replaced by Python's: SIGINT and SIGTERM raise KeyboardInterrupt in the spin loop,
which wakes at least every ``SIGNAL_POLL`` s to let it (the wait itself is in C). Every node of a process
is flushed, then destroyed.
"""

from __future__ import annotations

import dataclasses
import gc
import os
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from flexlink.errors import FlexlinkError, ParameterError
from flexlink.proc import die_with_parent, install_signal_handlers, parent_died, stop_requested
from flexlink.ros.executor import CallbackError, LeanExecutor
from flexlink.ros.transport import apply_udp_only
from flexlink.rt import NORMAL, RealtimeSettings, apply_realtime, problems_message
from flexlink.tap import TAP_ENV

# How long a finishing node waits for its reliable subscribers to acknowledge what it published. Samples a
# slow subscriber (a recorder on a loaded machine) has not yet received, or lost from a full transport
# buffer and not yet repaired (Fast DDS re-sends on its heartbeat, every 3 s by default), vanish with the
# writer when the process exits. A subscriber that died (SIGKILL) stays matched until DDS notices, so it is
# waited for this long; below the launcher's STOP_GRACE, and a second signal ends the wait at once.
FLUSH_TIMEOUT = 5.0
# ... unless the launcher died: its nodes end within a second of it (issue 10), their subscribers dying too
ORPHAN_FLUSH_TIMEOUT = 0.5
SIGNAL_POLL = 0.05  # s: the longest a signal waits for the spin loop when the node is idle
# FLEXLINK_INTRA=0: every message over DDS, also between the nodes of one process (flexlink.ros.intra), to
# compare the two paths or to rule the local one out
INTRA_ENV = "FLEXLINK_INTRA"


def flush_publishers(node: Node, timeout: float = FLUSH_TIMEOUT) -> bool:
    """Wait, at most ``timeout`` s in all, until every reliable subscriber has acknowledged every sample
    ``node`` published; True if they all did."""
    end = time.monotonic() + timeout
    acked = True
    for publisher in node.publishers:
        left = max(0.0, end - time.monotonic())
        acked = publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and acked
    return acked


def _attach_tap(nodes: Sequence[Node]) -> Any:
    """The launch's sample tap (``FLEXLINK_TAP``, flexlink.ros.tap) on ``nodes``' loop-topic publishers, if
    it has one: its writers, to flush when the nodes stop (None without a tap)."""
    path = os.environ.get(TAP_ENV)
    if not path:
        return None
    from flexlink.ros.tap import attach  # (a process outside a launch never loads it)

    return attach(nodes, path)


def _refusal(err: Exception) -> str:
    """rclpy's start-up refusal without its wrapping: "Invalid parameter value (-1.0) for parameter. Reason:
    Parameter Ks out of range ...: Ks" -> "Ks: out of range Min: 0.0, Max: inf, value: -1.0"."""
    text = str(err)
    if not isinstance(err, InvalidParameterValueException) or "Reason: " not in text:
        return text
    reason, _, name = text.split("Reason: ", 1)[1].rpartition(": ")  # rclpy appends ": NAME"
    reason = reason.removeprefix(f"Parameter {name} ")
    return reason if reason.startswith(f"{name}:") else f"{name}: {reason}"


def executor_settings(realtime: RealtimeSettings, nodes: Sequence[Node]) -> RealtimeSettings:
    """``realtime`` with at least the SCHED_FIFO priority a node asks of the executor thread of its process
    (``executor_priority``: the hardware bridge, whose loop thread waits for the GIL this thread holds), so
    a node run alone in a process (``--layout processes``, ``ros2 run``) gets what a container gives it."""
    wanted = max((getattr(n, "executor_priority", 0) for n in nodes), default=0)
    if wanted <= realtime.thread_priority:
        return realtime
    return dataclasses.replace(realtime, thread_priority=wanted)


def udp_only(node_classes: Sequence[Any]) -> bool:
    """Whether a process holding these node classes must use DDS over UDP only: a class says so with
    ``DDS_UDP_ONLY = True`` (the hardware bridge; flexlink.ros.transport)."""
    return any(getattr(cls, "DDS_UDP_ONLY", False) for cls in node_classes)


def run_node(node_factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Run one node in its own process until shutdown and return the exit code (see :func:`run_nodes`)."""
    return run_nodes([node_factory], args, udp=udp_only([node_factory]))


def _close(nodes: Sequence[Node], tap: Any) -> None:
    """The nodes' end, spinning over: each stopped (before anything that can wait), the tap's last batch
    written, each node's publishers flushed (one budget for the process) and the node destroyed."""
    for node in nodes:
        stop = getattr(node, "stop", None)
        if callable(stop):
            stop()
    if tap is not None:
        tap.flush()  # the last batch of each tapped publisher (the recorder reads it after we end)
    flush = FLUSH_TIMEOUT
    if parent_died():  # nobody reads our output any more: a write would raise BrokenPipeError
        flush = ORPHAN_FLUSH_TIMEOUT
        sys.stdout = sys.stderr = open(os.devnull, "w")  # noqa: SIM115 - until the process ends
    end = time.monotonic() + flush  # one budget for all the nodes of the process
    for node in nodes:
        try:
            if rclpy.ok() and not flush_publishers(node, max(0.0, end - time.monotonic())):
                print(f"warning: a subscriber of {node.get_name()} did not acknowledge everything within "
                      f"{flush:g} s; what it had not received is lost with this process", file=sys.stderr)
        except KeyboardInterrupt:
            print("warning: flushing the publishers interrupted by a second signal", file=sys.stderr)
        node.destroy_node()
    rclpy.try_shutdown()


def run_nodes(node_factories: Sequence[Callable[[], Node]], args: Sequence[str] | None = None,
              realtime: RealtimeSettings = NORMAL, udp: bool = False) -> int:
    """Run nodes in this process, on one :class:`~flexlink.ros.executor.LeanExecutor`, until shutdown;
    return the exit code.

    ``args`` is the full command line (``sys.argv``); ``--ros-args`` in it are honoured by every node
    (``-p``, ``--params-file``, ``-r`` remaps, ``__ns``, ``__node``). A node with a ``done`` attribute (an
    rclpy Future) ends the process when the future completes; its result, if an int, is the exit code.
    A node with a ``stop()`` method is stopped right after spinning ends, before anything that can wait
    (the hardware bridge puts its output to 0 V there). A callback that raises ends the process with exit 1
    and the traceback, naming the node (:class:`~flexlink.ros.executor.CallbackError`). ``realtime`` settings
    apply to the executor (calling) thread once the nodes exist; what cannot be applied is one warning.
    ``udp`` makes the process's DDS participant use UDP only (:func:`flexlink.ros.transport.apply_udp_only`,
    before the middleware starts).
    """
    if udp and (warning := apply_udp_only()):
        print(f"warning: {warning}", file=sys.stderr)
    rclpy.init(args=list(sys.argv if args is None else args), signal_handler_options=SignalHandlerOptions.NO)
    install_signal_handlers()  # whatever was inherited (flexlink.proc)
    die_with_parent()  # started by the launcher: end with it, however it died
    nodes: list[Node] = []
    tap = None
    executor = LeanExecutor(max_wait=SIGNAL_POLL, intra_process=os.environ.get(INTRA_ENV, "1") != "0")
    code = 0
    try:
        for factory in node_factories:
            nodes.append(factory())
            executor.add_node(nodes[-1])
        tap = _attach_tap(nodes)  # a launch's view and recorder read the loop topics there, not over DDS
        if tap is not None:
            executor.on_idle.append(tap.flush)  # between samples, not inside one's chain
        # start-up objects (numba, numpy, message types) to the permanent generation: the collector then
        # scans only what the loop allocates, and a full collection costs microseconds, not milliseconds
        gc.collect()
        gc.freeze()
        problems = apply_realtime(executor_settings(realtime, nodes))
        if problems:
            print(f"warning: {problems_message(problems)}", file=sys.stderr)
        dones = [d for d in (getattr(n, "done", None) for n in nodes) if d is not None]
        finished = None
        while rclpy.ok() and finished is None:
            executor.spin_once()
            finished = next((d for d in dones if d.done()), None)
        if finished is not None and isinstance(finished.result(), int):
            code = finished.result()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, InvalidParameterValueException, InvalidParameterTypeException) as err:
        print(f"refused parameters: {_refusal(err)}", file=sys.stderr)
        code = 2
    except CallbackError as err:
        traceback.print_exception(err.__cause__ or err, file=sys.stderr)
        print(f"error: {err}", file=sys.stderr)
        code = 1
    except FlexlinkError as err:
        print(f"error: {err}", file=sys.stderr)
        code = 1
    except RuntimeError:
        if not stop_requested():  # a signal that pybind11 turned into a RuntimeError is the signal
            raise
    finally:
        executor.shutdown()
        _close(nodes, tap)
    if parent_died():
        # orphaned: the nodes are stopped, flushed and destroyed; the interpreter's own teardown (DDS and
        # module finalizers) took another 1.5 s here, beyond the second a node may outlive its launcher
        os._exit(code)
    return code

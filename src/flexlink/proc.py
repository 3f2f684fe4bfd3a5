"""Process life cycle shared by every flexlink process: signal handlers whatever was inherited, and ending
with the launcher however it died.

- A shell starts a background job with SIGINT ignored, and Python then installs no KeyboardInterrupt handler
  of its own, so `kill -INT` from a script did nothing to a backgrounded `flexlink launch` (issue 10).
  :func:`install_signal_handlers` makes SIGINT and SIGTERM raise KeyboardInterrupt in every case.
- A node started by the launcher gets the launcher's pid in ``FLEXLINK_PARENT_PID``; :func:`die_with_parent`
  asks the kernel (Linux prctl PR_SET_PDEATHSIG) to send SIGHUP when that parent dies, SIGKILL and
  out-of-memory kills included, so the node ends the way SIGTERM ends it (the bridge puts 0 V first), and
  sends it at once if the parent is already gone (it died before the call). The signal follows the death of
  the parent *thread* that started the child, so the launcher starts its processes from its main thread.
  SIGHUP, not SIGTERM, so that the node knows it is orphaned (:func:`parent_died`) and keeps its final
  flush short: when a multi-threaded launcher is killed, its main thread can die first, and the child then
  still sees the launcher's pid as its parent until the other threads are gone (measured: a 5 s flush).
  A terminal's hangup (a closed SSH session) ends any flexlink process the same clean way.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import faulthandler
import os
import signal
import sys

PARENT_ENV = "FLEXLINK_PARENT_PID"
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


_hung_up = False  # SIGHUP came: the launcher (or the terminal) is gone
_stopped = False  # SIGINT, SIGTERM or SIGHUP came


def _interrupt(signum: int, _frame: object) -> None:
    global _stopped
    _stopped = True
    raise KeyboardInterrupt(f"signal {signum}")


def _hangup(signum: int, _frame: object) -> None:
    global _hung_up, _stopped
    _hung_up = _stopped = True
    raise KeyboardInterrupt(f"signal {signum}: hangup (the launcher or the terminal is gone)")


def stop_requested() -> bool:
    """True once a stop signal came. pybind11 turns a KeyboardInterrupt raised while it converts a call's
    arguments (rclpy's take_message) into "RuntimeError: Unable to convert call argument '0' to Python
    object": a node told apart that error from a real one by this (seen once: the bridge stopped by
    SIGTERM printed a traceback)."""
    return _stopped


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt, whatever the process inherited; SIGHUP too, noting that
    the parent is gone (main thread only). SIGUSR1 prints every thread's Python stack to stderr and the
    process goes on (faulthandler: it works while the main thread is blocked in C), to see where a hung
    node waits."""
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGHUP, _hangup)
    try:  # the process's own stderr: a caller's replacement (pytest's capture) may have no descriptor
        faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)
    except (AttributeError, ValueError, OSError):  # no stderr descriptor at all (pythonw, closed fd 2)
        pass


def child_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a process this one starts and that must not outlive it."""
    return {**(os.environ if env is None else env), PARENT_ENV: str(os.getpid())}


def parent_died() -> bool:
    """True after a hangup, or if this process was started by a launcher (``FLEXLINK_PARENT_PID``) that is
    gone."""
    text = os.environ.get(PARENT_ENV, "")
    return _hung_up or (text.isdigit() and os.getppid() != int(text))


def die_with_parent(sig: int = signal.SIGHUP) -> bool:
    """If ``FLEXLINK_PARENT_PID`` names this process's parent, have ``sig`` sent when it dies; True if armed.

    Without the variable (a node started by hand, `flexlink run`, a test) nothing changes. Where prctl is
    not available (not Linux) it warns once and returns False."""
    text = os.environ.get(PARENT_ENV)
    if not text:
        return False
    try:
        parent = int(text)
    except ValueError:
        print(f"warning: {PARENT_ENV}={text!r} is not a process id; not watching the parent", file=sys.stderr)
        return False
    if not sys.platform.startswith("linux"):
        print("warning: this platform has no parent-death signal; a killed launcher leaves this process",
              file=sys.stderr)
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        print(f"warning: prctl(PR_SET_PDEATHSIG) failed: {os.strerror(ctypes.get_errno())}", file=sys.stderr)
        return False
    if os.getppid() != parent:  # the launcher died before prctl: act as if the signal had come
        os.kill(os.getpid(), sig)
    return True

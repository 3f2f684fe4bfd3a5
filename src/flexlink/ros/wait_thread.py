"""The thread that blocks in rcl_wait for :class:`flexlink.ros.executor.LeanExecutor` while the executor's
own thread sleeps on a condition variable (the executor's docstring: why). Uses rclpy 7.1's wait set handle
(``_rclpy.WaitSet.wait``), as the executor does."""

from __future__ import annotations

import threading
from typing import Any

# ns: the longest the wait thread's rcl_wait lasts (the executor's guard condition wakes it sooner for a
# rebuild or shutdown; this bounds a lost wake)
WAIT_THREAD_TIMEOUT = 1_000_000_000


class WaitThread:
    """The thread that blocks in rcl_wait on the executor's wait set, so the executor thread itself sleeps
    on a condition variable: an rcl_wait costs about 100 us of CPU whatever it waits for (Fast DDS, 2-core
    VM in a slow hour; with two guard conditions as with 34 entities), once per sample when the executor
    slept in it until a realtime deadline; a timed wait on a lock costs what a sleep does, and the chain of
    local deliveries after a tick checks for DDS work without a wait(0).

    One wait at a time, in turns, as a state under one lock (a signal may interrupt the executor thread
    anywhere, and the state stays right): ``idle``, the wait set is the executor's; :meth:`arm` hands it a
    filled set (``armed``); its wait returned (``done``), and :meth:`collect` gives the set back (``idle``).
    It holds no reference to the executor (an executor dropped without shutdown leaves only this thread,
    blocked)."""

    def __init__(self) -> None:
        self._cv = threading.Condition(threading.Lock())
        self.state = "idle"
        self._handle: Any = None
        self._stop = False
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None  # what the last wait raised, re-raised by the executor
        self.waits = 0  # rcl_waits done (tests check that a periodic tick needs none)
        self._poked = False  # a local delivery was queued while armed: the executor's collect returns

    def arm(self, handle: Any) -> None:
        with self._cv:
            self._handle, self.state = handle, "armed"
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="flexlink-rcl-wait", daemon=True)
                self._thread.start()
            self._cv.notify_all()

    def poke(self) -> bool:
        """End the executor's :meth:`collect` now, the wait going on (a message for a local subscription
        was queued by another thread: a notify, where a guard condition would cost an rcl_wait's return);
        False if no wait is armed (the caller triggers the executor's guard condition instead)."""
        with self._cv:
            if self.state != "armed":
                return False
            self._poked = True
            self._cv.notify_all()
            return True

    def collect(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the armed wait to return, or for a :meth:`poke`; True if the wait
        returned (the set is idle again)."""
        with self._cv:
            if self.state == "armed" and timeout > 0.0 and not self._poked:
                self._cv.wait(timeout)
            self._poked = False
            if self.state == "done":
                self.state = "idle"
                return True
            return False

    def _run(self) -> None:
        while True:
            with self._cv:
                while self.state != "armed" and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                handle = self._handle
            try:
                handle.wait(WAIT_THREAD_TIMEOUT)  # releases the GIL
            except BaseException as exc:  # noqa: BLE001 (handed to the executor thread)
                self.error = exc
            with self._cv:
                self.waits += 1
                self.state = "done"
                self._cv.notify_all()

    def stop(self) -> None:
        """End the thread (the wait set idle)."""
        with self._cv:
            self._stop = True
            self._handle = None
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

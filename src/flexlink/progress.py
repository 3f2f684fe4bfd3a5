"""Progress of long work on a terminal: one status line redrawn in place, nothing when not a terminal.

`flexlink launch`, `simulate`, `analyze` and `reproduce` show simulated time, real-time factor and ETA
this way on an interactive terminal; in a pipe, a file or CI the output is exactly what it was without.
Other output (a node's log line) goes through :meth:`StatusLine.wrap`, which lifts the status line off
before the text and puts it back after, so the two never garble each other.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import TextIO

CLEAR = "\r\033[K"  # carriage return, erase to the end of the line


def eta_text(done: float, total: float | None, rate: float | None) -> str:
    """'3.0/10 s, 2.10x real time, ETA 3 s': ``done`` of ``total`` simulated s at ``rate`` simulated s per
    wall s (None: not known yet)."""
    text = f"{done:.1f}" + (f"/{total:g} s" if total else " s")
    if rate is not None and rate > 0:
        text += f", {rate:.2f}x real time"
        if total:
            text += f", ETA {max(total - done, 0.0) / rate:.0f} s"
    return text


class StatusLine:
    """A status line on ``stream`` (standard error by default), active only when it is a terminal."""

    def __init__(self, label: str, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.label = label
        self.active = bool(getattr(self.stream, "isatty", lambda: False)())
        self._text = ""
        self._drawn = False  # the status is on the screen now
        self._partial = False  # other output has written part of a line: the status waits for its end
        self._lock = threading.Lock()

    def show(self, text: str) -> None:
        if not self.active:
            return
        with self._lock:
            self._text = text
            if not self._partial:
                self.stream.write(f"{CLEAR}{self.label}: {text}")
                self.stream.flush()
                self._drawn = True

    def clear(self) -> None:
        """Take the line off (the work is done); later output starts on a clean line."""
        if not self.active:
            return
        with self._lock:
            if self._drawn:
                self.stream.write(CLEAR)
                self.stream.flush()
            self._text, self._drawn = "", False

    def wrap(self, out: TextIO) -> TextIO:
        """``out`` with the status line lifted around each complete line written to it."""
        return out if not self.active else _Lifted(self, out)


class _Lifted:
    """A text stream that clears the status line before a line and redraws it after (see StatusLine)."""

    def __init__(self, status: StatusLine, out: TextIO) -> None:
        self._status, self._out = status, out

    def write(self, text: str) -> int:
        s = self._status
        with s._lock:
            if s._drawn:
                s.stream.write(CLEAR)
                s.stream.flush()
                s._drawn = False
            n = self._out.write(text)
            self._out.flush()
            if text:
                s._partial = not text.endswith("\n")
            if not s._partial and s._text:  # a fresh line: the status goes back here
                s.stream.write(f"{CLEAR}{s.label}: {s._text}")
                s.stream.flush()
                s._drawn = True
        return n

    def flush(self) -> None:
        self._out.flush()

    def isatty(self) -> bool:
        return bool(self._out.isatty())


class Ticker:
    """Calls ``tick()`` every ``period`` s on a daemon thread until :meth:`stop`; shows what it returns."""

    def __init__(self, status: StatusLine, tick: Callable[[], str] | None, period: float = 0.5,
                 on_stop: Callable[[], None] | None = None) -> None:
        self._status, self._tick, self._period, self._on_stop = status, tick, period, on_stop
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        if status.active:
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            text = self._tick() if self._tick is not None else ""
            if text:
                self._status.show(text)

    def stop(self) -> None:
        """Stop ticking and take the line off; idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._status.clear()
        if self._on_stop is not None:
            self._on_stop()

"""The virtual board in a process of its own: a card is hardware outside the bridge's process, so a bridge
that dies (SIGKILL, a crash) leaves the board's watchdog to put 0 V, as on the rig.

:class:`RemoteBoard` is the bridge's side (the :class:`~flexlink.hw.board.Board` contract); it starts
``python -m flexlink.hw.board_process`` with one end of a Unix SOCK_SEQPACKET pair (message boundaries,
and an end of file when the peer is gone, however it died). The board process keeps the 1/period sample
clock on its monotonic clock (absolute deadlines), runs :class:`~flexlink.hw.virtual.VirtualBoard`'s
physics one period per sample with the output held, and sends every sample; between samples it takes the
bridge's writes. The watchdog counts the samples offered since the last write (:func:`serve`).

Messages: a sample is ``SAMPLE`` (index k, encoder counts, gauge volts, watchdog expired and command expired
since the last sample sent); a write is ``WRITE`` (volts, and the sample index at which its hold runs out,
counted from the sample the bridge last read, whenever the write arrives; -1: none); the board says ``READY``
once its physics is compiled. A reader late by m periods finds m + 1 samples queued and takes the newest
(``missed`` = m, the flags of the skipped ones kept): the card's contract.

The link closed: the board goes on with its output held until the last write's hold ends or the watchdog
expires (or at once if the output is 0 V), prints one line saying which put 0 V how long after the last
write (board time) and the longest the bridge went without writing while the output was on (how near it
came to the watchdog), and exits 0.
It ignores SIGINT (a terminal's Ctrl-C reaches its process group; a card never sees it: the bridge's
stop writes 0 V and closes the link) and ends on SIGTERM or SIGHUP at 0 V. Its last line also says the CPU
time it took (what the emulation costs the machine; a card costs the host nothing).
"""

from __future__ import annotations

import json
import math
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from dataclasses import asdict
from typing import Any

from flexlink.errors import FlexlinkError
from flexlink.hw.board import DAC_RANGE, BoardError, BoardSample, quantise
from flexlink.hw.virtual import VirtualBoard
from flexlink.model.arm import ArmParameters

SAMPLE = struct.Struct("<qqd??")  # k, encoder counts, gauge volts, watchdog expired, command expired
WRITE = struct.Struct("<dq")  # volts, sample index at which the hold runs out (NO_HOLD: none)
NO_HOLD = -1
READY = b"ready"
#: the board process's last line when the link closed with the output on: what put 0 V, and when (board ms)
ZERO_VOLTS_LINE = re.compile(r"the link closed; (the board watchdog|the command's hold) put 0 V ([\d.]+) ms "
                             r"after the last write")
#: the board process's last line when the link closed with the output already at 0 V (the bridge put it)
CLOSED_AT_ZERO_LINE = "virtual board: the link closed at 0 V;"
START_TIMEOUT = 60.0  # s for the board process to import and compile its physics (a loaded machine)
READ_TIMEOUT = 1.0  # s without a sample: the board process is gone or stalled


class RemoteBoard:
    """The Board contract over the link to a board process running ``VirtualBoard(**config)`` paced."""

    def __init__(self, config: dict[str, Any]) -> None:
        self.period = float(config["period"])
        self.config = config
        self._sock: socket.socket | None = None
        self._proc: subprocess.Popen | None = None
        self._k = 0
        self._closed = False

    def start(self) -> None:
        if self._sock is not None:
            raise BoardError("virtual board process: already started")
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "flexlink.hw.board_process", str(theirs.fileno()),
                 json.dumps({**self.config, "arm": asdict(self.config["arm"])})],
                pass_fds=(theirs.fileno(),),
            )
        finally:
            theirs.close()
        self._sock = ours
        ready = select.select((ours,), (), (), START_TIMEOUT)[0]
        if ready and ours.recv(64) == READY:
            return
        if not ready:
            self._proc.kill()
        self._end()  # an end of file (the process ended) or no answer: reaped
        why = (f"exited with code {self._proc.returncode}; its output is above" if ready
               else f"no answer in {START_TIMEOUT:g} s")
        raise BoardError(f"virtual board process: not ready ({why})")

    def read(self) -> BoardSample:
        sock = self._link()
        # a blocking socket, its wait a select: with a socket timeout, Python retries MSG_DONTWAIT until
        # the timeout, so the drain below would follow a 1 kHz board for ever
        if not select.select((sock,), (), (), READ_TIMEOUT)[0]:
            raise BoardError(f"virtual board process: no sample for {READ_TIMEOUT:g} s")
        data = sock.recv(SAMPLE.size)
        if not data:
            raise BoardError("virtual board process: the link closed (the board process ended)")
        k, counts, gauge, expired, command_expired = SAMPLE.unpack(data)
        while True:  # the newest of those queued: a late reader skips, as on the card
            try:
                data = sock.recv(SAMPLE.size, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            if not data:
                break  # the next read says the link closed
            k, counts, gauge, flag, command_flag = SAMPLE.unpack(data)
            expired, command_expired = expired or flag, command_expired or command_flag
        missed, self._k = k - self._k - 1, k
        return BoardSample(k * self.period, counts, gauge, missed, expired, command_expired)

    def write(self, volts: float, hold: int | None = None) -> float:
        sock = self._link()
        if not math.isfinite(volts):
            raise BoardError(f"virtual board: refusing to write a non-finite voltage {volts!r}")
        out = quantise(volts, DAC_RANGE)
        try:
            sock.send(WRITE.pack(out, NO_HOLD if hold is None else self._k + hold))
        except OSError as err:
            raise BoardError(f"virtual board process: the link failed ({err})") from None
        return out

    def close(self) -> None:
        """0 V, then the link closed and the board process reaped; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._sock is not None:
            try:
                self._sock.send(WRITE.pack(0.0, NO_HOLD))
                # an end of file after the 0 V (a close with samples unread would reset the link, and
                # the board could see the reset before the write)
                self._sock.shutdown(socket.SHUT_WR)
            except OSError:
                pass  # the board process is gone: its watchdog (or its end) put 0 V
        self._end()

    def _end(self) -> None:
        if self._proc is not None:
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        if self._sock is not None:
            self._sock.close()

    def _link(self) -> socket.socket:
        if self._sock is None or self._closed:
            raise BoardError("virtual board process: not started" if self._sock is None
                             else "virtual board process: closed")
        return self._sock


class _Stop(Exception):
    pass


def _stop(signum: int, _frame: object) -> None:
    raise _Stop(signal.Signals(signum).name)


class _Link:
    """The board process's end of the link: writes taken as they come, the end of file noted."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.open = True

    def writes(self) -> list[tuple[float, int]]:
        """The writes (volts, hold's end) queued now (non-blocking); an end of file or a reset closes
        the link."""
        out = []
        while self.open:
            try:
                data = self.sock.recv(WRITE.size, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            except OSError:  # reset: the bridge died with samples unread
                data = b""
            if not data:
                self.open = False
            else:
                out.append(WRITE.unpack(data))
        return out

    def wait(self, until: float) -> None:
        """Until the monotonic time ``until`` or a message, whichever first."""
        wait = until - time.monotonic()
        if self.open and wait > 0.0:
            select.select((self.sock,), (), (), wait)


def serve(sock: socket.socket, config: dict[str, Any]) -> str:
    """The board process's loop (see the module docstring); returns the line it ends with.

    The watchdog counts what the bridge could have answered: while linked, a sample sent without a write
    since; a late board process that runs m + 1 periods at once sends one sample, so its own lateness (an
    emulation's, a card has none) is not the bridge's. Once the link is closed it counts board periods."""
    board = VirtualBoard(**{**config, "arm": ArmParameters(**config["arm"]), "paced": False,
                            "watchdog": math.inf})
    h = board.period
    expiry = max(1, round(config["watchdog"] / h))  # periods
    board.start()
    link = _Link(sock)
    sock.send(READY)
    t0 = time.monotonic()
    idle = 0  # periods (samples offered, while linked) without a write
    longest = 0  # the most idle periods with the output on: how near the bridge came to the watchdog
    zeroed: tuple[str, int] | None = None  # what put 0 V since the last write, and idle then
    try:
        while True:
            due = t0 + (board.index + 1) * h
            while True:  # the writes queued, then those that come before the deadline
                for volts, until in link.writes():
                    if board.volts != 0.0:
                        longest = max(longest, idle)
                    board.write(volts, None if until == NO_HOLD else until - board.index)
                    idle, zeroed = 0, None
                if not link.open or time.monotonic() >= due:
                    break
                link.wait(due)
            if not link.open:
                waited = f"the longest wait for a write with the output on: {longest} of {expiry} periods"
                if board.volts == 0.0:
                    if zeroed is None:
                        return f"{CLOSED_AT_ZERO_LINE} {waited}"
                    return (f"virtual board: the link closed; {zeroed[0]} put 0 V "
                            f"{zeroed[1] * h * 1e3:.1f} ms after the last write; {waited}")
                time.sleep(max(0.0, due - time.monotonic()))
            late = max(0, int((time.monotonic() - t0) / h) - board.index - 1) if link.open else 0
            expired = command_expired = False
            for _ in range(late + 1):  # the periods the process was late for, output held
                if idle >= expiry and board.volts != 0.0:
                    board.write(0.0)
                    expired, zeroed = True, ("the board watchdog", idle)
                s = board.read()  # one period (unpaced)
                if s.command_expired:
                    command_expired, zeroed = True, ("the command's hold", idle)
                if not link.open:
                    idle += 1
            if link.open:
                idle += 1
                try:
                    sock.send(SAMPLE.pack(board.index, s.encoder_counts, s.gauge_volts, expired,
                                          command_expired))
                except OSError:
                    link.open = False
    except _Stop as why:
        return f"virtual board: {why}: 0 V"
    finally:
        board.close()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGHUP, _stop)
    start = time.monotonic()
    sock = socket.socket(fileno=int(argv[0]))
    code = 0
    try:
        line = serve(sock, json.loads(argv[1]))
    except _Stop as why:  # before the loop: nothing was written
        line = f"virtual board: {why} while starting"
    except FlexlinkError as err:  # a configuration the board refuses
        line, code = f"virtual board: {err}", 2
    # what the emulation cost (a card costs the host nothing): CPU and wall time of this process
    print(f"{line}; {time.process_time():.2f} s of CPU in {time.monotonic() - start:.2f} s", file=sys.stderr,
          flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())

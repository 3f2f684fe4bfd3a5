"""A `flexlink launch` run in a subprocess, shared by the benchmarks and the fault campaign: its output
line by line, its processes by name, the per-process CPU while it runs, the plant's or bridge's run
summary, and the bridge's statuses from a recorded bag."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path


def cpu_ticks(pid: int) -> int:
    """utime + stime of a process [clock ticks]."""
    with open(f"/proc/{pid}/stat") as handle:
        fields = handle.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


def _ticks(pid: int) -> int | None:
    """cpu_ticks, or None for a process that has ended."""
    try:
        return cpu_ticks(pid)
    except (FileNotFoundError, ProcessLookupError):
        return None


def _children(pid: int) -> list[int]:
    """The child pids of process ``pid``, over its threads; a thread or child that ends while they are read
    (a graph shutting down) is left out."""
    out = []
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except FileNotFoundError:
        return out
    for task in tasks:
        try:
            out += [int(child) for child in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return out


def _cmdline(pid: int) -> list[bytes]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except (FileNotFoundError, ProcessLookupError):
        return []


def _boards(pid: int) -> dict[str, int]:
    """The virtual board processes (flexlink.hw.board_process) that process ``pid`` started."""
    boards = [c for c in _children(pid) if b"flexlink.hw.board_process" in b"\0".join(_cmdline(c))]
    return {"virtual board": boards[-1]} if boards else {}


class Run:
    """``flexlink launch`` in a subprocess: its output, the per-process CPU of the graph while it runs."""

    def __init__(self, *args: str, env: dict[str, str] | None = None) -> None:
        self.popen = subprocess.Popen(
            [str(Path(sys.executable).with_name("flexlink")), "launch", *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True,
        )
        self.lines: list[str] = []
        self._cpu: dict[str, tuple[float, int]] = {}
        self.cpu_ms_per_s: dict[str, float] = {}

    def children(self) -> dict[str, int]:
        """Process name (as the launcher prefixes its output; "view" for the live view) -> pid, for the
        launcher's children, and the launcher itself (which runs the recorder with --record)."""
        out = {"launcher": self.popen.pid}
        for pid in _children(self.popen.pid):
            argv = _cmdline(pid)
            if not argv:  # ended while read
                continue
            names = [a.decode().split("__node:=")[1] for a in argv if a.startswith(b"__node:=")]
            comps = [a.decode().rsplit(":", 1)[1] for a in argv if b"/" in a and b":" in a
                     and not a.startswith(b"/")]
            view = argv[2:4] == [b"flexlink", b"view"]  # `python -m flexlink view ...`, started by --view
            out["+".join(comps) if comps else (names[0] if names else "view" if view else str(pid))] = pid
            out.update(_boards(pid))
        return out

    def wait(self, mark_after: str, timeout: float = 900, on_mark: Callable[[], None] | None = None) -> int:
        """Read the output to the end; each process's CPU is sampled from the line containing ``mark_after``
        (or from now, if a caller read that line already) to the first "run summary" line, as the
        difference of /proc counters; ``on_mark`` is called there."""
        assert self.popen.stdout is not None

        def mark() -> None:
            if on_mark is not None:
                on_mark()
            now = time.monotonic()
            self._cpu = {name: (now, ticks) for name, pid in self.children().items()
                         if (ticks := _ticks(pid)) is not None}

        # a caller that read the output up to some line first may have read the mark already
        marked = any(mark_after in line for line in self.lines)
        if marked:
            mark()
        for line in self.popen.stdout:
            self.lines.append(line)
            if not marked and mark_after in line:
                marked = True
                mark()
            if marked and "run summary" in line and not self.cpu_ms_per_s:
                tick = os.sysconf("SC_CLK_TCK")
                for name, pid in self.children().items():
                    if name in self._cpu and (ticks := _ticks(pid)) is not None:
                        t0, c0 = self._cpu[name]
                        self.cpu_ms_per_s[name] = (ticks - c0) / tick * 1e3 / (time.monotonic() - t0)
        return self.popen.wait(timeout=timeout)

    def summary(self, node: str) -> dict:
        for line in self.lines:
            if f"[{node}]: run summary " in line:
                return json.loads(line.split("run summary ", 1)[1])
        raise RuntimeError(f"{node} printed no run summary:\n{''.join(self.lines[-40:])}")



def bridge_statuses(bag: Path) -> list:
    """The bridge's BridgeStatus messages in a recorded bag, in order."""
    from rclpy.serialization import deserialize_message

    from flexlink.bag import open_reader
    from flexlink_msgs.msg import BridgeStatus

    reader = open_reader(bag)
    try:
        conns = [c for c in reader.connections if c.topic == "/hardware_bridge/status"]
        return [deserialize_message(bytes(d), BridgeStatus) for _, _, d in reader.messages(connections=conns)]
    finally:
        reader.close()

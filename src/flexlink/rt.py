"""Real-time scheduling of a periodic loop thread: priority, CPU affinity, locked memory, absolute deadlines.

The knobs are those ros2_control's controller manager offers (``thread_priority``, ``cpu_affinity``, lock
memory), as node parameters (:data:`RT_PARAMS`) of the nodes that own a periodic loop (plant, hardware
bridge). :func:`apply_realtime` applies them to the calling thread (priority, affinity) and the process
(locked memory), each where the machine permits it; what it cannot apply is returned as one warning, and
the loop runs on without it. Only the loop thread gets SCHED_FIFO: given to a whole process (DDS threads
included) it starved the middleware's own threads on two cores and a run hung (measured,
docs/performance.md).

:class:`PeriodicLoop` runs ``tick(k)`` at absolute deadlines ``start + k period`` on the monotonic clock: a
late tick does not shift the later ones, and the periods a tick overran are reported to it so the caller
can integrate them (the plant) or count them.

:class:`Durations` keeps a loop's latencies or gaps for its run summary in constant memory.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from flexlink.errors import ParameterError
from flexlink.params import ParamSpec

RT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("thread_priority", 0, "SCHED_FIFO priority of the periodic loop thread (0: normal scheduling; "
              "needs CAP_SYS_NICE or an rtprio limit, else a warning)", low=0, high=99),
    ParamSpec("cpu_affinity", "", "CPUs the periodic loop thread may run on, e.g. '1' or '0,2-3' "
              "('': any)"),
    ParamSpec("lock_memory", False, "lock the process's memory (mlockall): no page faults in the loop "
              "(needs CAP_IPC_LOCK or a memlock limit, else a warning)"),
)
_MCL_CURRENT, _MCL_FUTURE = 1, 2


def parse_cpus(text: str) -> tuple[int, ...]:
    """'0,2-3' -> (0, 2, 3); '' -> () (any CPU). Raises ParameterError naming cpu_affinity."""
    cpus: set[int] = set()
    for part in (p.strip() for p in text.split(",") if p.strip()):
        lo, sep, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise ParameterError(f"cpu_affinity: {part!r} is not a CPU number or range (e.g. '1', '0,2-3')"
                                 ) from None
        if first < 0 or last < first:
            raise ParameterError(f"cpu_affinity: bad range {part!r}")
        cpus.update(range(first, last + 1))
    return tuple(sorted(cpus))


@dataclass(frozen=True)
class RealtimeSettings:
    thread_priority: int = 0
    cpus: tuple[int, ...] = ()
    lock_memory: bool = False

    @classmethod
    def of(cls, values: dict) -> RealtimeSettings:
        """From node parameter values (:data:`RT_PARAMS`); raises ParameterError for a bad cpu_affinity or
        a CPU this machine does not have."""
        cpus = parse_cpus(values["cpu_affinity"])
        have = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set(cpus)
        missing = sorted(set(cpus) - set(have))
        if missing:
            raise ParameterError(f"cpu_affinity: CPU(s) {missing} not available here (have {sorted(have)})")
        return cls(int(values["thread_priority"]), cpus, bool(values["lock_memory"]))

    def as_args(self) -> list[str]:
        """Command-line options of flexlink.ros.container that carry these settings."""
        cpus = ",".join(map(str, self.cpus))
        return [f"--thread-priority={self.thread_priority}", f"--cpu-affinity={cpus}",
                *(["--lock-memory"] if self.lock_memory else [])]


NORMAL = RealtimeSettings()  # no priority, any CPU, memory not locked: applying it changes nothing


def apply_realtime(settings: RealtimeSettings) -> list[str]:
    """Apply ``settings`` to the calling thread and process; returns what could not be applied and why."""
    problems = []
    if settings.cpus:
        try:
            os.sched_setaffinity(0, settings.cpus)  # 0: the calling thread
        except OSError as err:
            problems.append(f"cpu_affinity {list(settings.cpus)}: {err.strerror}")
    if settings.thread_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.thread_priority))
        except (OSError, AttributeError) as err:
            problems.append(f"thread_priority {settings.thread_priority} (SCHED_FIFO): "
                            f"{getattr(err, 'strerror', None) or err}")
    if settings.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            problems.append(f"lock_memory (mlockall): {os.strerror(ctypes.get_errno())}")
    return problems


def problems_message(problems: Sequence[str]) -> str:
    """The one warning a node logs for the settings :func:`apply_realtime` could not apply."""
    return "real-time settings not applied, running without them: " + "; ".join(problems)


class Durations:
    """Durations [s] in constant memory, for the quantiles of a run summary: counts in log-spaced bins
    1 % wide from 1 us to 1000 s, so a quantile is within 0.5 % of the sample's and the maximum exact.
    The plant kept every latency of a run in an array: 8 bytes a step, 14 MB in the 30-minute soak (the
    growth it measured). One thread adds (the executor's); readers may run on any other (the plant's
    loop thread writes the summary): a reader works on a copy of the counts, taken in one C call."""

    LOW, HIGH, WIDTH = 1e-6, 1e3, 1.01
    _BINS = math.ceil(math.log(HIGH / LOW) / math.log(WIDTH)) + 2  # + one bin either side of the range
    _LOG_LOW, _PER_LOG = math.log(LOW), 1.0 / math.log(WIDTH)

    def __init__(self) -> None:
        self._counts = [0] * self._BINS
        self.count = 0
        self.max = 0.0

    def add(self, d: float) -> None:
        # d > LOW is False for NaN too: a clock that went wrong is counted in the lowest bin, not lost
        i = min(self._BINS - 1, 1 + int((math.log(d) - self._LOG_LOW) * self._PER_LOG)) if d > self.LOW else 0
        self._counts[i] += 1
        self.count += 1
        if d > self.max:
            self.max = d

    def quantile(self, q: float) -> float:
        """The ``q``-quantile (0..1; 0.0 before the first sample): the geometric centre of the bin that
        holds it, never above the maximum."""
        counts, top = self._counts.copy(), self.max
        n = sum(counts)
        if n == 0:
            return 0.0
        rank, seen, i = q * (n - 1), 0, 0
        while seen + counts[i] <= rank:
            seen += counts[i]
            i += 1
        if i == 0:
            return min(self.LOW, top)
        return min(self.LOW * self.WIDTH ** (i - 0.5), top)


class PeriodicLoop:
    """``tick(k, periods)`` in its own thread at ``start + k period`` (monotonic clock), ``periods`` >= 1
    being the periods since the previous tick (more than 1 after an overrun: the deadlines missed while
    the previous tick ran late are skipped, not queued). ``tick`` returning False ends the loop."""

    def __init__(self, period: float, tick: Callable[[int, int], bool], settings: RealtimeSettings,
                 name: str = "loop", on_problems: Callable[[Sequence[str]], None] | None = None) -> None:
        self.period = period
        self._tick = tick
        self._settings = settings
        self._on_problems = on_problems
        self._stop = threading.Event()
        self.start_time = 0.0
        self.overruns = 0  # deadlines skipped because a tick was late
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self.start_time = time.monotonic()
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _run(self) -> None:
        problems = apply_realtime(self._settings)
        if problems and self._on_problems is not None:
            self._on_problems(problems)
        k = 0  # the last deadline ticked
        while not self._stop.is_set():
            delay = self.start_time + (k + 1) * self.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # clock_nanosleep: no timer slack under SCHED_FIFO
            due = int((time.monotonic() - self.start_time) / self.period)
            periods = max(1, due - k)
            self.overruns += periods - 1
            k += periods
            if self._stop.is_set() or not self._tick(k, periods):
                return

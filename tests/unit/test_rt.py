"""flexlink.rt: the real-time knobs (parsing, refusals, applied to the calling thread only), the periodic
loop on absolute deadlines (overruns skip deadlines instead of queueing them) and the constant-memory
duration record of the run summaries."""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np
import pytest

from flexlink.errors import ParameterError
from flexlink.params import validate
from flexlink.rt import RT_PARAMS, Durations, PeriodicLoop, RealtimeSettings, apply_realtime, parse_cpus


def test_cpu_lists_parse_like_taskset_and_bad_ones_are_refused():
    assert parse_cpus("") == ()
    assert parse_cpus("1") == (1,)
    assert parse_cpus("0,2-3, 2") == (0, 2, 3)
    with pytest.raises(ParameterError, match="cpu_affinity: 'x' is not a CPU number"):
        parse_cpus("x")
    with pytest.raises(ParameterError, match="bad range '3-1'"):
        parse_cpus("3-1")


def test_settings_refuse_a_cpu_the_machine_lacks_and_priorities_out_of_range():
    with pytest.raises(ParameterError, match=r"CPU\(s\) \[4096\] not available"):
        RealtimeSettings.of(validate(RT_PARAMS, {"cpu_affinity": "4096"}))
    with pytest.raises(ParameterError, match="thread_priority: must be <= 99"):
        validate(RT_PARAMS, {"thread_priority": 100})
    assert RealtimeSettings.of(validate(RT_PARAMS, {})) == RealtimeSettings(0, (), False)


def test_settings_apply_to_the_calling_thread_only_or_say_why_not():
    cpu = min(os.sched_getaffinity(0))
    seen: dict = {}

    def loop_thread() -> None:
        seen["problems"] = apply_realtime(RealtimeSettings(10, (cpu,), False))
        seen["policy"] = os.sched_getscheduler(0)
        seen["cpus"] = os.sched_getaffinity(0)

    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))
    worker = threading.Thread(target=loop_thread)
    worker.start()
    worker.join()
    if seen["problems"]:  # an unprivileged machine: the reason is given, nothing is half-applied silently
        assert all("Operation not permitted" in p or "not permitted" in p for p in seen["problems"])
    else:
        assert seen["policy"] == os.SCHED_FIFO and seen["cpus"] == {cpu}
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before  # this thread untouched


def test_periodic_loop_keeps_absolute_deadlines_and_counts_overruns():
    STALLED = 5  # the tick that stalls
    ticks: list[tuple[int, int, float]] = []
    done = threading.Event()

    def tick(k: int, periods: int) -> bool:
        ticks.append((k, periods, time.monotonic()))
        if len(ticks) == STALLED:  # by count, not by k: a loaded machine may skip any given deadline
            time.sleep(0.05)  # a stall of 50 periods
        if len(ticks) >= 20:
            done.set()
            return False
        return True

    loop = PeriodicLoop(0.001, tick, RealtimeSettings())
    loop.start()
    assert done.wait(60.0)
    loop.stop()
    ks = [k for k, _, _ in ticks]
    # the first tick is the deadline due when the thread first ran: 1 on an idle machine, later on a loaded
    # one (a CI run's thread started 4 ms late), the deadlines before it skipped and counted
    assert ks == sorted(ks) and ks[0] == ticks[0][1]
    # after the stall the loop jumps to the current deadline: one tick with periods > 1, no burst of 50
    before, stalled = ticks[STALLED - 1], ticks[STALLED]
    assert stalled[1] >= 40 and stalled[0] == before[0] + stalled[1]
    assert loop.overruns == sum(p - 1 for _, p, _ in ticks)
    for k, _, at in ticks:
        assert at >= loop.start_time + k * 0.001  # never before its deadline


def test_durations_quantiles_are_within_half_a_percent_of_numpys_and_the_maximum_is_exact():
    rng = np.random.default_rng(3)
    d = np.exp(rng.normal(math.log(4e-4), 1.0, 20_000))  # latencies spread over decades
    rec = Durations()
    for x in d:
        rec.add(float(x))
    assert rec.count == d.size and rec.max == d.max()
    for q in (0.0, 0.1, 0.5, 0.9, 0.99, 0.999, 1.0):
        assert rec.quantile(q) == pytest.approx(np.quantile(d, q, method="lower"), rel=5.1e-3)


def test_durations_hold_constant_memory_and_count_what_lies_outside_their_range():
    rec = Durations()
    assert rec.quantile(0.5) == 0.0  # before the first sample, as the summaries expect
    bins = len(rec._counts)
    for x in (0.0, -1.0, 1e-9, math.nan, 5e3, 2e-3):
        rec.add(x)
    assert len(rec._counts) == bins and rec.count == 6 and rec.max == 5e3
    assert rec.quantile(0.0) == Durations.LOW  # at or below the range: its lower end
    assert rec.quantile(1.0) == pytest.approx(Durations.HIGH, rel=0.02)  # above: the top bin


def test_durations_recorded_on_one_thread_and_read_on_another_lose_nothing():
    """The plant's loop thread writes the summary while the executor's thread records latencies; an
    array read through numpy's buffer failed the writer (BufferError, found by CI in the bridge)."""
    rec, n = Durations(), 20_000

    def write() -> None:
        for k in range(n):
            rec.add(1e-4 + 1e-9 * k)

    writer = threading.Thread(target=write)
    writer.start()
    while writer.is_alive():
        assert rec.quantile(0.5) >= 0.0
    writer.join()
    assert rec.count == n and sum(rec._counts) == n

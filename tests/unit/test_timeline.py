"""A node's time line (flexlink.timeline): which stamps it takes. Whatever one message holds, it changes
the line for at most the sample it came with; a real gap is bridged once the next sample confirms it."""

from __future__ import annotations

from flexlink.timeline import Refusals, TimeLine

MS = 1_000_000
GAP = 100 * MS  # max_gap 0.1 s


def line() -> TimeLine[int]:
    return TimeLine(GAP)


def test_samples_in_order_are_taken_and_a_repeat_is_a_duplicate():
    tl = line()
    assert tl.offer(0, 0).use == [0]
    assert tl.offer(MS, 1).use == [1]
    again = tl.offer(MS, 1)
    assert again.use == [] and again.duplicate and again.refused == []
    assert tl.last_ns == MS


def test_a_stamp_behind_is_refused_and_changes_nothing():
    tl = line()
    tl.offer(0, 0)
    tl.offer(5 * MS, 5)
    late = tl.offer(3 * MS, 3)
    assert late.use == [] and "time went backwards" in late.refused[0]
    assert tl.offer(6 * MS, 6).use == [6]


def test_one_stamp_an_hour_ahead_is_refused_when_the_next_sample_is_back_on_the_line():
    tl = line()
    for k in range(3):
        tl.offer(k * MS, k)
    hostile = tl.offer(3_600_000 * MS, -1)
    assert hostile.use == [] and hostile.refused == [] and tl.last_ns == 2 * MS  # held, nothing moved
    assert tl.ahead(3_600_000 * MS) and not tl.ahead(3 * MS)
    nxt = tl.offer(3 * MS, 3)
    assert nxt.use == [3] and "3599.998 s after the last" in nxt.refused[0]
    assert "beyond max_gap" in nxt.refused[0]
    assert tl.last_ns == 3 * MS


def test_a_real_gap_is_bridged_when_the_next_sample_follows_it():
    tl = line()
    tl.offer(0, 0)
    assert tl.offer(144 * MS, 144).use == []  # a stalled plant's first sample after the stall: held
    resumed = tl.offer(145 * MS, 145)
    assert resumed.use == [144, 145] and resumed.refused == [] and tl.last_ns == 145 * MS


def test_the_first_sample_starts_the_line_wherever_it_is():
    tl = line()
    assert tl.offer(1_797_000_000 * 10**9, 7).use == [7] and not tl.ahead(1_797_000_000 * 10**9 + MS)


def test_refusals_are_counted_each_and_said_once_per_period():
    said: list[str] = []
    refusals = Refusals(said.append, "joint_states", period=3600.0)
    for k in range(1000):
        refusals.refuse(f"bad {k}")
    assert refusals.count == 1000 and said == ["rejected joint_states: bad 0"]


def test_the_total_is_said_at_the_end_only_if_something_was_refused():
    said: list[str] = []
    quiet = Refusals(said.append, "input")
    quiet.total()
    assert said == []
    refusals = Refusals(said.append, "joint_states", period=3600.0)
    for k in range(7):
        refusals.refuse(f"bad {k}")
    refusals.total()
    assert said == ["rejected joint_states: bad 0", "rejected joint_states: 7 in all"]

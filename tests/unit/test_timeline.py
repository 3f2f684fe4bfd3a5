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


def test_one_stamp_an_hour_ahead_while_the_line_is_alive_is_refused_at_once():
    tl = line()
    for k in range(3):
        tl.offer(k * MS, k, now_ns=k * MS)  # arrival times: a realtime plant's samples, 1 ms apart
    hostile = tl.offer(3_600_000 * MS, -1, now_ns=2 * MS + MS // 2)
    assert hostile.use == [] and "while the line is alive" in hostile.refused[0] and tl.last_ns == 2 * MS
    assert tl.offer(3 * MS, 3, now_ns=3 * MS).use == [3]


def test_a_second_publishers_line_an_hour_ahead_cannot_confirm_itself():
    # its samples follow each other (within max_gap), as the plant's do: before the liveness rule two of
    # them confirmed each other and the line jumped an hour
    tl = line()
    taken = []
    for k in range(200):
        taken += tl.offer(k * MS, k, now_ns=k * MS).use
        foreign = tl.offer(3_600_000 * MS + k * MS, -k, now_ns=k * MS + MS // 2)
        assert foreign.use == [] and foreign.refused
    assert taken == list(range(200)) and tl.last_ns == 199 * MS


def test_after_a_silence_a_stamp_an_hour_ahead_is_held_and_refused_when_the_next_is_back_on_the_line():
    tl = line()
    for k in range(3):
        tl.offer(k * MS, k, now_ns=k * MS)
    hostile = tl.offer(3_600_000 * MS, -1, now_ns=150 * MS)  # nothing came for 148 ms
    assert hostile.use == [] and hostile.refused == [] and tl.last_ns == 2 * MS  # held, nothing moved
    assert tl.ahead(3_600_000 * MS) and not tl.ahead(3 * MS)
    nxt = tl.offer(3 * MS, 3, now_ns=151 * MS)
    assert nxt.use == [3] and "3599.998 s from the last" in nxt.refused[0]
    assert "beyond max_gap" in nxt.refused[0]
    assert tl.last_ns == 3 * MS


def test_a_real_gap_as_long_as_the_silence_is_taken_at_once():
    tl = line()
    tl.offer(0, 0, now_ns=0)
    # a stalled plant's first sample after the stall: its stamp moved on as long as the line was silent
    assert tl.offer(144 * MS, 144, now_ns=144 * MS).use == [144]
    assert tl.offer(145 * MS, 145, now_ns=145 * MS).use == [145] and tl.last_ns == 145 * MS


def test_a_plant_re_sending_its_first_state_until_the_loop_closes_is_never_locked_out():
    # realtime: state 0 re-sent every 1.1 s with the clock's stamp while the loop's first answer is lost
    # (holding each re-send, none ever confirmed: the campaign's graph waited for ever)
    tl = line()
    for k in range(5):
        t = k * 1100 * MS
        assert tl.offer(t, k, now_ns=t + MS).use == [k]
    assert tl.offer(4401 * MS, 5, now_ns=4401 * MS + MS).use == [5]  # the loop closed: 1 ms steps


def test_a_first_state_taken_late_does_not_lock_out_the_re_sends_that_follow_it():
    # a node SIGSTOPped 0.5 s while the realtime plant's state 0 was on its way (the campaign's ESO): it
    # took that state 0.5 s after its stamp, so each re-send (1.1 s on in its stamp) came only 0.6 s after
    # the last arrival, further ahead than the silence: held. Before the held sample was confirmed by the
    # arrivals, no re-send ever confirmed another (1.1 s apart > max_gap) and the loop never closed.
    tl = line()
    assert tl.offer(0, 0, now_ns=500 * MS).use == [0]
    assert tl.offer(1100 * MS, 1, now_ns=1100 * MS).use == []  # held: 1.1 s on after 0.6 s of silence
    resent = tl.offer(2200 * MS, 2, now_ns=2200 * MS)  # 1.1 s later in both: it follows the held one
    assert resent.use == [1, 2] and resent.refused == [] and tl.last_ns == 2200 * MS
    assert tl.offer(2201 * MS, 3, now_ns=2201 * MS).use == [3]  # the loop closed: 1 ms steps


def test_a_held_stamp_is_not_confirmed_by_a_next_further_ahead_than_its_arrival():
    tl = line()
    tl.offer(0, 0, now_ns=0)
    assert tl.offer(3_600_000 * MS, -1, now_ns=150 * MS).use == []  # held after a silence
    # 10 ms later in arrival, 1 s later in stamp: not time moving on
    nxt = tl.offer(3_601_000 * MS, -2, now_ns=160 * MS)
    assert -1 not in nxt.use and "beyond max_gap" in nxt.refused[0] and tl.last_ns == 0


def test_a_gap_further_ahead_than_the_silence_is_held_and_bridged_when_the_next_follows_it():
    tl = line()
    tl.offer(0, 0, now_ns=0)
    # a bag played at twice its speed across a recorded 0.3 s gap: the stamps jumped further than the
    # 150 ms the line was silent; held, and taken with the next sample that follows it
    assert tl.offer(300 * MS, 300, now_ns=150 * MS).use == []
    resumed = tl.offer(302 * MS, 302, now_ns=151 * MS)
    assert resumed.use == [300, 302] and resumed.refused == [] and tl.last_ns == 302 * MS


def test_a_line_that_refuses_everything_takes_the_new_line_after_a_silence():
    # a bag played at twice its speed across a recorded 0.5 s gap: the jump comes after 0.25 s of wall time,
    # sooner than it could have; every sample is refused until the line has been silent for max_gap
    tl = line()
    tl.offer(0, 0, now_ns=0)
    for k in range(100):  # samples 2 ms apart in their stamps, 1 ms apart in arrival, from 1 ms on
        assert tl.offer(500 * MS + 2 * k * MS, k, now_ns=(k + 1) * MS).use == []
    held = tl.offer(700 * MS, 100, now_ns=101 * MS)
    assert held.use == [] and held.refused == []  # silent 101 ms: held
    assert tl.offer(702 * MS, 101, now_ns=102 * MS).use == [100, 101] and tl.last_ns == 702 * MS


def test_a_line_taken_over_while_the_plant_was_starved_comes_back_after_a_silence():
    # the plant starved (no sample for 150 ms) while a second publisher's line an hour ahead kept coming:
    # that line is taken (nothing tells it from a real gap); once it stops, the plant's samples, behind it,
    # are refused for max_gap and then taken again: not locked out
    tl = line()
    tl.offer(0, 0, now_ns=0)
    tl.offer(3_600_000 * MS, -1, now_ns=150 * MS)
    assert tl.offer(3_600_001 * MS, -2, now_ns=151 * MS).use == [-1, -2]
    for k in range(100):  # the plant's samples, 1 ms apart: refused while the hour-ahead line is recent
        assert tl.offer((152 + k) * MS, k, now_ns=(152 + k) * MS).use == []
    assert tl.offer(252 * MS, 100, now_ns=252 * MS).use == []  # silent 101 ms: held
    assert tl.offer(253 * MS, 101, now_ns=253 * MS).use == [100, 101] and tl.last_ns == 253 * MS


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

"""A node's time line: which sample stamps it takes, so that no single message can move its idea of "now".

The loop's samples (joint_states) carry their sample time. A node accepts a sample whose stamp comes after
the last one it accepted, by at most ``max_gap``; the first sample starts the line. A stamp equal to the
last is a duplicate (the plant re-sends state 0 until the loop closes); one before it is refused. A stamp
more than ``max_gap`` ahead is a real gap (a stalled plant) only if the line was silent that long: no
sample taken for more than ``max_gap`` of this node's monotonic clock. One that comes while the line is
alive is refused at once (a foreign publisher's sample stamped an hour ahead, or a second publisher's line
of them: before this check, two such samples 5 ms apart confirmed each other while the plant's samples kept
coming, and the controller took the hour-ahead line as "now"). After a silence, a stamp that moved on by no
more than the silence (plus ``max_gap``) is taken at once: time went on as long as the line heard nothing
(a realtime plant's stamps are its clock; a plant re-sending its first state every 1.1 s until the loop
closes is such a line, and holding each re-send locked the loop out for good). Further ahead than that,
the sample is *held*: a bad stamp and a real gap look alike until the next sample, which tells them
apart. If the next sample follows the held one, by no more than the time between their arrivals plus
``max_gap``, time really moved on and both are used, in order; otherwise the held one is refused and the
next is judged against the old line. (Measured from the arrivals, so that sparse samples confirm each
other too: a node stopped while the plant's first state was on its way took that state late, and each
re-send, 1.1 s later in its stamp but less in its arrival, was held; "within ``max_gap``" never confirmed
one, and the loop never closed.) A sample
behind the line after a silence is held the same way (a restarted plant). A line that refuses everything
is therefore silent, and after ``max_gap`` the next sample off the line is held and judged: no input is
locked out for good. A refused sample changes nothing: not the last stamp, not the time origin. So
whatever one message holds, it changes the loop for at most the sample it came with, while the plant's
samples keep coming (docs/nodes.md, "Time lines").
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, TypeVar

from flexlink.params import ParamSpec

T = TypeVar("T")

MAX_GAP = ParamSpec("max_gap", 0.1, "a sample stamped more than this after the last one is held: refused as "
                    "a bad stamp unless the next sample follows it (then the gap is bridged)", "s", low=0.0,
                    low_open=True)


@dataclass
class Offer(Generic[T]):
    """What one offered sample gives: the samples to use now (in order), the reasons of those refused,
    and whether it repeats the last accepted stamp."""

    use: list[T] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    duplicate: bool = False


class TimeLine(Generic[T]):
    """The accepted stamps [ns] of one input (see the module docstring); ``T`` is what the caller keeps
    with a stamp (the decoded sample)."""

    def __init__(self, max_gap_ns: int) -> None:
        self.max_gap_ns = max_gap_ns
        self.last_ns: int | None = None  # the newest accepted stamp
        self._alive_ns = 0  # monotonic time [ns] the line last took a sample (or a duplicate of one)
        self._held: tuple[int, T, int] | None = None  # (stamp, item, monotonic arrival)

    def offer(self, ns: int, item: T, now_ns: int | None = None) -> Offer[T]:
        """Judge the sample stamped ``ns`` that arrived at ``now_ns`` (monotonic; default: now); ``item``
        comes back in :attr:`Offer.use` when it is taken."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        out: Offer[T] = Offer()
        held, self._held = self._held, None
        if held is not None:
            held_ns, held_item, held_at = held
            if 0 < ns - held_ns <= now - held_at + self.max_gap_ns:  # the next one follows it: time moved on
                self.last_ns, self._alive_ns = held_ns, held_at
                out.use.append(held_item)
            else:
                last = self.last_ns
                assert last is not None  # a sample is held only behind an accepted one
                out.refused.append(
                    f"stamp {held_ns * 1e-9:.6f} s was {(held_ns - last) * 1e-9:.3f} s from the last "
                    f"({last * 1e-9:.6f} s), beyond max_gap = {self.max_gap_ns * 1e-9:g} s, and the next "
                    "sample is not after it")
        last = self.last_ns
        if last is None or 0 < ns - last <= self.max_gap_ns:
            self.last_ns = ns
            self._alive_ns = now
            out.use.append(item)
        elif ns == last:
            self._alive_ns = now
            out.duplicate = True
        elif (silent := now - self._alive_ns) > self.max_gap_ns:
            if 0 < ns - last <= silent + self.max_gap_ns:
                # the stamps moved on by about as long as the line was silent: a real gap (a stalled
                # plant, a realtime plant re-sending its first state until the loop closes: held, each
                # re-send came 1.1 s after the last and none was ever confirmed), taken at once
                self.last_ns = ns
                self._alive_ns = now
                out.use.append(item)
            else:
                # further ahead than the silence (a bad stamp, or a gap nothing can tell from one) or
                # behind (a restarted plant, a line taken over by a bad one while the plant was starved):
                # held, the next sample tells
                self._held = (ns, item, now)
        elif ns < last:
            out.refused.append(f"time went backwards: stamp {ns * 1e-9:.6f} s after {last * 1e-9:.6f} s")
        else:
            out.refused.append(
                f"stamp {ns * 1e-9:.6f} s is {(ns - last) * 1e-9:.3f} s after the last "
                f"({last * 1e-9:.6f} s), which came {silent * 1e-9:.3f} s ago: a gap beyond max_gap = "
                f"{self.max_gap_ns * 1e-9:g} s while the line is alive")
        return out

    def ahead(self, ns: int) -> bool:
        """``ns`` is beyond the line's next sample (more than ``max_gap`` after its last stamp): an input
        stamped there answers no sample this node has (a reference or an estimate of a bad stamp)."""
        return self.last_ns is not None and ns - self.last_ns > self.max_gap_ns


class Refusals:
    """Refused inputs, counted, and said at most once per ``period`` s (the count since, and the latest
    reason): a flood of bad messages must not flood the log, and a line says how many it stands for."""

    def __init__(self, say: Callable[[str], None], what: str, period: float = 1.0) -> None:
        self._say, self._what, self._period = say, what, period
        self.count = 0
        self._since = 0  # refusals not yet said
        self._next = 0.0

    def refuse(self, reason: str) -> None:
        self.count += 1
        self._since += 1
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self._period
            more = f" ({self._since} since the last report, {self.count} in all)" if self.count > 1 else ""
            self._say(f"rejected {self._what}{more}: {reason}")
            self._since = 0

    def total(self) -> None:
        """Say the count of the whole run, if anything was refused (a node's end: node_main's ``stop()``)."""
        if self.count:
            self._say(f"rejected {self._what}: {self.count} in all")

"""The fault campaign's quick cases (tests/faults/campaign.py), run by `make test`: the launcher killed with
its recorder, a second torque_command publisher with hostile values, damaged bags, a bag of another robot and
bad command lines. Each asserts the campaign's own verdict, with what it observed as the message."""

from __future__ import annotations

import campaign
import pytest

campaign.BAG_VARIANTS = 3  # damaged copies per kind here; make faults runs 20
campaign.TIMING_GOALS = False  # speed is judged by make faults, not by a test on a possibly slow machine
campaign.HOSTILE_RATE = 1_000.0  # one hostile command per loop sample here; make faults floods at 10 kHz
campaign.HOSTILE_RUN_S = 6.0  # and runs 10 s (a starved loop can diverge after the flood: see campaign.py)

QUICK = [c for c in campaign.CASES if c.quick]


def test_the_quick_set_covers_each_group_it_claims():
    assert {c.group for c in QUICK} == {"processes", "messages", "bags", "cli"}


@pytest.mark.parametrize("case", QUICK, ids=[f"{c.group}: {c.fault}"[:80] for c in QUICK])
def test_quick_fault_case(case):
    campaign.Graph.last = None
    outcome = case.run()
    tail = "".join(campaign.Graph.last.run.lines[-40:]) if campaign.Graph.last is not None else ""
    assert outcome.passed, f"{case.fault}: expected {case.expected}; observed {outcome.observed}\n{tail}"

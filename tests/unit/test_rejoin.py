"""flexlink.control.rejoin: the path from the hub's state back to the reference after a loss of control."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control.rejoin import Rejoin
from flexlink.trajectory import RefSample

NS = 10**9


def ramp(t: float) -> RefSample:
    """A reference moving at 0.1 rad/s with 0.02 rad/s^2 (so every offset term is seen on a moving one)."""
    return RefSample(0.2 + 0.1 * t + 0.01 * t * t, 0.1 + 0.02 * t, 0.02)


def test_starts_at_the_hub_state_and_ends_on_the_reference_with_its_rate_and_acceleration():
    r = Rejoin(1.5)
    r.start(3 * NS, 0.5, -0.3, ramp(0.0))
    first = r(3 * NS, ramp(0.0))
    assert first.position == pytest.approx(0.5, abs=1e-15)
    assert first.velocity == pytest.approx(-0.3, abs=1e-15)
    assert first.acceleration == pytest.approx(0.02, abs=1e-15)  # the reference's: no step in it either
    end = r(3 * NS + int(1.5 * NS) - 1, ramp(1.5))
    assert tuple(end) == pytest.approx(tuple(ramp(1.5)), abs=1e-8)
    assert r(3 * NS + int(1.5 * NS), ramp(1.5)) == ramp(1.5) and not r.active and r.count == 1


def test_its_rate_and_acceleration_are_the_derivatives_of_its_position():
    r = Rejoin(1.0)
    r.start(0, 0.4, 0.7, ramp(0.0))
    h = 1e-5
    for t in np.linspace(0.05, 0.95, 10):
        p = [r(int(round(x * NS)), ramp(x)) for x in (t - h, t, t + h)]
        assert p[1].velocity == pytest.approx((p[2].position - p[0].position) / (2 * h), rel=1e-4, abs=1e-6)
        dv = (p[2].velocity - p[0].velocity) / (2 * h)
        assert p[1].acceleration == pytest.approx(dv, rel=1e-3, abs=1e-4)


def test_a_zero_duration_meets_the_error_at_once():
    r = Rejoin(0.0)
    r.start(0, 0.5, 0.0, ramp(0.0))
    assert not r.active and r(0, ramp(0.0)) == ramp(0.0) and r.count == 0


def test_a_new_start_replaces_the_path_under_way():
    r = Rejoin(1.0)
    r.start(0, 0.5, 0.0, ramp(0.0))
    r.start(NS // 2, -0.1, 0.0, ramp(0.5))
    assert r(NS // 2, ramp(0.5)).position == pytest.approx(-0.1) and r.count == 2

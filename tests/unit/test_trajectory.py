"""Reference profiles: endpoints, C2 continuity across start and end, derivatives consistent; the
multisine's lines, equal acceleration, period and peak."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink.errors import ControlError, ParameterError
from flexlink.trajectory import (
    PROFILE_KEYS,
    TRAJECTORY_PARAMS,
    Multisine,
    PrefilteredStep,
    Quintic,
    RefSample,
    Sine,
    make_trajectory,
)

PROFILES = {
    "quintic": Quintic(0.2, -0.6, 2.0, t0=0.5),
    "step": PrefilteredStep(0.2, -0.6, 4.0, t0=0.5),
    "sine": Sine(0.3, 1.5, offset=0.1, t0=0.5, fade=0.8),
    "multisine": Multisine(0.05, 0.5, 15.0, 4.0, offset=0.1, t0=0.5, fade=0.8),
}
# the instants where a piece ends and another begins
JOINTS = {"quintic": (0.5, 2.5), "step": (0.5,), "sine": (0.5, 1.3), "multisine": (0.5, 1.3)}


def test_quintic_endpoints_rest_to_rest():
    traj = Quintic(0.2, -0.6, 2.0, t0=0.5)
    assert traj.sample(0.0) == RefSample(0.2, 0.0, 0.0)
    assert traj.sample(0.5) == RefSample(0.2, 0.0, 0.0)
    assert traj.sample(2.5) == pytest.approx(RefSample(-0.6, 0.0, 0.0), abs=1e-15)
    assert traj.sample(10.0) == RefSample(-0.6, 0.0, 0.0)
    mid = traj.sample(1.5)
    assert mid.position == pytest.approx(-0.2) and mid.acceleration == pytest.approx(0.0, abs=1e-15)
    assert mid.velocity == pytest.approx(1.875 * -0.8 / 2.0)  # peak velocity 15/8 (q1 - q0)/T


def test_prefiltered_step_closed_form():
    traj = PrefilteredStep(0.0, 1.0, 2.0)
    assert traj.sample(-1.0) == RefSample(0.0, 0.0, 0.0) and traj.sample(0.0) == RefSample(0.0, 0.0, 0.0)
    # x = omega_p t = 1: 1 - e^-1 (1 + 1 + 1/2)
    assert traj.sample(0.5).position == pytest.approx(1.0 - 2.5 / math.e)
    assert traj.sample(30.0).position == pytest.approx(1.0, abs=1e-12)
    # e^-x (1 + x + x^2/2) = 0.02 at x = 7.50: the 2 % band is entered after 7.5 / omega_p
    assert traj.sample(7.45 / 2.0).position < 0.98 < traj.sample(7.55 / 2.0).position


def test_sine_fades_in_then_is_a_pure_sine():
    traj = Sine(0.3, 1.5, offset=0.1, t0=0.5, fade=0.8)
    assert traj.sample(0.5) == RefSample(0.1, 0.0, 0.0)
    w = 2 * math.pi * 1.5
    for t in (1.3, 2.0, 3.7):
        tau = t - 0.5
        sn, cs = math.sin(w * tau), math.cos(w * tau)
        expected = (0.1 + 0.3 * sn, 0.3 * w * cs, -0.3 * w * w * sn)
        assert traj.sample(t) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("name", PROFILES)
def test_position_velocity_acceleration_continuous_across_joints(name):
    traj, d = PROFILES[name], 1e-9
    for tj in JOINTS[name]:
        before, after = np.array(traj.sample(tj - d)), np.array(traj.sample(tj + d))
        # a C2 profile moves by O(d) (jerk bounded) across the joint; a jump would be O(1)
        assert np.all(np.abs(after - before) < 1e-5), (tj, before, after)


@pytest.mark.parametrize("name", PROFILES)
def test_velocity_and_acceleration_are_derivatives(name):
    traj, d = PROFILES[name], 1e-5
    for t in np.linspace(0.0, 4.0, 161):
        pm, p0, pp = traj.sample(t - d), traj.sample(t), traj.sample(t + d)
        assert (pp.position - pm.position) / (2 * d) == pytest.approx(p0.velocity, abs=1e-6)
        # the one-sided jerk jumps at the joints, so central differences of velocity are good to O(d)
        assert (pp.velocity - pm.velocity) / (2 * d) == pytest.approx(p0.acceleration, abs=1e-3)


def test_make_trajectory_default_is_the_default_experiment():
    traj = make_trajectory()
    assert isinstance(traj, Quintic)
    assert (traj.q0, traj.q1, traj.T, traj.t0) == (0.0, math.pi / 4, 5.0, 0.0)
    assert isinstance(make_trajectory(profile="step", omega_p=3), PrefilteredStep)
    sine = make_trajectory(profile="sine", q0=0.2, amplitude=0.1, frequency=2)
    assert isinstance(sine, Sine) and sine.offset == 0.2 and sine.frequency_hz == 2.0


@pytest.mark.parametrize("bad", [{"profile": "ramp"}, {"T": 0.0}, {"omega_p": -1.0}, {"frequency": 0},
                                 {"fade": 0.0}, {"q1": math.nan}, {"speed": 1.0}])
def test_make_trajectory_refuses_bad_values(bad):
    with pytest.raises(ParameterError):
        make_trajectory(**bad)


def test_nonfinite_time_rejected():
    with pytest.raises(ControlError):
        Quintic(0.0, 1.0, 1.0).sample(math.nan)
    with pytest.raises(ParameterError):
        Quintic(0.0, 1.0, -1.0)


def test_every_profile_names_the_parameters_it_uses():
    profiles = next(spec for spec in TRAJECTORY_PARAMS if spec.name == "profile").choices
    names = {spec.name for spec in TRAJECTORY_PARAMS}
    assert set(PROFILE_KEYS) == set(profiles)
    assert all(set(keys) <= names for keys in PROFILE_KEYS.values())


def test_multisine_excites_its_band_with_equal_acceleration_and_repeats_every_period():
    period, h = 4.0, 1e-3
    ms = Multisine(0.05, 0.5, 15.0, period, t0=0.5, fade=0.8)
    assert ms.frequencies == pytest.approx(np.arange(2, 61) / period)  # k / period in [0.5, 15] Hz
    t = 2.0 + np.arange(int(period / h)) * h  # one whole period after the fade
    acc = np.array([ms.sample(tk).acceleration for tk in t])
    later = np.array([ms.sample(tk + period).acceleration for tk in t])
    assert np.max(np.abs(later - acc)) < 1e-9 * np.max(np.abs(acc))
    spectrum = np.abs(np.fft.rfft(acc)) * 2 / acc.size  # amplitude per DFT line of the period
    lines = np.arange(2, 61)
    assert spectrum[lines] == pytest.approx(np.full(lines.size, spectrum[lines].mean()), rel=1e-6)
    others = np.delete(spectrum, lines)
    assert np.max(others) < 1e-6 * spectrum[lines].mean()
    position = np.array([ms.sample(tk).position for tk in t])
    assert np.max(np.abs(position)) == pytest.approx(0.05, rel=2e-3)  # the peak it promises


def test_multisine_interpolates_its_table_to_the_direct_sum():
    ms = Multisine(0.2, 0.5, 15.0, 10.0, t0=1.0, fade=1.0)
    t = np.random.default_rng(3).uniform(2.0, 40.0, 400)  # after the fade: the shape itself
    direct = ms.shape(t - 1.0)[:3].T
    sampled = np.array([ms.sample(tk) for tk in t])
    peak = np.max(np.abs(direct), axis=0)
    assert np.all(np.max(np.abs(sampled - direct), axis=0) < 1e-8 * peak)


def test_multisine_without_a_line_in_its_band_is_refused():
    with pytest.raises(ParameterError, match="no line"):
        make_trajectory(profile="multisine", f_low=2.01, f_high=2.05, multisine_period=10.0)
    with pytest.raises(ParameterError, match="no line"):
        make_trajectory(profile="multisine", f_low=5.0, f_high=1.0)

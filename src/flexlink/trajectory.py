"""Hub reference profiles q_rd(t) with continuous position, velocity and acceleration.

The robust ADRC (eq. 24 corrected, see :mod:`flexlink.control.laws`) feeds the desired acceleration
forward, so every profile here is C2: position, velocity and acceleration are continuous everywhere,
including at the start ``t0`` and at the end of the move (a jump in acceleration would be a torque step
that excites the link's modes). Before ``t0`` every profile rests at its start value. SI units, radians.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np

from flexlink.errors import ControlError, ParameterError
from flexlink.params import ParamSpec, validate


class RefSample(NamedTuple):
    """One reference sample: desired hub position [rad], velocity [rad/s], acceleration [rad/s^2]."""

    position: float
    velocity: float
    acceleration: float


class Trajectory(Protocol):
    """A reference profile: ``sample(t)`` returns the desired hub state at time ``t`` [s]."""

    def sample(self, t: float) -> RefSample: ...


TRAJECTORY_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("profile", "quintic", "reference profile", choices=("quintic", "step", "sine", "multisine")),
    ParamSpec("q0", 0.0, "start position (quintic, step); offset of the sine and the multisine", "rad"),
    ParamSpec("q1", math.pi / 4, "target position (quintic, step)", "rad"),
    ParamSpec("T", 5.0, "duration of the quintic move", "s", low=0.0, low_open=True),
    ParamSpec("omega_p", 2.0, "bandwidth of the step prefilter omega_p^3/(s+omega_p)^3 (2 % settling "
              "after 7.5/omega_p)", "rad/s", low=0.0, low_open=True),
    ParamSpec("amplitude", 0.2, "sine amplitude; the multisine's peak excursion from q0", "rad"),
    ParamSpec("frequency", 0.5, "sine frequency", "Hz", low=0.0, low_open=True),
    ParamSpec("fade", 1.0, "duration of the sine's and the multisine's smooth fade-in", "s", low=0.0,
              low_open=True),
    ParamSpec("f_low", 0.5, "multisine: lowest excited frequency", "Hz", low=0.0, low_open=True),
    ParamSpec("f_high", 15.0, "multisine: highest excited frequency", "Hz", low=0.0, low_open=True),
    ParamSpec("multisine_period", 10.0, "multisine: its period (line spacing 1/period)", "s", low=0.0,
              low_open=True),
    ParamSpec("t0", 0.0, "start time of the profile", "s", low=0.0),
)
_SPEC = {spec.name: spec for spec in TRAJECTORY_PARAMS}
PROFILE_KEYS = {  # the parameters each profile uses (the trajectory node's start-up line says them)
    "quintic": ("q0", "q1", "T", "t0"),
    "step": ("q0", "q1", "omega_p", "t0"),
    "sine": ("q0", "amplitude", "frequency", "fade", "t0"),
    "multisine": ("q0", "amplitude", "f_low", "f_high", "multisine_period", "fade", "t0"),
}


def _check_time(t: float) -> float:
    try:
        if math.isfinite(t):
            return float(t)
    except TypeError:
        pass
    raise ControlError(f"trajectory sample time must be a finite number, got {t!r}")


def _smoothstep5(x: float) -> tuple[float, float, float]:
    """Quintic blend p(x) = 10x^3 - 15x^4 + 6x^5 on [0, 1] and its first two derivatives (0 outside).

    p(0) = 0, p(1) = 1 with p' = p'' = 0 at both ends: the minimum-jerk rest-to-rest shape.
    """
    if x <= 0.0:
        return 0.0, 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0, 0.0
    x2 = x * x
    return (x2 * x * (10.0 + x * (-15.0 + 6.0 * x)), 30.0 * x2 * (1.0 - x) ** 2,
            60.0 * x * (1.0 - x) * (1.0 - 2.0 * x))


def _faded(offset: float, x: float, fade: float, s: float, ds: float, dds: float) -> RefSample:
    """offset + w s with its derivatives, w the quintic blend at x = tau / fade (the fade-in envelope:
    w, w', w'' zero at the start, w', w'' zero at its end); ds, dds the derivatives of s."""
    w, dw, ddw = _smoothstep5(x)
    dw /= fade
    ddw /= fade * fade
    return RefSample(offset + w * s, dw * s + w * ds, ddw * s + 2.0 * dw * ds + w * dds)


class Quintic:
    """Rest-to-rest quintic move from ``q0`` to ``q1`` in ``T`` seconds starting at ``t0``.

    q_rd(t) = q0 + (q1 - q0) p((t - t0)/T) with p the quintic blend 10x^3 - 15x^4 + 6x^5, so velocity and
    acceleration are zero at both ends. Peak velocity 1.875 (q1 - q0)/T, peak acceleration
    5.774 (q1 - q0)/T^2.
    """

    def __init__(self, q0: float, q1: float, T: float, t0: float = 0.0) -> None:
        self.q0 = float(_SPEC["q0"].check(q0))
        self.q1 = float(_SPEC["q1"].check(q1))
        self.T = float(_SPEC["T"].check(T))
        self.t0 = float(_SPEC["t0"].check(t0))

    def sample(self, t: float) -> RefSample:
        p, dp, ddp = _smoothstep5((_check_time(t) - self.t0) / self.T)
        move = self.q1 - self.q0
        # q0 (1 - p) + q1 p hits both end values exactly
        return RefSample(self.q0 * (1.0 - p) + self.q1 * p, move * dp / self.T,
                         move * ddp / (self.T * self.T))


class PrefilteredStep:
    """Step from ``q0`` to ``q1`` at ``t0`` through the critically damped prefilter omega_p^3/(s+omega_p)^3.

    Closed form of the step response, with x = omega_p (t - t0) >= 0 and move = q1 - q0:
    position q0 + move [1 - e^-x (1 + x + x^2/2)], velocity move omega_p e^-x x^2/2 (the impulse response),
    acceleration move omega_p^2 e^-x x (1 - x/2). All three are zero at x = 0, hence C2 across t0.
    """

    def __init__(self, q0: float, q1: float, omega_p: float, t0: float = 0.0) -> None:
        self.q0 = float(_SPEC["q0"].check(q0))
        self.q1 = float(_SPEC["q1"].check(q1))
        self.omega_p = float(_SPEC["omega_p"].check(omega_p))
        self.t0 = float(_SPEC["t0"].check(t0))

    def sample(self, t: float) -> RefSample:
        x = self.omega_p * (_check_time(t) - self.t0)
        if x <= 0.0:
            return RefSample(self.q0, 0.0, 0.0)
        move = self.q1 - self.q0
        ex = math.exp(-x)
        return RefSample(
            self.q0 + move * (1.0 - ex * (1.0 + x + 0.5 * x * x)),
            move * self.omega_p * ex * 0.5 * x * x,
            move * self.omega_p**2 * ex * x * (1.0 - 0.5 * x),
        )


class Sine:
    """Sinusoid ``offset + amplitude w(t - t0) sin(2 pi frequency_hz (t - t0))`` with a smooth fade-in.

    The envelope w rises from 0 to 1 over ``fade`` seconds with the quintic blend (w, w', w'' zero at the
    start and w', w'' zero at its end), so the reference starts at ``offset`` with zero velocity and
    acceleration and stays C2 everywhere; after the fade it is a pure sine.
    """

    def __init__(self, amplitude: float, frequency_hz: float, offset: float = 0.0, t0: float = 0.0,
                 fade: float = 1.0) -> None:
        self.amplitude = float(_SPEC["amplitude"].check(amplitude))
        self.frequency_hz = float(_SPEC["frequency"].check(frequency_hz))
        self.offset = float(_SPEC["q0"].check(offset))
        self.t0 = float(_SPEC["t0"].check(t0))
        self.fade = float(_SPEC["fade"].check(fade))

    def sample(self, t: float) -> RefSample:
        tau = _check_time(t) - self.t0
        if tau <= 0.0:
            return RefSample(self.offset, 0.0, 0.0)
        omega = 2.0 * math.pi * self.frequency_hz
        a_sn, a_cs = self.amplitude * math.sin(omega * tau), self.amplitude * math.cos(omega * tau)
        return _faded(self.offset, tau / self.fade, self.fade, a_sn, omega * a_cs, -omega * omega * a_sn)


#: Spacing of the multisine's table [s]
TABLE_STEP = 5e-4


class Multisine:
    """Periodic identification excitation: lines at k / period Hz over [f_low, f_high], equal acceleration.

    q_rd = q0 + c w(t - t0) s(t - t0) with s(t) = -sum_k sin(omega_k t + phi_k) / omega_k^2, so the desired
    acceleration (and the torque a rigid hub needs, J ddq) has the same amplitude c at every line: the
    excitation is spread evenly over the band instead of piling up at its low end, as a flat position
    spectrum would. Schroeder's phases phi_k = -pi k (k - 1) / N (Schroeder 1970) keep the crest factor low;
    c is chosen so that max |c s| over one period (on a grid of 20 points per period of the highest line)
    is ``amplitude``: the hub's excursion from q0 is bounded whatever the band. The quintic fade-in w over
    ``fade`` seconds, as in :class:`Sine`, makes the profile C2 at its start; after it the signal repeats
    exactly every ``period`` seconds, which identification needs (every line is a DFT bin of a period).
    """

    def __init__(self, amplitude: float, f_low: float, f_high: float, period: float, offset: float = 0.0,
                 t0: float = 0.0, fade: float = 1.0) -> None:
        self.amplitude = float(_SPEC["amplitude"].check(amplitude))
        f_low, f_high = float(_SPEC["f_low"].check(f_low)), float(_SPEC["f_high"].check(f_high))
        self.period = float(_SPEC["multisine_period"].check(period))
        self.offset = float(_SPEC["q0"].check(offset))
        self.t0 = float(_SPEC["t0"].check(t0))
        self.fade = float(_SPEC["fade"].check(fade))
        k = np.arange(math.ceil(f_low * self.period - 1e-9), math.floor(f_high * self.period + 1e-9) + 1)
        k = k[k > 0]
        if f_high <= f_low or k.size == 0:
            raise ParameterError(
                f"multisine: no line k / multisine_period in [f_low, f_high] = [{f_low:g}, {f_high:g}] Hz "
                f"with multisine_period {self.period:g} s: f_high must exceed f_low by at least 1/period")
        self.frequencies = k / self.period  # Hz, the excited lines
        self._omega = 2.0 * math.pi * self.frequencies
        i = np.arange(1, k.size + 1)
        self._phi = -math.pi * i * (i - 1) / k.size
        self._c = 1.0  # shape() scales by it: unscaled while the peak is found
        dense = np.linspace(0.0, self.period, math.ceil(20.0 * f_high * self.period), endpoint=False)
        self._c = self.amplitude / float(np.max(np.abs(self.shape(dense)[0])))
        # sample() interpolates a table of one period (cubic Hermite on each of s, ds, dds with its own
        # derivative; 0.5 ms spacing: error below 1e-8 of each signal's peak up to 15 Hz): a direct sum
        # over the lines costs 10-40 us a sample, the loop's whole budget for the trajectory
        self._n = math.ceil(self.period / TABLE_STEP)
        self._dt = self.period / self._n
        table = self.shape(np.arange(self._n + 1) * self._dt)
        self._table = [list(map(float, row)) for row in table]

    def shape(self, tau: np.ndarray) -> np.ndarray:
        """Rows c s, c ds, c dds, c d3s (without fade or offset) at the times ``tau`` [s] after t0."""
        arg = np.outer(tau, self._omega) + self._phi
        sn, cs = np.sin(arg), np.cos(arg)
        return self._c * np.stack([-sn @ self._omega**-2.0, -cs @ self._omega**-1.0, sn.sum(axis=1),
                                   cs @ self._omega])

    def sample(self, t: float) -> RefSample:
        tau = _check_time(t) - self.t0
        if tau <= 0.0:
            return RefSample(self.offset, 0.0, 0.0)
        x = (tau % self.period) / self._dt
        i = min(int(x), self._n - 1)
        u = x - i
        # cubic Hermite basis on [0, 1]
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, 3 * u2 - 2 * u3, u3 - u2
        s, ds, dds, d3s = self._table
        dt = self._dt

        def at(y: list[float], dy: list[float]) -> float:
            return h00 * y[i] + h10 * dt * dy[i] + h01 * y[i + 1] + h11 * dt * dy[i + 1]

        return _faded(self.offset, tau / self.fade, self.fade, at(s, ds), at(ds, dds), at(dds, d3s))


def make_trajectory(**params: object) -> Quintic | PrefilteredStep | Sine | Multisine:
    """Build the profile named by ``profile`` from TRAJECTORY_PARAMS (unknown or bad values raise
    ParameterError). Default: quintic 0 -> pi/4 rad in 5 s from t0 = 0 (the default experiment)."""
    p = validate(TRAJECTORY_PARAMS, params)
    builders = {
        "quintic": lambda: Quintic(p["q0"], p["q1"], p["T"], p["t0"]),
        "step": lambda: PrefilteredStep(p["q0"], p["q1"], p["omega_p"], p["t0"]),
        "sine": lambda: Sine(p["amplitude"], p["frequency"], p["q0"], p["t0"], p["fade"]),
        "multisine": lambda: Multisine(p["amplitude"], p["f_low"], p["f_high"], p["multisine_period"],
                                       p["q0"], p["t0"], p["fade"]),
    }
    return builders[p["profile"]]()

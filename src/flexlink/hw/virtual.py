"""The virtual board: a Q8-series board wired to a FLEXGAGE/SRV02 rig, emulated with the plant physics.

What it models (each a parameter with the real rig's value as default, flexlink.hw.rig): the DAC (+-10 V, 16
bits) and the amplifier gain; the SRV02 motor, tau = C1 V - (C2 + Beq) dtheta, with V held over each period
and the speed terms integrated with the arm (the back-EMF acts continuously: holding it over the period, as
an explicit scheme would, lowers the hub's apparent inertia by (C2 + Beq) h / 2, 1.5 % of the FLEXGAGE's
M_r*, which an identification then reports as the rig's); the arm itself (flexlink.model.plant.Plant, the
same integrator as the simulated plant); the encoder (4096 counts/rev, counts truncated towards minus
infinity, zero at start, ``encoder_sign`` for the wiring); the strain gauge (equivalent tip deflection c .
q_f over the true calibration, plus the true offset and Gaussian noise, through the 16-bit +-10 V ADC); the
board watchdog (0 V when the output has not been written for ``watchdog`` s) and a write's ``hold`` (0 V
at its sample, board time). Wiring errors can be emulated
with ``encoder_sign`` and ``motor_sign``.

Pacing: with ``paced`` the board keeps its own 1/period clock on the monotonic clock (``read`` sleeps to
the next sample; a late reader gets the newest sample, the physics having run every period with the
output held, and ``missed`` counts the skipped samples). Unpaced, each ``read`` advances one period at
once: deterministic and as fast as the CPU, for tests and batch runs.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from flexlink.errors import ParameterError
from flexlink.hw.board import ADC_RANGE, DAC_RANGE, BoardError, BoardSample, quantise
from flexlink.hw.rig import C1_SRV02, C2_SRV02, FLEXGAGE, INCH, gauge_row
from flexlink.model.arm import ArmParameters
from flexlink.model.plant import Plant


class VirtualBoard:
    """See the module docstring. ``state`` is the rig's true [q, dq] (for tests and analysis)."""

    def __init__(
        self,
        arm: ArmParameters = FLEXGAGE,
        period: float = 1e-3,
        paced: bool = True,
        counts_per_rev: int = 4096,
        encoder_sign: int = 1,
        motor_sign: int = 1,
        gauge_m_per_volt: float = INCH,
        gauge_offset: float = 0.0,
        gauge_noise: float = 1e-3,
        C1: float = C1_SRV02,
        C2: float = C2_SRV02,
        Beq: float = 0.004,
        amp_gain: float = 1.0,
        watchdog: float = 0.1,
        seed: int = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(period) and period > 0):
            raise ParameterError(f"period: must be a positive number of seconds, got {period!r}")
        if not watchdog > period:
            raise ParameterError(f"watchdog: must exceed the period {period:g} s, got {watchdog!r}")
        for name, sign in (("encoder_sign", encoder_sign), ("motor_sign", motor_sign)):
            if sign not in (1, -1):
                raise ParameterError(f"{name}: must be +1 or -1, got {sign!r}")
        if gauge_noise < 0:
            raise ParameterError(f"gauge_noise: must be >= 0 V, got {gauge_noise!r}")
        self.arm = arm
        self.period = period
        self.paced = paced
        self._count = 2.0 * math.pi / counts_per_rev
        self._encoder_sign = encoder_sign
        self._motor_sign = motor_sign
        self._gauge_scale = 1.0 / gauge_m_per_volt
        self._gauge_offset = gauge_offset
        self._gauge_noise = gauge_noise
        self._motor = (C1 * amp_gain, C2 + Beq)  # torque per DAC volt, speed damping
        self._watchdog = watchdog
        self._rng = np.random.default_rng(seed)
        self._clock = clock
        self._plant: Plant | None = None
        self._closed = False

    # --- the Board contract -------------------------------------------------------------------------
    def start(self) -> None:
        if self._plant is not None:
            raise BoardError("virtual board: already started")
        self._plant = Plant(self.arm, h=self.period, hub_damping=self._motor[1])
        # compile the integrator now: the first period must not take the JIT's second
        self._plant.model.step(self._plant.x, 0.0, self.period, self._plant.substeps)
        self._c = gauge_row(self._plant.model)
        self._volts = 0.0  # what the DAC outputs
        self._written = 0  # sample index of the last write (watchdog)
        self._until = math.inf  # sample index at which the last write's hold runs out
        self._k = 0
        self._t0 = self._clock()

    def read(self) -> BoardSample:
        plant = self._running()
        target = self._k + 1
        if self.paced:
            now = self._clock() - self._t0
            if now < target * self.period:
                time.sleep(target * self.period - now)  # the board's sample clock
            else:  # late: the newest sample (never an older one: now / period may round just below k)
                target = max(target, int(now / self.period))
        missed = target - self._k - 1
        expired = command_expired = False
        while self._k < target:
            if self._volts != 0.0:
                if self._k >= self._until:
                    self._volts, command_expired = 0.0, True
                elif (self._k - self._written) * self.period >= self._watchdog:
                    self._volts, expired = 0.0, True
            plant.advance(self._motor[0] * self._motor_sign * self._volts)
            self._k += 1
        q = plant.q
        counts = math.floor(self._encoder_sign * q[0] / self._count)
        gauge = float(self._c @ q[1:]) * self._gauge_scale + self._gauge_offset
        gauge += self._gauge_noise * float(self._rng.standard_normal())
        return BoardSample(
            self._k * self.period, counts, quantise(gauge, ADC_RANGE), missed, expired, command_expired
        )

    def write(self, volts: float, hold: int | None = None) -> float:
        self._running()
        if not math.isfinite(volts):
            raise BoardError(f"virtual board: refusing to write a non-finite voltage {volts!r}")
        self._volts = quantise(volts, DAC_RANGE)
        self._written = self._k
        self._until = math.inf if hold is None else self._k + hold
        return self._volts

    def close(self) -> None:
        if self._plant is not None:
            self._volts = 0.0
        self._closed = True

    # --- the rig's truth -------------------------------------------------------------------------------
    @property
    def state(self) -> NDArray[np.float64]:
        return self._running().x.copy()

    @property
    def index(self) -> int:
        """Sample periods run since ``start()`` (the board clock's count)."""
        return self._k

    @property
    def volts(self) -> float:
        """The voltage the DAC outputs now."""
        return self._volts

    def _running(self) -> Plant:
        if self._plant is None or self._closed:
            raise BoardError("virtual board: not started" if self._plant is None else "virtual board: closed")
        return self._plant

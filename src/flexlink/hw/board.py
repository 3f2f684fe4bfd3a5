"""The board interface the hardware bridge drives: one encoder, one analog input (the strain gauge), one
analog output (the motor amplifier), a hardware-paced sample clock and a watchdog.

Backends: :class:`flexlink.hw.virtual.VirtualBoard` (the rig emulated with the plant physics) and
:class:`flexlink.hw.quanser.QuanserBoard` (Quanser HIL, a Q8-series card). Both follow the same contract:

- ``start()`` opens the board, sets the output to 0 V, arms the board watchdog (0 V on expiry) and starts
  the sample clock at 1/``period``; the encoder count is zero at start.
- ``read()`` blocks until the next sample and returns it (a reader late by m periods gets the newest
  sample and ``missed = m - 1``; the samples it skipped are counted, never queued up).
- ``write(volts, hold=None)`` sets the analog output (clipped to the DAC range, quantised) and reloads the
  watchdog; it returns the voltage the DAC actually outputs. ``hold`` (a whole number of periods) is the
  command's expiry: the board itself sets 0 V at the sample ``hold`` periods after the last one read, unless
  written again before, and the sample read next says so (``command_expired``). The expiry is thus timed
  by the board's clock, not by the thread that writes: a bridge starved of the CPU for a while (a busy
  machine) cannot keep a stale voltage on the motor. None: the output holds until the next write.
- ``close()`` writes 0 V, stops the clock and the watchdog and releases the board; it is idempotent and
  must be called on every path (the bridge calls it from ``finally``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from flexlink.errors import FlexlinkError

DAC_RANGE = 10.0  # V: Q8-series analog outputs, +-10 V (DESIGN.md section 5)
ADC_RANGE = 10.0  # V: its analog inputs (+-10 V range selected)
DAC_BITS = 16


class BoardError(FlexlinkError):
    """The board cannot be opened or used; the message says which board, what failed and what to check."""


@dataclass(frozen=True)
class BoardSample:
    """One sample of the inputs. ``t`` is board time since ``start()`` [s]."""

    t: float
    encoder_counts: int
    gauge_volts: float
    missed: int = 0  # sample periods skipped since the previous read (the reader was late)
    watchdog_expired: bool = False  # the board watchdog zeroed the output since the previous read
    command_expired: bool = False  # a write's hold ran out and the board set 0 V since the previous read


def quantise(volts: float, full_scale: float = DAC_RANGE, bits: int = DAC_BITS) -> float:
    """``volts`` clipped to +-full_scale and rounded to the converter's step 2 full_scale / 2^bits."""
    step = 2.0 * full_scale / 2**bits
    clipped = min(max(volts, -full_scale), full_scale - step)
    return round(clipped / step) * step


class Board(Protocol):
    """What the bridge needs from a board (see the module docstring for the contract)."""

    period: float

    def start(self) -> None: ...

    def read(self) -> BoardSample: ...

    def write(self, volts: float, hold: int | None = None) -> float: ...

    def close(self) -> None: ...

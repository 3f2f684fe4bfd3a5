"""The bridge's safety supervisor: whether the motor may be driven, and with what voltage.

States: disarmed (start), armed, and a latched fault (which also disarms). The output is 0 V unless the
bridge is armed, no fault is latched and the last torque command is fresh. Rules, checked every sample
(times are the caller's monotonic clock [s]):

- arming is refused with the reason when a fault is latched (reset first), when more than one node
  publishes torque_command (command conflict) or when no command arrived within ``command_timeout``
  (start the controller first);
- a disarm (the operator's, or a command conflict's) and a latched fault *hold*: only an explicit arm
  (the operator's: ``arm(..., explicit=True)``) arms again; an automatic arm (the virtual rig's
  ``auto_arm``) is refused while held, so it arms only at start-up and after a command timeout;
- command timeout: a sample more than ``command_timeout`` after the last command gives 0 V, sets
  ``watchdog_expired`` and disarms: commands resuming do not restart the motor, re-arming does. Checked
  at every sample, so 0 V is written within ``command_timeout`` + 1 period of the last command, and
  reaches the motor by the end of the next period (the issue's "timeout + 2 samples"). Every voltage is
  written with that deadline as its hold (:meth:`Supervisor.hold`), which the board enforces on its own
  clock (flexlink.hw.board): a bridge too starved to take its samples still leaves the motor at 0 V on
  time. The board's ``command_expired`` disarms as a timeout does unless a fresh command has come since
  (the controller is alive and the lateness was the bridge's: it drives again with that command);
- hub angle beyond ``hub_limit`` (encoder, direct), gauge tip deflection beyond ``tip_limit`` (gauge,
  direct), a command needing more than ``voltage_fault`` (a unit or gain error, not a move), a non-finite
  command, or the board watchdog expiring: fault latched, 0 V. ``reset`` clears a fault only once the
  condition has gone (a hub still beyond its limit must be brought back by hand first);
- within those, the voltage is clipped to +-``voltage_limit`` (``saturated``).

Voltages are motor voltages (the amplifier's output, amp_gain times the DAC's), so the limits mean the
same with a gain-3 amplifier; the DAC's own +-10 V range clips what the board can output.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from flexlink.errors import FlexlinkError, ParameterError
from flexlink.hw.rig import V_NOMINAL
from flexlink.params import ParamSpec

SAFETY_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "command_timeout",
        0.01,
        "longest time without a torque_command before 0 V (and disarm)",
        "s",
        low=0.0,
        low_open=True,
        high=1.0,
    ),
    ParamSpec(
        "hub_limit",
        1.6,
        "largest |theta| before a fault latches (0 at start: the encoder zero)",
        "rad",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "tip_limit",
        0.06,
        "largest |gauge tip deflection| before a fault latches",
        "m",
        low=0.0,
        low_open=True,
    ),
    ParamSpec(
        "voltage_limit",
        V_NOMINAL,
        "clip of the motor voltage (SRV02 nominal input 6 V; lower it for a first run)",
        "V",
        low=0.0,
        low_open=True,
        high=30.0,
    ),
    ParamSpec(
        "voltage_fault",
        10.0,
        "a command needing a motor voltage above this is a fault, not a saturation (default: the DAC "
        "range at amp_gain 1)",
        "V",
        low=0.0,
        low_open=True,
    ),
)


class SafetyError(FlexlinkError):
    """An arm or reset request was refused; the message says why."""


@dataclass(frozen=True)
class Limits:
    command_timeout: float = 0.01
    hub_limit: float = 1.6
    tip_limit: float = 0.06
    voltage_limit: float = V_NOMINAL
    voltage_fault: float = 10.0

    @classmethod
    def of(cls, p: dict) -> Limits:
        """From a validated parameter set (SAFETY_PARAMS names; extra names are ignored)."""
        limits = cls(**{k: p[k] for k in cls.__dataclass_fields__})
        if limits.voltage_fault < limits.voltage_limit:
            raise ParameterError(
                f"voltage_fault ({limits.voltage_fault:g} V) must be >= voltage_limit "
                f"({limits.voltage_limit:g} V)"
            )
        return limits


@dataclass(frozen=True)
class Output:
    volts: float  # the voltage to write
    command: float  # the voltage the command asked for (before the clip); 0 when not driving
    saturated: bool


class Supervisor:
    """See the module docstring. Not thread-safe: the bridge serialises calls."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.armed = False
        self.fault = ""
        self.watchdog_expired = False
        self.held = False  # disarmed by the operator (or a fault): only an explicit arm arms again
        self._tau = 0.0
        self._t_command: float | None = None

    def command(self, tau: float, now: float) -> None:
        """A torque_command [N m] arrived at ``now``."""
        if not math.isfinite(tau):
            self._latch(f"non-finite torque command {tau!r}")
            return
        self._tau, self._t_command = tau, now

    def arm(self, now: float, publishers: int, explicit: bool = True) -> None:
        """Arm, or raise SafetyError saying why not. ``explicit``: the operator's request (else an
        automatic one, refused while a disarm or a fault holds)."""
        if self.held and not explicit:
            raise SafetyError("held disarmed (an operator's disarm or a fault): only an explicit arm "
                              "arms again")
        if self.fault:
            raise SafetyError(f"fault latched ({self.fault}): reset it first")
        if publishers > 1:
            raise SafetyError(f"command conflict: {publishers} publishers on torque_command, expected one")
        if not self._fresh(now):
            raise SafetyError(
                f"no torque_command within command_timeout = {self.limits.command_timeout:g} s: start the "
                "controller first"
            )
        self.armed, self.watchdog_expired, self.held = True, False, False

    def disarm(self) -> None:
        """Disarm and hold (see the module docstring)."""
        self.armed, self.held = False, True

    def reset(self, theta: float, tip: float) -> None:
        """Clear a latched fault if nothing is out of its limits now; else raise SafetyError."""
        problem = self._limit_problem(theta, tip)
        if problem:
            raise SafetyError(f"cannot reset: {problem}")
        self.fault = ""

    def output(
        self, now: float, theta: float, tip: float, dtheta: float, volts_for: Callable[[float, float], float]
    ) -> Output:
        """The output for this sample. ``volts_for(tau, dtheta)`` is the motor model's inversion."""
        problem = self._limit_problem(theta, tip)
        if problem:
            self._latch(problem)
        if not self.armed:
            return Output(0.0, 0.0, False)
        if not self._fresh(now):
            self.armed, self.watchdog_expired = False, True
            return Output(0.0, 0.0, False)
        volts = volts_for(self._tau, dtheta)
        if not abs(volts) <= self.limits.voltage_fault:
            self._latch(
                f"command needs {volts:.3g} V, beyond voltage_fault = {self.limits.voltage_fault:g} V"
            )
            return Output(0.0, volts, False)
        clip = self.limits.voltage_limit
        return Output(min(max(volts, -clip), clip), volts, abs(volts) > clip)

    def hold(self, now: float, period: float) -> int:
        """Sample periods from the one just read that the voltage decided at ``now`` may stand: the
        sample at which a punctual bridge would find the command stale (age > command_timeout)."""
        return math.floor((self.limits.command_timeout - self.command_age(now)) / period) + 1

    def command_expired(self, now: float) -> bool:
        """The board ended a hold (the bridge was late): a command timeout, True, unless a fresh command
        has arrived since (the commands flow; the lateness was the bridge's, which the hold bounded)."""
        if self._fresh(now) or not self.armed:
            return False
        self.armed, self.watchdog_expired = False, True
        return True

    def board_watchdog_expired(self) -> None:
        self._latch("the board watchdog expired: the bridge did not write in time")

    def command_age(self, now: float) -> float:
        """s since the last valid command arrived (inf before the first)."""
        return math.inf if self._t_command is None else now - self._t_command

    def _fresh(self, now: float) -> bool:
        return self.command_age(now) <= self.limits.command_timeout

    def _limit_problem(self, theta: float, tip: float) -> str:
        if not abs(theta) <= self.limits.hub_limit:
            return f"hub angle {theta:.3f} rad beyond hub_limit = {self.limits.hub_limit:g} rad"
        if not abs(tip) <= self.limits.tip_limit:
            return f"tip deflection {tip:.4f} m beyond tip_limit = {self.limits.tip_limit:g} m"
        return ""

    def _latch(self, reason: str) -> None:
        if not self.fault:
            self.fault = reason
        self.armed, self.held = False, True

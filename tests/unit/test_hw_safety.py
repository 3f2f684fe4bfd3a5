"""The bridge's safety supervisor (flexlink.hw.safety): arming, command timeout, limits, latched faults,
voltage clip, and the limits' parameter check.

The supervisor is driven directly with sample times ``now``; the motor inversion is the rig's
(``Conversions().voltage``). Times that must land exactly on a timeout boundary use binary fractions of a
second (exact in floating point).
"""

from __future__ import annotations

import math

import pytest

from flexlink.errors import ParameterError
from flexlink.hw.rig import C1_SRV02, C2_SRV02, Conversions
from flexlink.hw.safety import SAFETY_PARAMS, Limits, SafetyError, Supervisor
from flexlink.params import validate

VOLTS_FOR = Conversions().voltage
TAU = 0.1  # N m: about 0.78 V at rest, inside every limit


def out(sup: Supervisor, now: float, theta: float = 0.0, tip: float = 0.0, dtheta: float = 0.0):
    return sup.output(now, theta, tip, dtheta, VOLTS_FOR)


def armed(limits: Limits | None = None, tau: float = TAU, now: float = 0.0) -> Supervisor:
    sup = Supervisor(limits or Limits())
    sup.command(tau, now)
    sup.arm(now, 1)
    return sup


def test_disarmed_supervisor_outputs_zero_volts_even_with_a_fresh_command():
    sup = Supervisor(Limits())
    sup.command(TAU, 0.0)
    o = out(sup, 0.001)
    assert (o.volts, o.saturated, sup.armed) == (0.0, False, False)


def test_armed_supervisor_outputs_the_motor_voltage_of_the_command():
    # V = (tau + C2 dtheta) / C1: the command plus the back-EMF at the estimated speed
    sup = armed()
    assert out(sup, 0.001).volts == pytest.approx(TAU / C1_SRV02, rel=1e-12)
    assert out(sup, 0.002, dtheta=3.0).volts == pytest.approx((TAU + 3.0 * C2_SRV02) / C1_SRV02, rel=1e-12)


def test_arming_is_refused_with_a_latched_fault_until_reset():
    sup = Supervisor(Limits())
    sup.command(TAU, 0.0)
    out(sup, 0.0, theta=2.0)  # beyond hub_limit: latches
    with pytest.raises(SafetyError, match="fault latched.*hub angle.*reset"):
        sup.arm(0.0, 1)
    assert not sup.armed


def test_an_operators_disarm_or_a_fault_holds_until_an_explicit_arm():
    sup = armed()
    sup.command(TAU, 0.001)
    sup.disarm()  # the operator's
    with pytest.raises(SafetyError, match="held disarmed.*only an explicit arm"):
        sup.arm(0.002, 1, explicit=False)  # auto_arm, with the commands fresh
    assert not sup.armed and out(sup, 0.002).volts == 0.0
    sup.arm(0.002, 1)  # the operator's arm
    assert sup.armed and out(sup, 0.003).volts > 0.0
    # a command timeout does not hold: an automatic arm may follow it once commands are fresh again
    out(sup, 0.1)
    assert sup.watchdog_expired and not sup.armed
    sup.command(TAU, 0.2)
    sup.arm(0.2, 1, explicit=False)
    assert sup.armed
    # a fault holds, also once it is reset
    out(sup, 0.201, theta=2.0)
    sup.reset(0.0, 0.0)
    with pytest.raises(SafetyError, match="held disarmed"):
        sup.arm(0.202, 1, explicit=False)
    sup.arm(0.202, 1)
    assert sup.armed


def test_arming_is_refused_on_a_command_conflict():
    sup = Supervisor(Limits())
    sup.command(TAU, 0.0)
    with pytest.raises(SafetyError, match="command conflict: 2 publishers"):
        sup.arm(0.0, 2)
    assert not sup.armed


def test_arming_is_refused_without_a_fresh_command():
    sup = Supervisor(Limits(command_timeout=0.01))
    with pytest.raises(SafetyError, match="no torque_command within command_timeout"):
        sup.arm(0.0, 1)  # none at all
    sup.command(TAU, 0.0)
    with pytest.raises(SafetyError, match="start the controller"):
        sup.arm(0.02, 1)  # one, but stale
    assert not sup.armed


def test_command_timeout_gives_zero_volts_after_the_timeout_and_disarms():
    # h = 2^-10 s, timeout = 10 h: sample times and their differences are exact, so the sample exactly
    # command_timeout after the last command is still "within" it and the next one is not.
    h = 2.0**-10
    limits = Limits(command_timeout=10 * h)
    j = 40  # the last sample with a command
    sup = armed(limits)
    volts = {}
    for k in range(1, j + 30):
        if k <= j:
            sup.command(TAU, k * h)
        volts[k] = out(sup, k * h).volts
        if k == j + 10:
            assert sup.armed and not sup.watchdog_expired
    assert all(volts[k] != 0.0 for k in range(1, j + 11))
    assert all(volts[k] == 0.0 for k in range(j + 11, j + 30))
    assert sup.watchdog_expired and not sup.armed and sup.fault == ""


def test_commands_resuming_after_a_timeout_do_not_restart_the_motor_until_armed():
    h = 1e-3
    sup = armed(Limits(command_timeout=0.01))
    out(sup, 0.05)  # 50 ms without a command: timed out
    assert not sup.armed and sup.watchdog_expired
    for k in range(51, 80):
        sup.command(TAU, k * h)
        assert out(sup, k * h).volts == 0.0
    sup.arm(80 * h, 1)
    assert not sup.watchdog_expired
    assert out(sup, 81 * h).volts != 0.0


@pytest.mark.parametrize(
    ("h", "timeout"), [(1e-3, 0.01), (1e-3, 0.05), (4e-3, 0.05), (1e-3, 0.0015), (2e-3, 0.01)]
)
@pytest.mark.parametrize("phase", [0.0, 0.3, 0.999])
def test_zero_volts_come_within_one_period_after_the_command_timeout_in_all_cases(h, timeout, phase):
    # Commands arrive every period at a phase between the samples, then stop; every sample within the
    # timeout of the last command still drives, and 0 V comes at most timeout + 1 period after it
    # (written then; on the motor by the end of the next period: the timeout + 2 samples).
    sup = Supervisor(Limits(command_timeout=timeout))
    last = None
    first_zero = None
    for k in range(0, 200):
        now = k * h
        if k > 0:
            v = out(sup, now).volts
            if now - last <= timeout - 1e-12:
                assert v != 0.0, f"0 V at {now} s, only {now - last} s after the last command"
            if v == 0.0 and first_zero is None:
                first_zero = now
        if k < 100:  # the command of this period arrives after its sample
            last = (k + phase) * h
            sup.command(TAU, last)
            if k == 0:
                sup.arm(last, 1)
    assert first_zero is not None and first_zero > last
    assert first_zero - last <= timeout + h + 1e-12


@pytest.mark.parametrize(
    ("theta", "tip", "what"),
    [
        (1.7, 0.0, "hub angle"),
        (-1.7, 0.0, "hub angle"),
        (0.0, 0.07, "tip deflection"),
        (0.0, -0.07, "tip deflection"),
    ],
)
def test_hub_or_tip_beyond_its_limit_latches_a_fault_and_gives_zero_volts(theta, tip, what):
    sup = armed()
    assert out(sup, 0.001, theta=1.5, tip=0.05).volts != 0.0  # inside the limits (1.6 rad, 0.06 m)
    o = out(sup, 0.002, theta=theta, tip=tip)
    assert o.volts == 0.0
    assert what in sup.fault and not sup.armed
    sup.command(TAU, 0.003)
    assert out(sup, 0.003).volts == 0.0  # back inside and commanded: still latched


def test_reset_is_refused_while_the_limit_is_exceeded_and_does_not_rearm():
    sup = armed()
    out(sup, 0.001, theta=1.8)
    with pytest.raises(SafetyError, match="cannot reset: hub angle"):
        sup.reset(1.8, 0.0)
    with pytest.raises(SafetyError, match="cannot reset: tip deflection"):
        sup.reset(0.0, 0.08)
    assert sup.fault
    sup.reset(1.0, 0.0)
    assert sup.fault == "" and not sup.armed
    sup.command(TAU, 0.002)
    assert out(sup, 0.002, theta=1.0).volts == 0.0  # reset does not arm
    sup.arm(0.002, 1)
    assert out(sup, 0.003, theta=1.0).volts != 0.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_command_latches_a_fault_and_gives_zero_volts(bad):
    sup = armed()
    sup.command(bad, 0.001)
    assert "non-finite" in sup.fault and not sup.armed
    assert out(sup, 0.001).volts == 0.0
    with pytest.raises(SafetyError, match="fault latched"):
        sup.arm(0.001, 1)


def test_command_needing_more_than_voltage_fault_latches_a_fault():
    sup = armed(Limits(voltage_limit=6.0, voltage_fault=10.0), tau=1.5)  # 1.5 / C1 = 11.7 V
    o = out(sup, 0.001)
    assert o.volts == 0.0
    assert o.command == pytest.approx(1.5 / C1_SRV02, rel=1e-12)
    assert "voltage_fault" in sup.fault and not sup.armed


@pytest.mark.parametrize("tau", [1.0, -1.0])
def test_command_between_voltage_limit_and_voltage_fault_is_clipped_and_saturated(tau):
    sup = armed(Limits(voltage_limit=6.0, voltage_fault=10.0), tau=tau)  # |tau| / C1 = 7.8 V
    o = out(sup, 0.001)
    assert o.volts == math.copysign(6.0, tau)
    assert o.command == pytest.approx(tau / C1_SRV02, rel=1e-12)
    assert o.saturated and sup.armed and sup.fault == ""


def test_board_watchdog_expiry_latches_a_fault():
    sup = armed()
    sup.board_watchdog_expired()
    assert "board watchdog" in sup.fault and not sup.armed
    assert out(sup, 0.001).volts == 0.0


def test_limits_refuse_a_voltage_fault_below_the_voltage_limit():
    with pytest.raises(ParameterError, match="voltage_fault"):
        Limits.of(validate(SAFETY_PARAMS, {"voltage_limit": 8.0, "voltage_fault": 7.0}))
    equal = Limits.of(validate(SAFETY_PARAMS, {"voltage_limit": 8.0, "voltage_fault": 8.0}))
    assert equal.voltage_fault == equal.voltage_limit == 8.0
    assert Limits.of(validate(SAFETY_PARAMS, {})) == Limits()

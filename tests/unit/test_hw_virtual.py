"""The virtual board (flexlink.hw.virtual): encoder, gauge and DAC conversion, the motor, the watchdog and
the paced sample clock.

Unpaced boards advance one period per ``read`` (no sleeping); the paced clock is tested with an injected
fake clock and a ``time.sleep`` that records instead of sleeping. Reference values are derived here: the
converter steps (2 x 10 V / 2^16), the encoder step (2 pi / 4096) and the motor's steady speed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import flexlink.hw.virtual as virtual
from flexlink.hw.board import BoardError
from flexlink.hw.rig import C1_SRV02, C2_SRV02, FLEXGAGE, gauge_row
from flexlink.hw.virtual import VirtualBoard
from flexlink.model.arm import ArmModel

H = 1e-3
DAC_STEP = 20.0 / 2**16  # V: 16 bits over +-10 V (DAC and ADC alike)
COUNT = 2.0 * math.pi / 4096  # rad per encoder count


def started(**kwargs) -> VirtualBoard:
    board = VirtualBoard(paced=False, **kwargs)
    board.start()
    return board


def excitation(k: int) -> float:
    """A voltage that turns the hub both ways and rings the link: 2 V at 1.5 Hz plus a 0.5 V kick."""
    return 2.0 * math.cos(2.0 * math.pi * 1.5 * k * H) + (0.5 if 100 <= k < 140 else 0.0)


def test_encoder_counts_are_the_hub_angle_truncated_to_counts_with_the_wiring_sign():
    plus, minus = started(gauge_noise=0.0), started(gauge_noise=0.0, encoder_sign=-1)
    assert (plus.read().encoder_counts, minus.read().encoder_counts) == (0, 0)  # zero at start
    seen_negative = False
    for k in range(1, 1200):
        plus.write(excitation(k))
        minus.write(excitation(k))
        a, b = plus.read(), minus.read()
        theta = plus.state[0]
        assert minus.state[0] == theta  # same rig, same input: only the wiring differs
        assert a.encoder_counts == math.floor(theta / COUNT)
        assert b.encoder_counts == math.floor(-theta / COUNT)
        if theta / COUNT != a.encoder_counts:  # floor(-x) = -floor(x) - 1 off the count boundaries
            assert b.encoder_counts == -a.encoder_counts - 1
        seen_negative |= theta < -COUNT
    assert seen_negative


def test_noise_free_gauge_reads_the_calibrated_tip_deflection_plus_offset_quantised():
    m_per_volt, offset = 0.01, 0.3
    board = started(gauge_noise=0.0, gauge_m_per_volt=m_per_volt, gauge_offset=offset)
    c = gauge_row(ArmModel(FLEXGAGE))
    largest = 0.0
    for k in range(600):
        board.write(excitation(k))
        s = board.read()
        q_f = board.state[1:3]
        raw = float(c @ q_f) / m_per_volt + offset
        codes = s.gauge_volts / DAC_STEP
        assert codes == pytest.approx(round(codes), abs=1e-9)  # a whole number of ADC steps
        assert s.gauge_volts == pytest.approx(round(raw / DAC_STEP) * DAC_STEP, abs=1e-12)
        assert abs(s.gauge_volts - raw) <= DAC_STEP / 2 + 1e-12
        largest = max(largest, abs(raw - offset))
    assert largest > 100 * DAC_STEP  # the link did deflect: the check was not only on the offset


def test_gauge_noise_has_the_requested_standard_deviation_and_is_seeded():
    noise = 1e-3
    clean = started(gauge_noise=0.0)
    noisy, again = started(gauge_noise=noise, seed=3), started(gauge_noise=noise, seed=3)
    diff = []
    for k in range(2000):
        for b in (clean, noisy, again):
            b.write(excitation(k))
        g0, g1, g2 = clean.read().gauge_volts, noisy.read().gauge_volts, again.read().gauge_volts
        assert g1 == g2
        diff.append(g1 - g0)
    # Gaussian noise plus two roundings of +-step/2 (variance step^2 / 12 each); 2000 samples: ~2 % spread
    expected = math.sqrt(noise**2 + 2 * DAC_STEP**2 / 12)
    assert float(np.std(diff)) == pytest.approx(expected, rel=0.06)


def test_write_clips_to_the_dac_range_and_returns_the_quantised_voltage():
    board = started()
    top = board.write(25.0)
    assert top == pytest.approx(10.0 - DAC_STEP, abs=1e-12) and top < 10.0
    assert board.volts == top
    assert board.write(-25.0) == pytest.approx(-10.0, abs=1e-12)
    v = board.write(1.0)
    assert v == pytest.approx(round(1.0 / DAC_STEP) * DAC_STEP, abs=1e-12) and v != 1.0
    assert board.volts == v


@pytest.mark.parametrize("volts", [math.nan, math.inf, -math.inf])
def test_write_refuses_a_non_finite_voltage_and_keeps_the_output(volts):
    board = started()
    held = board.write(2.0)
    with pytest.raises(BoardError, match="non-finite"):
        board.write(volts)
    assert board.volts == held


def test_reading_or_writing_before_start_or_after_close_is_refused():
    board = VirtualBoard(paced=False)
    with pytest.raises(BoardError, match="not started"):
        board.read()
    with pytest.raises(BoardError, match="not started"):
        board.write(0.0)
    board.start()
    board.write(1.0)
    board.read()
    board.close()
    assert board.volts == 0.0
    with pytest.raises(BoardError, match="closed"):
        board.read()
    with pytest.raises(BoardError, match="closed"):
        board.write(0.0)
    board.close()  # idempotent


@pytest.mark.parametrize(
    ("motor_sign", "amp_gain", "Beq"), [(1, 1.0, 0.004), (-1, 1.0, 0.004), (1, 3.0, 0.0)]
)
def test_constant_voltage_drives_the_hub_to_the_motor_steady_speed(motor_sign, amp_gain, Beq):
    # Steady spin: q_f = 0, ddq = 0 solve the arm equations, so the hub torque must vanish:
    # C1 amp_gain (motor_sign V) - (C2 + Beq) w = 0  =>  w = motor_sign C1 amp_gain V / (C2 + Beq).
    # The mechanical time constant is J / (C2 + Beq) < 0.1 s; after 2 s the link's ringing (zeta = 0.03)
    # leaves the speed within 1e-5 of it and the modal rates below 1e-4 m/s.
    board = started(motor_sign=motor_sign, amp_gain=amp_gain, Beq=Beq, gauge_noise=0.0)
    volts = board.write(0.8)
    for _ in range(2000):
        board.read()
        board.write(0.8)
    speed = motor_sign * C1_SRV02 * amp_gain * volts / (C2_SRV02 + Beq)
    assert board.state[3] == pytest.approx(speed, rel=1e-5)
    np.testing.assert_allclose(board.state[[1, 2, 4, 5]], 0.0, atol=1e-4)


def test_the_motors_speed_terms_act_continuously_as_in_the_observers_model():
    # The board's hub under a small voltage against the bridge observer's model: the arm linearised at
    # rest with the motor's back-EMF and friction as hub damping, discretised exactly (zero-order hold of
    # V only). Holding the speed terms over each period instead (an explicit scheme) would lower the hub's
    # apparent inertia by (C2 + Beq) h / 2, 1.5 % of M_r*: the response would differ by about that much.
    from flexlink.hw.observer import ModalObserver
    from flexlink.hw.rig import Conversions

    board = started(gauge_noise=0.0, Beq=0.004)
    observer = ModalObserver(ArmModel(FLEXGAGE), Conversions(), H, Beq=0.004)
    Ad, Bd = observer.Ad, observer.Bd
    x = np.zeros(len(Ad))
    worst = 0.0
    for k in range(600):
        volts = board.write(0.05 * math.sin(2 * math.pi * 2.0 * k * H) + 0.02)
        board.read()
        x = Ad @ x + Bd * volts
        worst = max(worst, abs(board.state[0] - x[0]))
    assert worst < 1e-3 * abs(x[0])  # the arm's own nonlinearity at these amplitudes is far below it


def test_board_watchdog_zeroes_the_output_once_when_not_written_in_time():
    board = started(watchdog=0.05)
    volts = board.write(2.0)
    expired = []
    for _ in range(120):
        s = board.read()
        if s.watchdog_expired:
            expired.append(s.t)
        if s.t < 0.05:
            assert board.volts == volts  # written less than the watchdog ago: still driving
    assert len(expired) == 1
    assert 0.05 <= expired[0] <= 0.05 + 2 * H
    assert board.volts == 0.0
    board.write(1.0)  # a write brings the output back and reloads the watchdog
    assert not any(board.read().watchdog_expired for _ in range(40)) and board.volts != 0.0


def test_a_writes_hold_sets_zero_volts_at_its_sample_and_a_write_before_it_renews_it():
    board = started(gauge_noise=0.0)
    board.read()  # sample 1
    volts = board.write(2.0, hold=4)  # 0 V at sample 5 unless written again
    seen = []
    for _ in range(6):
        seen.append((board.volts, board.read().command_expired))
    # the periods from samples 1 to 4 driven, from sample 5 on at 0 V; the sample after says so, once
    assert seen == [(volts, False)] * 4 + [(volts, True), (0.0, False)]
    board.write(2.0, hold=2)  # at sample 7: due at 9
    board.read()
    board.write(2.0, hold=2)  # renewed at sample 8: due at 10
    board.read()
    assert board.volts == volts and not board.read().command_expired  # sample 10 read: period 9 driven
    assert board.read().command_expired and board.volts == 0.0
    board.write(1.0)  # no hold: the watchdog alone
    assert not any(board.read().command_expired for _ in range(50)) and board.volts != 0.0


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_late_paced_read_returns_the_newest_sample_and_counts_the_missed_ones(monkeypatch):
    def no_sleep(seconds: float) -> None:
        raise AssertionError(f"a late reader must not sleep ({seconds} s)")

    monkeypatch.setattr(virtual.time, "sleep", no_sleep)
    clock = FakeClock()
    board = VirtualBoard(paced=True, clock=clock, gauge_noise=0.0)
    board.start()
    board.write(3.0)
    clock.now += 5.5 * H
    s = board.read()
    assert s.t == pytest.approx(5 * H, abs=1e-12)
    assert s.missed == 4
    # the physics ran every one of the five periods with the output held
    reference = started(gauge_noise=0.0)
    reference.write(3.0)
    for _ in range(5):
        reference.read()
    np.testing.assert_allclose(board.state, reference.state, rtol=1e-12, atol=1e-15)


def test_early_paced_read_waits_for_the_next_sample_clock_tick(monkeypatch):
    slept = []
    monkeypatch.setattr(virtual.time, "sleep", slept.append)
    clock = FakeClock()
    board = VirtualBoard(paced=True, clock=clock)
    board.start()
    clock.now += 0.3 * H
    s = board.read()
    assert slept == [pytest.approx(0.7 * H, abs=1e-9)]
    assert (s.t, s.missed) == (pytest.approx(H, abs=1e-12), 0)


def test_paced_reads_on_the_sample_instants_never_go_back_whatever_the_rounding(monkeypatch):
    # the clock lands on each sample instant as a float sum: now / period then rounds to either side of k,
    # and a reader must still get sample k (not k - 1 again, which was a missed = -1 sample)
    monkeypatch.setattr(virtual.time, "sleep", lambda seconds: None)
    clock = FakeClock()
    clock.now = 0.0
    board = VirtualBoard(paced=True, clock=clock, gauge_noise=0.0)
    board.start()
    last = 0.0
    for k in range(1, 2101):
        clock.now = k * H  # k H >= k H, while (2001 H) / H = 2000.9999999999998 (k = 2001, 2005, ...)
        s = board.read()
        assert s.missed >= 0 and s.t > last
        last = s.t
    assert last == pytest.approx(2100 * H, abs=H)

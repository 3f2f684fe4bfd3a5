"""The hardware bridge loop (flexlink.hw.bridge): construction from parameters, a deterministic closed
loop through an unpaced VirtualBoard, the torque it reports, the command timeout end to end, and close().

The closed loop is the virtual_robust_adrc graph's controller run in-process at 1 kHz: the bridge's
observer estimate q_r and reported torque feed flexlink.control.eso.ESO, whose estimate feeds the robust
ADRC, whose torque goes back through ``Bridge.command``. A tiny fake board (below) stands in where a
board's failure has to be injected.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexlink.control.eso import ESO
from flexlink.control.laws import make_law
from flexlink.errors import ParameterError
from flexlink.hw.board import BoardError, BoardSample
from flexlink.hw.board_process import RemoteBoard
from flexlink.hw.bridge import CORE_PARAMS, Bridge, make_bridge
from flexlink.hw.observer import ModalObserver
from flexlink.hw.rig import C1_SRV02, C2_SRV02, FLEXGAGE, Conversions
from flexlink.hw.safety import Limits, Supervisor
from flexlink.hw.virtual import VirtualBoard
from flexlink.model.arm import ArmModel
from flexlink.params import validate
from flexlink.trajectory import make_trajectory

H = 1e-3
COUNT = 2.0 * math.pi / 4096
CONV = Conversions()
MODEL = ArmModel(FLEXGAGE)


def bridge_on(board, limits: Limits | None = None) -> Bridge:
    return Bridge(board, CONV, ModalObserver(MODEL, CONV, h=H), Supervisor(limits or Limits()))


class FakeBoard:
    """The Board protocol with a log of calls; ``fail_writes`` makes ``write`` raise BoardError."""

    period = H

    def __init__(self, missed: int = 0, watchdog_at: int | None = None) -> None:
        self.log: list[tuple] = []
        self.fail_writes = False
        self.k = 0
        self.missed = missed
        self.watchdog_at = watchdog_at

    def start(self) -> None:
        self.log.append(("start",))

    def read(self) -> BoardSample:
        self.k += 1 + self.missed
        return BoardSample(self.k * H, 0, 0.0, self.missed, self.k == self.watchdog_at)

    def write(self, volts: float, hold: int | None = None) -> float:
        self.log.append(("write", volts))
        if self.fail_writes:
            raise BoardError("fake board: write failed")
        return volts

    def close(self) -> None:
        self.log.append(("close",))


def test_make_bridge_from_the_default_parameters_builds_a_virtual_bridge():
    bridge = make_bridge(validate(CORE_PARAMS, {}))
    # the board in a process of its own (started by the bridge's start), with the rig's physics
    assert isinstance(bridge.board, RemoteBoard) and bridge.board.period == 1e-3
    assert bridge.board.config["arm"] == FLEXGAGE
    inline = make_bridge(validate(CORE_PARAMS, {"virtual_process": False})).board
    assert isinstance(inline, VirtualBoard)
    assert inline.period == 1e-3 and inline.paced and inline.arm == FLEXGAGE
    assert bridge.conv == Conversions()
    assert bridge.supervisor.limits == Limits() and not bridge.supervisor.armed
    assert bridge.observer.n == 1 + FLEXGAGE.modes


@pytest.mark.parametrize("name", ["virtual_encoder_sign", "virtual_motor_sign", "encoder_sign"])
def test_make_bridge_refuses_a_wiring_sign_of_zero(name):
    with pytest.raises(ParameterError, match=name):
        make_bridge(validate(CORE_PARAMS, {name: 0}))


def run_closed_loop() -> dict[str, np.ndarray | list]:
    """8 s of the robust ADRC through the bridge on an unpaced virtual rig: frames, true states, reference,
    torque commands."""
    board = VirtualBoard(paced=False, seed=0)
    bridge = bridge_on(board)
    eso = ESO(omega0=100.0, b0=434.74, h=H)
    law = make_law("robust_adrc", b_min=350, b_max=540, lam=20, Ks=1, phi=0.05, kf=0.0, torque_limit=0.7)
    trajectory = make_trajectory(t0=1.0)  # quintic 0 -> pi/4 in 5 s
    bridge.start()
    frames, truth, ref, commands = [], [], [], []
    for k in range(8001):
        now = k * H
        frame = bridge.step(now)
        est = eso.update(frame.q[0], frame.tau)
        r = trajectory.sample(now)
        commands.append(law.compute(r, est).tau)
        bridge.command(commands[-1], now)
        if k == 0:
            bridge.arm(now, 1)  # a command is fresh now
        frames.append(frame)
        truth.append(board.state)
        ref.append(r.position)
    bridge.close()
    return {
        "frames": frames,
        "truth": np.array(truth),
        "ref": np.array(ref),
        "commands": commands,
        "t": np.arange(8001) * H,
    }


@pytest.fixture(scope="module")
def closed_loop() -> dict[str, np.ndarray | list]:
    return run_closed_loop()


def test_closed_loop_through_the_bridge_tracks_the_quintic_move(closed_loop):
    # Measured: final error 1.2 mrad, largest 1.7 mrad, RMS 0.9 mrad. The encoder truncates towards minus
    # infinity, so with the measured angle on the reference the true hub sits up to one count (1.5 mrad)
    # above it: the bounds are two counts for the final and largest errors, one count RMS.
    t, ref = closed_loop["t"], closed_loop["ref"]
    error = closed_loop["truth"][:, 0] - ref
    assert ref[-1] == pytest.approx(math.pi / 4)
    assert abs(error[-1]) < 2 * COUNT
    assert np.max(np.abs(error)) < 2 * COUNT
    assert float(np.sqrt(np.mean(error[t >= 1.0] ** 2))) < COUNT
    frames = closed_loop["frames"]
    assert all(f.armed and not f.fault and not f.saturated for f in frames[1:])
    assert frames[-1].missed_samples == 0


def test_closed_loop_through_the_bridge_keeps_the_tip_vibration_small(closed_loop):
    # True tip deflection w(L) = sum q_f (tip-normalised modes); measured at most 0.47 mm, against the
    # 60 mm tip_limit.
    tip = closed_loop["truth"][:, 1:3].sum(axis=1)
    assert np.max(np.abs(tip)) < 1e-3


def test_frame_torque_is_the_motor_torque_of_the_held_voltage_at_the_estimated_speed(closed_loop):
    # tau_k = C1 V_(k-1) - C2 dtheta_hat_k: the voltage held over the period that ended at sample k
    frames = closed_loop["frames"]
    assert frames[0].tau == 0.0
    driven = 0
    for before, f in zip(frames, frames[1:], strict=False):
        expected = C1_SRV02 * before.voltage_applied - C2_SRV02 * f.dq[0]
        assert f.tau == pytest.approx(expected, rel=1e-12, abs=1e-15)
        driven += before.voltage_applied != 0.0
    assert driven > 7000


class RecordingObserver(ModalObserver):
    def __init__(self) -> None:
        super().__init__(MODEL, CONV, h=H)
        self.inputs: list[tuple[float, float, float]] = []

    def update(self, theta, d_g, volts, *more):
        self.inputs.append((theta, d_g, volts))
        return super().update(theta, d_g, volts, *more)


def test_bridge_feeds_the_observer_the_sample_and_the_voltage_held_over_the_period_that_ended():
    board = VirtualBoard(paced=False, gauge_offset=0.1)
    obs = RecordingObserver()
    bridge = Bridge(board, Conversions(gauge_offset=0.1), obs, Supervisor(Limits()))
    bridge.start()
    frames = []
    for k in range(300):
        frames.append(bridge.step(k * H))
        bridge.command(0.2 * math.sin(20 * k * H), k * H)
        if k == 0:
            bridge.arm(0.0, 1)
    assert obs.inputs[0][2] == 0.0  # the 0 V written at start
    for (theta, d_g, volts), before, f in zip(obs.inputs[1:], frames, frames[1:], strict=False):
        assert (theta, d_g) == (f.theta, f.tip)
        assert theta == CONV.hub_angle(f.sample.encoder_counts)
        assert d_g == pytest.approx((f.sample.gauge_volts - 0.1) * CONV.gauge_m_per_volt, abs=1e-15)
        assert volts == before.voltage_applied
    assert len({v for _, _, v in obs.inputs}) > 100  # the voltage did vary
    bridge.close()


def test_bridge_outputs_the_back_emf_compensated_voltage_of_the_latest_command(closed_loop):
    # V = (tau + C2 dtheta_hat) / C1 from the command of the previous sample, then through the DAC
    frames, commands = closed_loop["frames"], closed_loop["commands"]
    for tau, f in zip(commands, frames[1:], strict=False):
        assert f.voltage_command == pytest.approx((tau + C2_SRV02 * f.dq[0]) / C1_SRV02, rel=1e-12, abs=1e-15)
        assert abs(f.voltage_applied - f.voltage_command) <= 10.0 / 2**16 + 1e-12


def test_bridge_writes_zero_volts_within_timeout_plus_two_samples_when_commands_stop():
    timeout = 0.01
    board = VirtualBoard(paced=False, gauge_noise=0.0)
    bridge = bridge_on(board, Limits(command_timeout=timeout))
    bridge.start()
    last = 30
    for k in range(0, 80):
        now = k * H
        frame = bridge.step(now)
        if k <= last:
            bridge.command(0.05, now)
        if k == 0:
            bridge.arm(now, 1)
        if 0 < k <= last:
            assert board.volts != 0.0
        if k > 0:  # the last command arrived after sample min(k - 1, last)
            assert frame.command_age == pytest.approx((k - min(k - 1, last)) * H, abs=1e-12)
        # the last command came at last * H: 0 V is written at most timeout + 1 period later (on the motor
        # by the end of the next period, the timeout + 2 samples)
        if k >= last + round(timeout / H) + 1:
            assert board.volts == 0.0 and frame.voltage_applied == 0.0
            assert frame.watchdog_expired and not frame.armed
    bridge.close()


def starved_bridge(monkeypatch) -> tuple[float, Bridge, list[float]]:
    """A bridge on a paced virtual board (a fake clock), commanded between samples k and k + 1 (at
    (k + 0.5) H) and deciding 0.4 periods after each sample for 20 samples, then starved of the CPU: the
    board's clock runs 25 periods on. Returns the time now, the bridge and the DAC's voltage over each board
    period as the physics saw it."""
    import flexlink.hw.virtual as virtual

    class Clock:
        now = 50.0

        def __call__(self) -> float:
            return self.now

    clock = Clock()
    monkeypatch.setattr(virtual.time, "sleep", lambda seconds: setattr(clock, "now", clock.now + seconds))
    board = VirtualBoard(paced=True, clock=clock, gauge_noise=0.0)
    bridge = bridge_on(board, Limits(command_timeout=0.01))
    bridge.start()
    volts: list[float] = []
    advance = board._plant.advance

    def logged(tau: float) -> None:
        volts.append(board.volts)
        advance(tau)

    monkeypatch.setattr(board._plant, "advance", logged)
    for k in range(20):
        bridge.command(0.05, k * H + 0.5 * H)
        if k == 0:
            bridge.arm(0.5 * H, 1)
        bridge.step(k * H + 1.4 * H)  # sample k + 1 (the read sleeps to it), decided 0.4 periods after
    clock.now += 25 * H
    return clock.now - 50.0, bridge, volts


def test_a_starved_bridge_still_leaves_the_motor_at_zero_volts_on_time_by_the_boards_hold(monkeypatch):
    # the bridge's thread gets no CPU for 25 periods after the last command (a busy machine): the hold
    # written with the last voltage puts 0 V at the sample a punctual bridge would have, timeout + at most
    # 1 period after the command; the status says so
    now, bridge, volts = starved_bridge(monkeypatch)
    frame = bridge.step(now)
    assert frame.sample.missed == 24 and frame.sample.command_expired
    assert not frame.armed and frame.watchdog_expired and frame.voltage_applied == 0.0
    # the last command came at 19.5 H and is stale 10 ms later: the periods from sample 30 on are at 0 V
    # (where a punctual bridge's decision at 30.4 H would have put it), those before driven
    assert all(v != 0.0 for v in volts[1:30]) and all(v == 0.0 for v in volts[30:])
    # the age at 0 V: the age at the write (0.9 periods) plus the hold (10), the true 10.5 periods bounded
    assert frame.command_age == pytest.approx(10.9 * H, abs=1e-12)
    assert 0.01 < frame.command_age <= 0.01 + H
    assert bridge.board_cuts == 1
    bridge.close()


def test_a_bridge_starved_while_commands_flow_gets_0_v_from_the_board_and_drives_again_armed(monkeypatch):
    # the controller goes on commanding while the bridge's thread gets no CPU: the board ends the hold (no
    # voltage from a command older than the timeout), and the bridge, back with a fresh command, drives
    # again without a disarm (the controller is alive: the lateness was the bridge's)
    now, bridge, volts = starved_bridge(monkeypatch)
    bridge.command(0.05, now - 0.5 * H)  # the controller answered a moment ago
    frame = bridge.step(now)
    assert frame.sample.command_expired and bridge.board_cuts == 1 and all(v == 0.0 for v in volts[30:])
    assert frame.armed and not frame.watchdog_expired and frame.voltage_applied != 0.0
    assert frame.command_age == pytest.approx(0.5 * H, abs=1e-12)
    bridge.close()


def test_board_watchdog_expiry_reported_by_the_board_latches_a_fault():
    board = FakeBoard(watchdog_at=5)
    bridge = bridge_on(board)
    bridge.start()
    for k in range(10):
        frame = bridge.step(k * H)
        bridge.command(0.05, k * H)
        if k == 0:
            bridge.arm(0.0, 1)
        if k == 3:
            assert frame.voltage_applied != 0.0
    assert "board watchdog" in frame.fault and frame.voltage_applied == 0.0 and not frame.armed


def test_missed_samples_are_accumulated_since_start():
    bridge = bridge_on(FakeBoard(missed=2))
    bridge.start()
    frames = [bridge.step(k * H) for k in range(4)]
    assert [f.missed_samples for f in frames] == [2, 4, 6, 8]


def test_command_gaps_are_the_intervals_between_commands():
    bridge = bridge_on(FakeBoard())
    for t in (0.0, 2e-3, 4e-3, 7e-3):
        bridge.command(0.0, t)
    assert bridge.commands == 4 and bridge.gaps.count == 3
    assert bridge.gaps.max == pytest.approx(3e-3)
    assert bridge.gaps.quantile(0.5) == pytest.approx(2e-3, rel=5e-3)


def driven_fake() -> tuple[FakeBoard, Bridge]:
    board = FakeBoard()
    bridge = bridge_on(board)
    bridge.start()
    bridge.command(0.1, 0.0)
    bridge.arm(0.0, 1)
    frame = bridge.step(H)
    assert frame.voltage_applied != 0.0 and board.log[-1] == ("write", frame.voltage_applied)
    return board, bridge


def test_close_writes_zero_volts_then_closes_the_board():
    board, bridge = driven_fake()
    bridge.close()
    assert board.log[-2:] == [("write", 0.0), ("close",)]
    assert not bridge.supervisor.armed


def test_close_closes_the_board_even_if_the_zero_volt_write_fails():
    board, bridge = driven_fake()
    board.fail_writes = True
    with pytest.raises(BoardError, match="write failed"):
        bridge.close()
    assert board.log[-2:] == [("write", 0.0), ("close",)]


def test_close_is_idempotent():
    board, bridge = driven_fake()
    bridge.close()
    calls = len(board.log)
    bridge.close()
    assert len(board.log) == calls


def test_after_close_the_virtual_board_is_closed():
    board = VirtualBoard(paced=False)
    bridge = bridge_on(board)
    bridge.start()
    bridge.command(0.1, 0.0)
    bridge.arm(0.0, 1)
    bridge.step(H)
    assert board.volts != 0.0
    bridge.close()
    assert board.volts == 0.0
    with pytest.raises(BoardError, match="closed"):
        board.read()
    with pytest.raises(BoardError, match="closed"):
        bridge.step(2 * H)


def test_a_virtual_rig_with_its_own_truth_simulates_that_arm_while_the_observer_keeps_the_model(tmp_path):
    # rehearsing a commissioning: the rig's link 20 % stiffer, a heavier payload, its own friction and
    # motor constant; the bridge's observer (and the controllers) keep the model the parameters give
    truth = tmp_path / "rig.yaml"
    truth.write_text("EI: 1.2\nMc: 0.05\nBeq: 0.006\nC1: 0.12\n")
    p = validate(CORE_PARAMS, {"virtual_process": False, "virtual_truth": str(truth)})
    bridge = make_bridge(p)
    board = bridge.board
    assert (board.arm.EI, board.arm.Mc) == (1.2, 0.05) and board.arm.L == FLEXGAGE.L
    assert board._motor == (0.12 * p["amp_gain"], p["C2"] + 0.006)
    model = make_bridge(validate(CORE_PARAMS, {"virtual_process": False})).observer  # no truth: the model's
    assert np.array_equal(bridge.observer.Ad, model.Ad) and np.array_equal(bridge.observer.L, model.L)
    remote = make_bridge(validate(CORE_PARAMS, {"virtual_truth": str(truth)})).board  # its own process too
    assert remote.config["arm"].EI == 1.2 and remote.config["Beq"] == 0.006


@pytest.mark.parametrize("text, says", [
    ("EI: 1.2\nlength: 1\n", "unknown length (known: I_M, L,"),
    ("EI: fast\n", "EI must be a finite number, got 'fast'"),
    ("modes: 1.5\n", "modes must be a finite number"),
    ("- EI\n", "must map parameter names to values"),
    ("EI: -1\n", "EI"),  # the arm's own rule, named with the file
])
def test_a_virtual_truth_that_cannot_be_used_is_refused_with_the_reason(tmp_path, text, says):
    truth = tmp_path / "rig.yaml"
    truth.write_text(text)
    with pytest.raises(ParameterError, match="virtual_truth") as err:
        make_bridge(validate(CORE_PARAMS, {"virtual_process": False, "virtual_truth": str(truth)}))
    assert says in str(err.value)
    with pytest.raises(ParameterError, match="cannot read"):
        make_bridge(validate(CORE_PARAMS, {"virtual_truth": str(tmp_path / "missing.yaml")}))

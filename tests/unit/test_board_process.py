"""The virtual board in a process of its own (flexlink.hw.board_process): the same samples as the board in
the caller's thread, the card's contract over the link, and the watchdog's 0 V when the bridge's process
dies. The board is emulated; nothing here is a hardware test."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import time
from dataclasses import asdict

import pytest

from flexlink.hw.board import BoardError
from flexlink.hw.board_process import CLOSED_AT_ZERO_LINE, RemoteBoard
from flexlink.hw.rig import FLEXGAGE
from flexlink.hw.virtual import VirtualBoard

CONFIG = dict(arm=FLEXGAGE, period=1e-3, gauge_noise=1e-3, watchdog=0.012, seed=7)


@pytest.fixture
def remote():
    board = RemoteBoard(CONFIG)
    board.start()
    yield board
    board.close()


def test_the_remote_board_gives_the_virtual_boards_samples_by_index(remote):
    # at 0 V the rig stays at rest: what a sample holds is the seeded gauge noise of its period, so the
    # samples of the two boards agree exactly where their indices do, whatever a late read skipped
    remote.write(0.0)
    seen = []
    while not seen or seen[-1].t < 300e-3:
        seen.append(remote.read())
    # the reference as far as the last read reached (a read late on a busy machine jumps to the newest)
    reference = VirtualBoard(**CONFIG, paced=False)
    reference.start()
    expected = [reference.read() for _ in range(round(seen[-1].t / 1e-3))]
    for s in seen:
        same = expected[round(s.t / 1e-3) - 1]
        assert (s.encoder_counts, s.gauge_volts) == (same.encoder_counts, same.gauge_volts)
    # a late reader gets the newest sample, the periods it skipped counted
    assert all(round((b.t - a.t) / 1e-3) == b.missed + 1 for a, b in zip(seen, seen[1:], strict=False))


def test_a_written_voltage_turns_the_hub_and_the_dac_quantises(remote):
    assert remote.write(2.0) == pytest.approx(2.0, abs=2 * 10.0 / 2**16)
    s = remote.read()
    while s.t < 0.3:
        remote.write(2.0)  # within the watchdog: every sample, as the bridge does
        s = remote.read()
    assert s.encoder_counts > 0 and not s.watchdog_expired


def test_a_non_finite_voltage_is_refused_and_nothing_reaches_the_board(remote):
    with pytest.raises(BoardError, match="non-finite"):
        remote.write(math.nan)
    assert remote.read().encoder_counts == 0


def test_the_watchdog_expires_when_writes_stop_and_the_sample_says_so(remote):
    remote.write(2.0)
    s = remote.read()
    while not s.watchdog_expired:
        assert s.t < 1.0, "no watchdog expiry within 1 s of board time"
        s = remote.read()
    assert 0.012 <= s.t <= 0.012 + 0.05  # board time: counted by the board, the reader may have been late


def test_a_hold_ends_at_its_sample_on_the_board_process_clock_however_late_the_reader(remote):
    # the reader writes with a hold of 5 periods and then reads nothing for 30 ms (a starved bridge): the
    # board process puts 0 V at the hold's sample itself, as an unpaced board given the same writes does
    first = remote.read()
    remote.write(2.0, hold=5)
    time.sleep(0.03)  # the starved bridge: no read, no write for 30 ms
    late = remote.read()
    assert late.command_expired and late.missed >= 5
    later = [remote.read() for _ in range(20)]
    assert not any(s.command_expired for s in later)  # reported once
    reference = VirtualBoard(**CONFIG, paced=False)
    reference.start()
    k0 = round(first.t / 1e-3)
    for _ in range(k0):
        reference.read()
    reference.write(2.0, hold=5)
    expected = [reference.read() for _ in range(round(later[-1].t / 1e-3) - k0)]
    for s in (late, *later):
        same = expected[round(s.t / 1e-3) - k0 - 1]
        assert (s.encoder_counts, s.gauge_volts) == (same.encoder_counts, same.gauge_volts)
    assert later[-1].encoder_counts > 0  # the hub moved under the held voltage


def test_a_refused_configuration_fails_start_with_the_reason(capfd):
    board = RemoteBoard({**CONFIG, "gauge_noise": -1.0})
    with pytest.raises(BoardError, match="not ready .exited with code 2"):
        board.start()
    assert "gauge_noise" in capfd.readouterr().err


BRIDGE_PROCESS = textwrap.dedent("""
    import json, os, signal, sys
    from flexlink.hw.board_process import RemoteBoard
    from flexlink.model.arm import ArmParameters
    config = json.loads(sys.argv[1])
    board = RemoteBoard({**config, "arm": ArmParameters(**config["arm"])})
    board.start()
    for _ in range(50):
        board.read()
        board.write(2.0)
    os.kill(os.getpid(), signal.SIGKILL)  # a bridge process that dies with the motor driven
""")


def test_a_killed_bridge_process_leaves_the_board_watchdog_to_put_zero_volts():
    config = {**CONFIG, "arm": asdict(FLEXGAGE)}
    done = subprocess.run([sys.executable, "-c", BRIDGE_PROCESS, __import__("json").dumps(config)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == -9
    # run() returns once the pipes close: the board process, which holds them, has ended too
    assert "the board watchdog put 0 V 12.0 ms after the last write" in done.stderr, done.stderr


def test_a_clean_close_puts_zero_volts_and_ends_the_board_process(capfd):
    board = RemoteBoard(CONFIG)
    board.start()
    board.write(2.0)
    board.read()
    board.close()
    assert board._proc is not None and board._proc.returncode == 0
    assert CLOSED_AT_ZERO_LINE in capfd.readouterr().err
    with pytest.raises(BoardError, match="closed"):
        board.read()
    board.close()  # idempotent


def test_a_late_board_process_is_not_the_bridges_fault(remote):
    # the board process stopped 50 ms (an emulator starved, which a card never is): it runs the periods
    # at once with the output held and offers one sample; the bridge answering every sample it is offered
    # never lets the watchdog expire
    import os
    import signal
    import time

    samples = []
    for k in range(120):
        if k == 40:
            os.kill(remote._proc.pid, signal.SIGSTOP)
            time.sleep(0.05)
            os.kill(remote._proc.pid, signal.SIGCONT)
        samples.append(remote.read())
        remote.write(1.0)
    assert max(s.missed for s in samples) >= 50 - 1  # the stop is seen as periods skipped
    assert not any(s.watchdog_expired for s in samples)

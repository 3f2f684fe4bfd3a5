"""QuanserBoard (the ``quanser`` backend) without Quanser's HIL SDK, which is proprietary and absent here.

Apart from the missing-SDK test, every test injects a small fake ``quanser.hardware`` into ``sys.modules``.
The fake emulates only the board side of the HIL API as its documentation describes it (calls recorded in
order, a one-sample task buffer that overwrites on overflow and counts the overwritten samples, a watchdog
flag, HILError codes). These tests check the backend's call order, bookkeeping and error handling against
that emulation; they are not hardware tests and say nothing about a real Q8 card.
"""

from __future__ import annotations

import sys
import types
from typing import Any

import numpy as np
import pytest

from flexlink.errors import ParameterError
from flexlink.hw.board import DAC_RANGE, BoardError
from flexlink.hw.quanser import QuanserBoard

OVERWRITE_ON_OVERFLOW = 1  # BufferOverflowMode.OVERWRITE_ON_OVERFLOW


class FakeHILError(Exception):
    """Like quanser.hardware.HILError: a negative Quanser error code and a message looked up from it."""

    def __init__(self, error_code: int) -> None:
        super().__init__(error_code)
        self.error_code = error_code

    def get_error_message(self, locale: Any = None, buffer_size: int = -1) -> str:
        return f"fake message for {self.error_code}"


class FakeRig:
    """State shared by the fake module and the test: the call log, injected failures and the task buffer."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple[Any, ...]]] = []
        self.fail: dict[str, list[int]] = {}  # operation -> error codes raised by its next calls
        self.pending: tuple[float, int] | None = None  # the unread sample in the one-sample buffer
        self.overflows = 0
        self.overflow_mode = 0
        self.expired = False

    def clock(self, counts: int, volts: float) -> None:
        """The card takes a sample; an unread one is overwritten and counted, as in overwrite mode."""
        if self.pending is not None:
            assert self.overflow_mode == OVERWRITE_ON_OVERFLOW, "the fake's buffer only holds one sample"
            self.overflows += 1
        self.pending = (volts, counts)

    def names(self) -> list[str]:
        return [name for name, _ in self.calls]

    def outputs(self) -> list[float]:
        return [float(args[2][0]) for name, args in self.calls if name == "write_analog"]


# hil.h: "When the watchdog timer expires, it prevents further access to the hardware ... the
# hil_watchdog_clear function must be called": what an expired card still answers
WHILE_EXPIRED = {"watchdog_is_expired", "watchdog_clear", "watchdog_reload", "watchdog_stop", "task_stop",
                 "task_delete", "close"}
EXPIRED_ACCESS = -431  # the fake's error for any other access to an expired card


def channels_ok(channels: Any, num_channels: int) -> None:
    """The wrapper hands channel arrays to C as t_uint32[] with their length passed separately."""
    assert isinstance(channels, np.ndarray) and channels.dtype == np.uint32, channels
    assert num_channels == len(channels), (num_channels, channels)


def fake_module(rig: FakeRig) -> types.ModuleType:
    class FakeHIL:
        def _call(self, name: str, *args: Any) -> None:
            # Arrays are copied: the backend reuses its buffers.
            rig.calls.append((name, tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)))
            codes = rig.fail.get(name)
            if codes:
                raise FakeHILError(codes.pop(0))
            if rig.expired and name not in WHILE_EXPIRED:
                raise FakeHILError(EXPIRED_ACCESS)

        def open(self, card_type: str, card_identifier: str) -> None:
            self._call("open", card_type, card_identifier)

        def close(self) -> None:
            self._call("close")

        def write_analog(self, channels: np.ndarray, num_channels: int, buffer: np.ndarray) -> None:
            channels_ok(channels, num_channels)
            assert buffer.dtype == np.float64 and len(buffer) == num_channels
            self._call("write_analog", channels, num_channels, buffer)

        def set_analog_input_ranges(self, channels: np.ndarray, num_channels: int, minima: np.ndarray,
                                    maxima: np.ndarray) -> None:
            channels_ok(channels, num_channels)
            assert minima.dtype == maxima.dtype == np.float64 and (minima < maxima).all()  # t_double[]
            self._call("set_analog_input_ranges", channels, num_channels, minima, maxima)

        def set_analog_output_ranges(self, channels: np.ndarray, num_channels: int, minima: np.ndarray,
                                     maxima: np.ndarray) -> None:
            channels_ok(channels, num_channels)
            assert minima.dtype == maxima.dtype == np.float64 and (minima < maxima).all()
            self._call("set_analog_output_ranges", channels, num_channels, minima, maxima)

        def set_encoder_quadrature_mode(self, channels: np.ndarray, num_channels: int,
                                        modes: np.ndarray) -> None:
            channels_ok(channels, num_channels)
            assert modes.dtype == np.int32 and len(modes) == num_channels  # t_encoder_quadrature_mode[]
            self._call("set_encoder_quadrature_mode", channels, num_channels, modes)

        def watchdog_set_digital_expiration_state(self, channels: np.ndarray, num_channels: int,
                                                  states: np.ndarray) -> None:
            channels_ok(channels, num_channels)
            assert states.dtype == np.int32 and len(states) == num_channels  # t_digital_state[]
            self._call("watchdog_set_digital_expiration_state", channels, num_channels, states)

        def set_encoder_counts(self, channels: np.ndarray, num_channels: int, buffer: np.ndarray) -> None:
            channels_ok(channels, num_channels)
            self._call("set_encoder_counts", channels, num_channels, buffer)

        def watchdog_set_analog_expiration_state(
            self, channels: np.ndarray, num_channels: int, voltages: np.ndarray
        ) -> None:
            self._call("watchdog_set_analog_expiration_state", channels, num_channels, voltages)

        def watchdog_start(self, timeout: float) -> None:
            # hil.h: "only be called after the expiration states have been configured" (both, on a Q8)
            names = rig.names()
            assert "watchdog_set_analog_expiration_state" in names
            assert "watchdog_set_digital_expiration_state" in names
            self._call("watchdog_start", timeout)

        def watchdog_reload(self) -> bool:
            self._call("watchdog_reload")
            return not rig.expired

        def watchdog_is_expired(self) -> bool:
            self._call("watchdog_is_expired")
            return rig.expired

        def watchdog_clear(self) -> None:
            self._call("watchdog_clear")
            rig.expired = False

        def watchdog_stop(self) -> None:
            self._call("watchdog_stop")

        def task_create_reader(self, samples_in_buffer: int, analog: Any, num_analog: int, encoder: Any,
                               num_encoder: int, digital: Any, num_digital: int, other: Any,
                               num_other: int) -> str:
            # hil_task_create_reader's order: buffer size, then (channels, count) for analog, encoder,
            # digital and other inputs
            assert isinstance(samples_in_buffer, int) and samples_in_buffer >= 1
            for channels, count in ((analog, num_analog), (encoder, num_encoder), (digital, num_digital),
                                    (other, num_other)):
                if channels is None:
                    assert count == 0
                else:
                    channels_ok(channels, count)
            self._call("task_create_reader", samples_in_buffer, analog, num_analog, encoder, num_encoder,
                       digital, num_digital, other, num_other)
            return "task"

        def task_set_buffer_overflow_mode(self, task: str, mode: int) -> None:
            self._call("task_set_buffer_overflow_mode", task, mode)
            rig.overflow_mode = mode

        def task_start(self, task: str, clock: int, frequency: float, num_samples: int) -> None:
            self._call("task_start", task, clock, frequency, num_samples)

        def task_read(
            self, task: str, num_samples: int, analog: np.ndarray, encoder: np.ndarray, *_: Any
        ) -> int:
            self._call("task_read", task, num_samples)
            assert num_samples == 1 and rig.pending is not None, "the real task_read would block here"
            analog[0], encoder[0] = rig.pending
            rig.pending = None
            return 1

        def task_get_buffer_overflows(self, task: str) -> int:
            self._call("task_get_buffer_overflows", task)
            return rig.overflows

        def task_stop(self, task: str) -> None:
            self._call("task_stop", task)

        def task_delete(self, task: str) -> None:
            self._call("task_delete", task)

    module = types.ModuleType("quanser.hardware")
    module.HIL = FakeHIL  # type: ignore[attr-defined]
    module.HILError = FakeHILError  # type: ignore[attr-defined]
    module.Clock = types.SimpleNamespace(HARDWARE_CLOCK_0=0)  # type: ignore[attr-defined]
    return module


@pytest.fixture
def rig(monkeypatch: pytest.MonkeyPatch) -> FakeRig:
    rig = FakeRig()
    package = types.ModuleType("quanser")
    package.hardware = fake_module(rig)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "quanser", package)
    monkeypatch.setitem(sys.modules, "quanser.hardware", package.hardware)  # type: ignore[attr-defined]
    return rig


def started(**kwargs: Any) -> QuanserBoard:
    board = QuanserBoard(**kwargs)
    board.start()
    return board


def test_start_without_the_hil_sdk_names_it_and_the_virtual_board(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    monkeypatch.setitem(sys.modules, "quanser.hardware", None)
    with pytest.raises(BoardError) as info:
        QuanserBoard().start()
    assert "quanser.hardware" in str(info.value) and "board:=virtual" in str(info.value)


def test_start_with_an_sdk_that_cannot_load_its_library_says_so(monkeypatch: pytest.MonkeyPatch):
    class BrokenSDK:  # quanser.hardware imports, but cffi cannot dlopen libhil
        @staticmethod
        def find_spec(name: str, *_: Any) -> None:
            if name.split(".")[0] == "quanser":
                raise OSError("cannot load library 'hil'")

    monkeypatch.delitem(sys.modules, "quanser", raising=False)
    monkeypatch.delitem(sys.modules, "quanser.hardware", raising=False)
    monkeypatch.setattr(sys, "meta_path", [BrokenSDK, *sys.meta_path])
    with pytest.raises(BoardError, match="cannot load library 'hil'.*board:=virtual"):
        QuanserBoard().start()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"card_type": ""}, "card_type"),
        ({"period": 0.0}, "period"),
        ({"period": -1e-3}, "period"),
        ({"encoder_channel": -1}, "encoder_channel"),
        ({"gauge_channel": -1}, "gauge_channel"),
        ({"motor_channel": -2}, "motor_channel"),
        ({"watchdog": 1e-3}, "watchdog"),
        ({"period": 0.01, "watchdog": 0.005}, "watchdog"),
    ],
)
def test_constructor_rejects_bad_arguments_naming_them(kwargs: dict[str, Any], name: str):
    with pytest.raises(ParameterError, match=name):
        QuanserBoard(**kwargs)


def test_start_zeroes_and_sets_the_expiry_state_before_arming_the_watchdog_and_the_clock(rig: FakeRig):
    started(card_id="1", period=2e-3, encoder_channel=1, gauge_channel=2, motor_channel=3, watchdog=0.05)
    names = rig.names()
    assert names[:3] == ["open", "set_analog_output_ranges", "write_analog"]  # the range, then 0 V
    assert rig.calls[0][1] == ("q8_usb", "1")
    channels, count, volts = rig.calls[2][1]
    assert channels.dtype == np.uint32 and list(channels) == [3] and count == 1
    assert volts.dtype == np.float64 and list(volts) == [0.0]
    expiry = names.index("watchdog_set_analog_expiration_state")
    assert 2 < expiry < names.index("watchdog_start") < names.index("task_start")
    channels, _, voltages = rig.calls[expiry][1]
    assert list(channels) == [3] and list(voltages) == [0.0]
    # a Q8's digital outputs go tristate with the analog ones (hil.h), every line of the Q8-USB
    digital = names.index("watchdog_set_digital_expiration_state")
    assert digital < names.index("watchdog_start")
    channels, count, states = rig.calls[digital][1]
    assert list(channels) == list(range(8)) and count == 8 and list(states) == [2] * 8  # TRISTATE
    # set, not left at the card's defaults: 4X quadrature, +-10 V in and out
    channels, _, modes = rig.calls[names.index("set_encoder_quadrature_mode")][1]
    assert list(channels) == [1] and list(modes) == [4]  # ENCODER_QUADRATURE_4X
    for name, channel in (("set_analog_input_ranges", 2), ("set_analog_output_ranges", 3)):
        channels, _, low, high = rig.calls[names.index(name)][1]
        assert list(channels) == [channel] and list(low) == [-10.0] and list(high) == [10.0]
    assert names.index("set_encoder_quadrature_mode") < names.index("task_start")
    channels, _, counts = rig.calls[names.index("set_encoder_counts")][1]
    assert list(channels) == [1] and counts.dtype == np.int32 and list(counts) == [0]
    reader = rig.calls[names.index("task_create_reader")][1]
    assert reader[0] == 1 and list(reader[1]) == [2] and list(reader[3]) == [1]
    assert reader[2] == reader[4] == 1 and reader[5:] == (None, 0, None, 0)
    assert names.index("task_set_buffer_overflow_mode") < names.index("task_start")
    assert rig.overflow_mode == OVERWRITE_ON_OVERFLOW
    assert rig.calls[names.index("watchdog_start")][1] == (0.05,)
    _, clock, frequency, samples = rig.calls[names.index("task_start")][1]
    assert clock == 0 and frequency == pytest.approx(500.0) and samples == 0x7FFFFFFF


def test_read_returns_the_counts_and_volts_of_each_sample_at_board_time(rig: FakeRig):
    board = started(period=2e-3)
    rig.clock(counts=-123, volts=0.25)
    first = board.read()
    assert (first.encoder_counts, first.gauge_volts, first.t, first.missed) == (-123, 0.25, 0.0, 0)
    assert not first.watchdog_expired
    assert isinstance(first.encoder_counts, int) and isinstance(first.gauge_volts, float)
    rig.clock(counts=40, volts=-1.5)
    second = board.read()
    assert (second.encoder_counts, second.gauge_volts, second.missed) == (40, -1.5, 0)
    assert second.t == pytest.approx(2e-3)


def test_a_reader_three_samples_late_gets_the_newest_and_two_missed(rig: FakeRig):
    board = started(period=1e-3)
    rig.clock(counts=0, volts=0.0)
    board.read()
    for counts in (1, 2, 3):
        rig.clock(counts=counts, volts=0.1 * counts)
    late = board.read()
    assert (late.encoder_counts, late.gauge_volts, late.missed) == (3, pytest.approx(0.3), 2)
    assert late.t == pytest.approx(3e-3)
    rig.clock(counts=4, volts=0.4)
    on_time = board.read()
    assert (on_time.encoder_counts, on_time.missed) == (4, 0) and on_time.t == pytest.approx(4e-3)


def test_an_expired_watchdog_is_reported_once_and_cleared(rig: FakeRig):
    board = started()
    rig.expired = True
    rig.clock(counts=0, volts=0.0)
    assert board.read().watchdog_expired
    assert "watchdog_clear" in rig.names()
    rig.clock(counts=0, volts=0.0)
    assert not board.read().watchdog_expired


def test_write_clips_to_the_dac_range_and_reloads_the_watchdog(rig: FakeRig):
    board = started()
    step = 2 * DAC_RANGE / 2**16
    assert board.write(25.0) == pytest.approx(DAC_RANGE - step)
    assert rig.outputs()[-1] == pytest.approx(DAC_RANGE - step)
    assert rig.names()[-2:] == ["watchdog_reload", "write_analog"]
    assert board.write(-25.0) == pytest.approx(-DAC_RANGE)
    assert rig.outputs()[-1] == pytest.approx(-DAC_RANGE)
    assert board.write(1.0) == rig.outputs()[-1] == pytest.approx(round(1.0 / step) * step)


def test_a_write_after_the_watchdog_expired_keeps_0_v_until_a_read_reported_it(rig: FakeRig):
    board = started()
    board.write(2.0)
    rig.expired = True
    assert board.write(5.0) == 0.0
    assert rig.outputs()[-1] == pytest.approx(2.0, abs=1e-3)  # nothing written: the card holds its 0 V
    rig.clock(counts=0, volts=0.0)
    before = len(rig.calls)
    assert board.read().watchdog_expired
    read = rig.names()[before:]  # cleared before the task is read: an expired card refuses access
    assert read.index("watchdog_clear") < read.index("task_read")
    assert board.write(5.0) == rig.outputs()[-1] == pytest.approx(5.0, abs=1e-3)
    rig.clock(counts=0, volts=0.0)
    assert not board.read().watchdog_expired


def test_close_zeroes_and_closes_the_card_even_when_stopping_the_task_fails(rig: FakeRig):
    board = started()
    board.write(3.0)
    rig.fail["task_stop"] = [-88]
    before = len(rig.calls)
    with pytest.raises(BoardError) as info:
        board.close()
    assert "stop the sample task" in str(info.value) and "-88" in str(info.value)
    tail = rig.names()[before:]
    assert tail == ["write_analog", "task_stop", "task_delete", "watchdog_stop", "watchdog_clear", "close"]
    assert rig.outputs()[-1] == 0.0
    board.close()  # already closed: nothing left to do, nothing raised
    assert rig.names()[-1] == "close" and rig.names().count("close") == 1


def test_close_twice_or_before_start_is_harmless(rig: FakeRig):
    QuanserBoard().close()
    board = started()
    board.close()
    calls = len(rig.calls)
    board.close()
    assert len(rig.calls) == calls and rig.names()[-1] == "close"


def test_close_retries_the_zero_volt_write_once_the_watchdog_is_cleared(rig: FakeRig):
    board = started()
    rig.fail["write_analog"] = [-431]  # an expired watchdog locks the analog outputs
    board.close()
    tail = rig.names()[rig.names().index("task_start") + 1 :]
    assert tail == [
        "write_analog",
        "task_stop",
        "task_delete",
        "watchdog_stop",
        "watchdog_clear",
        "write_analog",
        "close",
    ]
    assert rig.outputs()[-1] == 0.0


def test_an_open_error_becomes_a_board_error_with_the_code_card_and_hint(rig: FakeRig):
    rig.fail["open"] = [-108]
    with pytest.raises(BoardError) as info:
        QuanserBoard(card_id="7").start()
    message = str(info.value)
    assert "-108" in message and "'7'" in message and "'q8_usb'" in message
    assert "fake message for -108" in message and "card not found" in message
    assert rig.names() == ["open"]


def test_a_card_in_use_gets_the_in_use_hint(rig: FakeRig):
    rig.fail["open"] = [-109]
    with pytest.raises(BoardError, match="in use by another process"):
        QuanserBoard().start()


@pytest.mark.parametrize("failing", ["task_create_reader", "task_start"])
def test_a_failure_in_the_middle_of_start_leaves_the_card_closed(rig: FakeRig, failing: str):
    rig.fail[failing] = [-6]
    board = QuanserBoard()
    with pytest.raises(BoardError) as info:
        board.start()
    assert "-6" in str(info.value) and "not supported" in str(info.value)
    names = rig.names()
    assert names[-1] == "close" and rig.outputs()[-1] == 0.0
    assert ("task_delete" in names) == (failing == "task_start")
    assert ("watchdog_stop" in names) == (failing == "task_start")
    board.start()  # nothing was left open: the board starts again
    assert rig.names()[-1] == "task_start"


def test_a_failed_start_reports_a_failed_undo_too(rig: FakeRig):
    rig.fail["task_start"] = [-6]
    rig.fail["close"] = [-112]
    with pytest.raises(BoardError, match="undoing start also failed: close the card failed: HIL error -112"):
        QuanserBoard().start()


def test_read_and_write_before_start_are_refused(rig: FakeRig):
    board = QuanserBoard()
    with pytest.raises(BoardError, match="before start"):
        board.read()
    with pytest.raises(BoardError, match="before start"):
        board.write(1.0)
    assert rig.calls == []


def test_a_hold_that_ran_out_while_the_reader_was_away_sets_0_v_before_the_sample_is_returned(rig: FakeRig):
    # the card cannot time a hold (its watchdog has one timeout): the next read applies it
    board = started(period=1e-3)
    rig.clock(counts=0, volts=0.0)
    board.read()  # sample 0
    board.write(2.0, hold=3)  # 0 V due from sample 3 (a write answering it would renew)
    for counts in (1, 2, 3):
        rig.clock(counts=counts, volts=0.0)
        assert not board.read().command_expired and rig.outputs()[-1] == pytest.approx(2.0, abs=1e-3)
    for counts in (4, 5, 6):  # the reader late: samples 4 to 6 clocked before it reads
        rig.clock(counts=counts, volts=0.0)
    before = len(rig.calls)
    late = board.read()
    assert late.command_expired and late.missed == 2 and rig.outputs()[-1] == 0.0
    assert rig.names()[before:].index("write_analog") > rig.names()[before:].index("task_read")
    rig.clock(counts=7, volts=0.0)
    assert not board.read().command_expired  # reported once
    board.write(1.0)  # no hold: the output stands
    for counts in range(8, 30):
        rig.clock(counts=counts, volts=0.0)
        assert not board.read().command_expired
    assert rig.outputs()[-1] == pytest.approx(1.0, abs=1e-3)

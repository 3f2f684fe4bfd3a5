"""The ``quanser`` backend: a Q8-series card (Q8-USB by default) driven through Quanser's HIL Python API.

API facts (names, argument order, return values, dtypes) follow the docstrings of ``quanser/hardware/hil.py``
of the Quanser SDK Python API and Quanser's ``quanser_sdk_examples`` (``hil_task_read_continuously_example``,
``position_control_example``); error codes are those of the SDK's ``quanser_errors.h``. The library is
proprietary and absent from CI, so this module imports it only in :meth:`QuanserBoard.start`; the unit
tests drive it through a fake ``quanser.hardware`` and it has not been run against a card.

Sampling: a hardware-timed reader task with a one-sample buffer in overwrite-on-overflow mode. The HIL API
has no "samples available" query, so instead of draining a backlog the card keeps only the newest sample and
counts the ones it overwrote (``task_get_buffer_overflows``); that count is the contract's ``missed``.

Watchdog: armed in :meth:`~QuanserBoard.start` (0 V on expiry), reloaded by every :meth:`~QuanserBoard.write`.
Once it has expired the card holds 0 V and refuses output until ``watchdog_clear``: ``write()`` then leaves
the output alone and returns 0.0, and the next :meth:`~QuanserBoard.read` reports ``watchdog_expired`` and
clears the card. Output resumes only with the bridge's next ``write()`` after that read, so resuming is the
bridge's decision (its supervisor sees the flag first), never the card's.

Hold (a write's command expiry, flexlink.hw.board): a Q8's watchdog has one timeout, fixed by
hil_watchdog_start, so the card cannot time an expiry per write. This backend applies the hold when it
reads next: a sample past the hold's end sets 0 V before it is returned and says ``command_expired``.
That is the bridge's own command timeout, in the bridge's thread: on a rig PC give the bridge's loop a core
of its own (flexlink_hw README), and the watchdog (``board_watchdog``) bounds what a hung bridge can hold.

Checked call by call against Quanser's HIL C header (hil.h, whose comments the Python wrapper's docstrings
repeat; issue 10):
- hil_watchdog_set_analog_expiration_state: "The Q8-series cards may be configured to reset the analog
  outputs to 0V. In this case, the digital outputs must also be configured to go tristate", and
  hil_watchdog_start "should only be called after the expiration states have been configured": both are set,
  every digital channel of the card (``digital_channels``, the Q8-USB's eight by default) to tristate, before
  the watchdog starts.
- hil_watchdog_clear: "When the watchdog timer expires, it prevents further access to the hardware ... In
  order to clear this 'protected' state and allow access to the hardware again, the hil_watchdog_clear
  function must be called": :meth:`read` asks ``watchdog_is_expired`` and clears *before* ``task_read``.
- The encoder's quadrature mode (4X: ENCODER_QUADRATURE_4X = 4, the SRV02's 4096 counts per revolution from
  its 1024-line encoder) and the analog input and output ranges (+-10 V, the Q8-USB's and the amplifier's)
  are set explicitly, as QUARC's HIL Initialize block does, rather than left at the card's power-on defaults.
- One overflow of the one-sample buffer in overwrite mode is one sample the card overwrote unread
  (hil_task_set_buffer_overflow_mode, OVERWRITE_ON_OVERFLOW): the count of lost samples, not a fault.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from flexlink.errors import ParameterError
from flexlink.hw.board import BoardError, BoardSample, quantise

# HIL.INFINITE (0x7fffffff) in current wrappers; older ones lack the name.
_INFINITE_SAMPLES = 0x7FFFFFFF
# BufferOverflowMode.OVERWRITE_ON_OVERFLOW (t_buffer_overflow_mode in hil.h); not exported by every release.
_OVERWRITE_ON_OVERFLOW = 1
# One sample in the task buffer: with overwriting, a late reader gets the newest sample, never a stale one.
_SAMPLES_IN_BUFFER = 1
_QUADRATURE_4X = 4  # ENCODER_QUADRATURE_4X (t_encoder_quadrature_mode, hil.h)
_TRISTATE = 2  # DIGITAL_STATE_TRISTATE (t_digital_state, hil.h)
_RANGE_V = 10.0  # +-10 V: the gauge input and the motor output (Q8-USB and the SRV02's amplifier input)
_Q8_USB_DIGITAL = tuple(range(8))  # the Q8-USB's digital I/O lines

# quanser_errors.h codes (HILError.error_code is their negative) grouped by what the user should check.
_HINTS: tuple[tuple[frozenset[int], str], ...] = (
    # library not found, unable to open driver, board not found, unrecognised board type, bad identifier
    (
        frozenset({15, 107, 108, 179, 401}),
        "card not found: check that it is connected and powered, that card_type and card_id name it "
        "(e.g. 'q8_usb' and '0') and that its Quanser driver is installed",
    ),
    # board in use, unable to lock device, analog resource in use, hardware clock in use
    (
        frozenset({109, 110, 117, 145}),
        "the card is in use by another process (a QUARC model, another bridge, Quanser's tools): stop it",
    ),
    # not supported, function not supported
    (
        frozenset({6, 94}),
        "not supported by this card or operating system (Quanser's Linux SDK does not list the Q8-USB; "
        "use the Quanser SDK / QUARC on Windows, or board:=virtual to run without hardware)",
    ),
)

_NOT_INSTALLED = (
    "the Quanser HIL SDK (Python package quanser.hardware) is not installed or cannot load its library "
    "({reason}); install Quanser's Python API from the Quanser SDK (or QUARC) for your OS, or run without "
    "hardware with board:=virtual"
)


class QuanserBoard:
    """A Q8-series card as a :class:`flexlink.hw.board.Board`: one encoder, one analog input (the strain
    gauge), one analog output (the motor amplifier), hardware clock 0 and the card watchdog."""

    def __init__(
        self,
        card_type: str = "q8_usb",
        card_id: str = "0",
        period: float = 1e-3,
        encoder_channel: int = 0,
        gauge_channel: int = 0,
        motor_channel: int = 0,
        watchdog: float = 0.1,
        digital_channels: tuple[int, ...] = _Q8_USB_DIGITAL,
    ) -> None:
        if not card_type:
            raise ParameterError("card_type must name a HIL card type (e.g. 'q8_usb'), got an empty string")
        if not period > 0.0:
            raise ParameterError(f"period must be > 0 s, got {period}")
        for name, channel in (
            ("encoder_channel", encoder_channel),
            ("gauge_channel", gauge_channel),
            ("motor_channel", motor_channel),
        ):
            if channel < 0:
                raise ParameterError(f"{name} must be >= 0, got {channel}")
        if any(c < 0 for c in digital_channels):
            raise ParameterError(f"digital_channels must be >= 0, got {list(digital_channels)}")
        if not watchdog > period:
            raise ParameterError(
                f"watchdog must exceed period ({period} s) or it expires between two writes, got {watchdog} s"
            )
        self.card_type = card_type
        self.card_id = card_id
        self.period = period
        self.watchdog = watchdog
        # Channel and data arrays in the dtypes the HIL wrapper hands to C (t_uint32, t_double, t_int32).
        self._encoder_ch = np.array([encoder_channel], dtype=np.uint32)
        self._gauge_ch = np.array([gauge_channel], dtype=np.uint32)
        self._motor_ch = np.array([motor_channel], dtype=np.uint32)
        self._digital_ch = np.array(digital_channels, dtype=np.uint32)
        self._gauge_buf = np.zeros(1, dtype=np.float64)
        self._counts_buf = np.zeros(1, dtype=np.int32)
        self._out_buf = np.zeros(1, dtype=np.float64)
        self._hil_error: type[BaseException] = Exception
        self._card: Any = None
        self._task: Any = None
        self._watchdog_running = False
        self._expiry_seen = False  # write() found the watchdog expired; read() has not reported it yet
        self._until: int | None = None  # sample index at which the last write's hold runs out
        self._index = 0  # index of the last sample read
        self._reads = 0
        self._overflows = 0

    # --- Board protocol ------------------------------------------------------------------------------

    def start(self) -> None:
        if self._card is not None:
            raise BoardError(f"{self._name()} is already started; close() it first")
        try:
            import quanser.hardware as hardware
        except (ImportError, OSError) as exc:  # OSError: the package is there but cannot load libhil
            raise BoardError(_NOT_INSTALLED.format(reason=exc)) from exc
        self._hil_error = hardware.HILError
        self._expiry_seen = False
        self._until, self._index = None, 0
        self._reads = 0
        self._overflows = 0
        operation = "open"
        try:
            card = hardware.HIL()
            card.open(self.card_type, self.card_id)
            self._card = card
            operation = f"set the motor output range (+-{_RANGE_V:g} V)"
            card.set_analog_output_ranges(self._motor_ch, 1, np.array([-_RANGE_V]), np.array([_RANGE_V]))
            operation = "write 0 V to the motor output"
            self._write_out(0.0)
            operation = f"set the gauge input range (+-{_RANGE_V:g} V)"
            card.set_analog_input_ranges(self._gauge_ch, 1, np.array([-_RANGE_V]), np.array([_RANGE_V]))
            operation = "set the encoder to 4X quadrature"
            card.set_encoder_quadrature_mode(self._encoder_ch, 1, np.array([_QUADRATURE_4X], dtype=np.int32))
            # Expiration states before watchdog_start, both of them on a Q8 (hil.h; module docstring).
            operation = "set the watchdog expiration state (0 V)"
            card.watchdog_set_analog_expiration_state(self._motor_ch, 1, np.zeros(1, dtype=np.float64))
            if len(self._digital_ch):
                operation = "set the watchdog expiration state of the digital outputs (tristate)"
                n = len(self._digital_ch)
                states = np.full(n, _TRISTATE, dtype=np.int32)
                card.watchdog_set_digital_expiration_state(self._digital_ch, n, states)
            operation = "reset the encoder count"
            card.set_encoder_counts(self._encoder_ch, 1, np.zeros(1, dtype=np.int32))
            operation = "create the reader task"
            self._task = card.task_create_reader(
                _SAMPLES_IN_BUFFER, self._gauge_ch, 1, self._encoder_ch, 1, None, 0, None, 0
            )
            operation = "set the task buffer to overwrite on overflow"
            card.task_set_buffer_overflow_mode(self._task, _OVERWRITE_ON_OVERFLOW)
            # Armed last but one so that the first write() comes well within the timeout.
            operation = f"start the watchdog ({self.watchdog} s)"
            card.watchdog_start(self.watchdog)
            self._watchdog_running = True
            operation = f"start the sample clock (hardware clock 0, {1.0 / self.period:g} Hz)"
            card.task_start(self._task, hardware.Clock.HARDWARE_CLOCK_0, 1.0 / self.period, _INFINITE_SAMPLES)
        except Exception as exc:  # any failure, not only HILError, must not leave the card open and armed
            error = self._error(operation, exc)
            failures = self._shutdown()
            if failures:
                error = BoardError(f"{error}; undoing start also failed: {'; '.join(failures)}")
            raise error from exc

    def read(self) -> BoardSample:
        card = self._started("read")
        try:
            # an expired watchdog blocks every other access until cleared (hil_watchdog_clear): first
            expired = card.watchdog_is_expired() or self._expiry_seen
            if expired:
                card.watchdog_clear()
            got = card.task_read(self._task, 1, self._gauge_buf, self._counts_buf, None, None)
            overflows = card.task_get_buffer_overflows(self._task)
        except self._hil_error as exc:
            raise self._error("read a sample", exc) from exc
        if got < 1:
            raise BoardError(f"{self._name()}: the sample task stopped (task_read returned no sample)")
        self._expiry_seen = False
        missed = overflows - self._overflows
        self._overflows = overflows
        self._reads += 1
        index = self._reads - 1 + overflows  # samples clocked since start() before this one
        self._index = index
        command_expired = self._until is not None and index > self._until and self._out_buf[0] != 0.0
        if command_expired:
            try:
                self._write_out(0.0)
            except self._hil_error as exc:
                raise self._error("write 0 V at the end of a hold", exc) from exc
        return BoardSample(
            t=index * self.period,
            encoder_counts=int(self._counts_buf[0]),
            gauge_volts=float(self._gauge_buf[0]),
            missed=missed,
            watchdog_expired=bool(expired),
            command_expired=command_expired,
        )

    def write(self, volts: float, hold: int | None = None) -> float:
        card = self._started("write")
        out = quantise(volts)
        try:
            # Reload first: it returns False once the watchdog has expired, and an expired card holds 0 V.
            if not card.watchdog_reload():
                self._expiry_seen = True
                return 0.0
            self._write_out(out)
        except self._hil_error as exc:
            raise self._error(f"write {out:+.4f} V to the motor output", exc) from exc
        self._until = None if hold is None else self._index + hold
        return out

    def close(self) -> None:
        failures = self._shutdown()
        if failures:
            raise BoardError(f"closing {self._name()}: {'; '.join(failures)}")

    # --- helpers ---------------------------------------------------------------------------------------

    def _name(self) -> str:
        return f"HIL card {self.card_type!r} id {self.card_id!r}"

    def _started(self, operation: str) -> Any:
        if self._card is None or self._task is None:
            raise BoardError(f"{self._name()}: {operation} before start()")
        return self._card

    def _write_out(self, volts: float) -> None:
        self._out_buf[0] = volts
        self._card.write_analog(self._motor_ch, 1, self._out_buf)

    def _error(self, operation: str, exc: BaseException) -> BoardError:
        return BoardError(f"{self._name()}: {self._describe(operation, exc)}")

    @staticmethod
    def _describe(operation: str, exc: BaseException) -> str:
        code = getattr(exc, "error_code", None)
        if code is None:  # not a HILError
            return f"{operation} failed: {type(exc).__name__}: {exc}"
        message = str(exc)
        get_message = getattr(exc, "get_error_message", None)
        if callable(get_message):
            try:
                message = get_message() or message
            except Exception:  # the message lookup goes through the C library; keep the original error
                pass
        text = f"{operation} failed: HIL error {code}: {message}"
        for codes, hint in _HINTS:
            if abs(code) in codes:
                return f"{text} ({hint})"
        return text

    def _shutdown(self) -> list[str]:
        """Undo whatever start() did, every step attempted; returns the steps that failed."""
        card = self._card
        if card is None:
            return []
        failures: list[str] = []

        def attempt(operation: str, step: Callable[[], object]) -> bool:
            try:
                step()
            except Exception as exc:  # every step is attempted whatever the previous one raised
                failures.append(self._describe(operation, exc))
                return False
            return True

        zeroed = attempt("write 0 V", lambda: self._write_out(0.0))
        if self._task is not None:
            task = self._task
            attempt("stop the sample task", lambda: card.task_stop(task))
            attempt("delete the sample task", lambda: card.task_delete(task))
            self._task = None
        if self._watchdog_running:
            attempt("stop the watchdog", card.watchdog_stop)
            attempt("clear the watchdog", card.watchdog_clear)
            self._watchdog_running = False
            # An expired watchdog locks the outputs until cleared: retry now that it is.
            if not zeroed and attempt("write 0 V after clearing the watchdog", lambda: self._write_out(0.0)):
                del failures[0]
        attempt("close the card", card.close)
        self._card = None
        return failures

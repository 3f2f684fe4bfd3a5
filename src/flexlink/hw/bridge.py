"""The hardware bridge's loop, ROS-free: board sample -> conversions -> modal observer -> safety -> output.

Per sample k (``Bridge.step``): read the board (blocking on its sample clock), convert the encoder count to
theta and the gauge volts to the equivalent tip deflection d_g (flexlink.hw.rig), update the modal observer
with them and the voltage held over the period that just ended, ask the supervisor (flexlink.hw.safety) for
this period's voltage from the latest torque command and the estimated hub speed (motor model inverted), write
it with the command's expiry as its hold (the board sets 0 V at that sample on its own clock if the bridge has
not written again: flexlink.hw.board). The torque reported for the period that ended is the motor model's,
C1 V - C2 dtheta_hat (V the motor voltage, amp_gain times the DAC's): the torque that acted, which the ESO
must be fed.

Commands and arm/reset requests come from other threads (the node's executor) with their arrival time on
the same monotonic clock as ``step``'s ``now``; one lock serialises them with the loop. ``close`` writes
0 V and closes the board, whatever happened before.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

from flexlink.errors import ParameterError
from flexlink.hw.board import Board, BoardSample
from flexlink.hw.observer import OBSERVER_PARAMS, ModalObserver
from flexlink.hw.rig import FLEXGAGE, RIG_PARAMS, Conversions
from flexlink.hw.safety import SAFETY_PARAMS, Limits, Supervisor
from flexlink.model.arm import ARM_PARAMS, ArmModel, ArmParameters
from flexlink.params import ParamSpec
from flexlink.rt import Durations

# what a virtual rig's own physics may say (virtual_truth): the arm, and the motor and gauge of the board
TRUTH_NAMES = (*(s.name for s in ARM_PARAMS), "Beq", "C1", "C2", "amp_gain", "gauge_m_per_volt")
BOARD_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "board",
        "virtual",
        "board backend: virtual (the rig emulated) or quanser (HIL, a Q8 card)",
        choices=("virtual", "quanser"),
    ),
    ParamSpec("card_type", "q8_usb", "quanser: HIL card type (q8_usb, q8, q8_series, ...)"),
    ParamSpec("card_id", "0", "quanser: HIL card identifier (board number)"),
    ParamSpec("encoder_channel", 0, "encoder input channel of the hub (SRV02 encoder)", low=0),
    ParamSpec("gauge_channel", 0, "analog input channel of the strain-gauge signal", low=0),
    ParamSpec("motor_channel", 0, "analog output channel to the amplifier", low=0),
    ParamSpec("h", 1e-3, "sample period of the board's clock", "s", low=1e-4, high=0.01),
    ParamSpec(
        "board_watchdog",
        0.1,
        "board watchdog: 0 V when the bridge has not written for this long (the bridge process hung)",
        "s",
        low=0.0,
        low_open=True,
        high=10.0,
    ),
)
VIRTUAL_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "virtual_gauge_noise", 1e-3, "virtual rig: strain-gauge noise (standard deviation)", "V", low=0.0
    ),
    ParamSpec(
        "virtual_gauge_offset",
        0.0,
        "virtual rig: true gauge offset (to rehearse the calibration)",
        "V",
        low=-10.0,
        high=10.0,
    ),
    ParamSpec(
        "virtual_encoder_sign",
        1,
        "virtual rig: encoder wiring, +1 or -1 (to rehearse the sign check)",
        low=-1,
        high=1,
    ),
    ParamSpec("virtual_motor_sign", 1, "virtual rig: motor wiring, +1 or -1", low=-1, high=1),
    ParamSpec("seed", 0, "virtual rig: seed of the gauge noise", low=0),
    ParamSpec(
        "virtual_truth",
        "",
        "virtual rig: a YAML file of the true rig's physics, where it differs from the model the observer "
        "and the controllers use (NAME: VALUE of " + ", ".join(TRUTH_NAMES) + "), to rehearse a "
        "commissioning; empty: the rig is the model",
    ),
    ParamSpec(
        "virtual_process",
        True,
        "virtual rig: the board in a process of its own, as a card is outside the bridge's process (a "
        "killed bridge leaves the board watchdog to put 0 V); false: in the bridge's loop thread",
    ),
)
#: the arm of the observer model (and of the virtual rig but where virtual_truth differs), FLEXGAGE defaults
RIG_ARM_PARAMS: tuple[ParamSpec, ...] = tuple(
    replace(s, default=getattr(FLEXGAGE, s.name)) for s in ARM_PARAMS
)
CORE_PARAMS = BOARD_PARAMS + RIG_PARAMS + SAFETY_PARAMS + OBSERVER_PARAMS + RIG_ARM_PARAMS + VIRTUAL_PARAMS


@dataclass(frozen=True)
class Frame:
    """What one sample produced: inputs, estimate, output and the safety state after it."""

    sample: BoardSample
    theta: float  # rad, from the encoder
    tip: float  # m, the gauge's equivalent tip deflection
    q: tuple[float, ...]  # observer estimate [q_r, q_f1, ...]
    dq: tuple[float, ...]
    tau: float  # N m, torque over the period that ended at this sample (motor model)
    voltage_command: float  # motor V the command asked for (before the clip)
    voltage_applied: float  # motor V (amp_gain x the DAC's) from now on
    saturated: bool
    armed: bool
    fault: str
    watchdog_expired: bool
    missed_samples: int  # since start
    # s from the last torque command's arrival to this sample's decision; when the board ended a hold
    # (command_expired), to the sample it set 0 V at (a bound: the age at the write plus the hold)
    command_age: float = math.inf


def make_board(p: dict) -> Board:
    """The board backend of a validated parameter set."""
    if p["board"] == "quanser":
        from flexlink.hw.quanser import QuanserBoard  # the HIL library is imported when it starts

        return QuanserBoard(
            p["card_type"],
            p["card_id"],
            p["h"],
            p["encoder_channel"],
            p["gauge_channel"],
            p["motor_channel"],
            p["board_watchdog"],
        )
    for name in ("virtual_encoder_sign", "virtual_motor_sign"):
        if p[name] not in (1, -1):
            raise ParameterError(f"{name}: must be +1 or -1, got {p[name]!r}")
    truth = {**p, **virtual_truth(p["virtual_truth"])}  # the rig's own physics, the model's where unsaid
    try:
        arm = arm_parameters(truth)
    except ParameterError as exc:
        raise ParameterError(f"virtual_truth: {p['virtual_truth']!r}: {exc}") from None
    config = dict(
        arm=arm,
        period=p["h"],
        counts_per_rev=p["counts_per_rev"],
        encoder_sign=p["virtual_encoder_sign"],
        motor_sign=p["virtual_motor_sign"],
        gauge_m_per_volt=truth["gauge_m_per_volt"],
        gauge_offset=p["virtual_gauge_offset"],
        gauge_noise=p["virtual_gauge_noise"],
        C1=truth["C1"],
        C2=truth["C2"],
        Beq=truth["Beq"],
        amp_gain=truth["amp_gain"],
        watchdog=p["board_watchdog"],
        seed=p["seed"],
    )
    if p["virtual_process"]:
        from flexlink.hw.board_process import RemoteBoard

        return RemoteBoard(config)
    from flexlink.hw.virtual import VirtualBoard

    return VirtualBoard(**config)


def virtual_truth(path: str) -> dict[str, float]:
    """The virtual rig's physics where it differs from the model: the YAML mapping of ``path`` (names of
    TRUTH_NAMES, finite numbers; ``modes`` a whole number), checked by the arm's own rules; {} for ""."""
    if not path:
        return {}
    import yaml

    try:
        values = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ParameterError(f"virtual_truth: cannot read {path!r}: {exc}") from None
    if not isinstance(values, dict) or not values:
        raise ParameterError(f"virtual_truth: {path!r} must map parameter names to values, e.g. 'EI: 1.2'")
    unknown = sorted(set(values) - set(TRUTH_NAMES))
    if unknown:
        raise ParameterError(f"virtual_truth: {path!r}: unknown {', '.join(map(str, unknown))} (known: "
                             f"{', '.join(TRUTH_NAMES)})")
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
                or (name == "modes" and not isinstance(value, int)):
            raise ParameterError(f"virtual_truth: {path!r}: {name} must be a finite number, got {value!r}")
    return values


def arm_parameters(p: dict) -> ArmParameters:
    return ArmParameters.from_values(**{s.name: p[s.name] for s in ARM_PARAMS})


def make_observer(p: dict, conv: Conversions) -> ModalObserver:
    return ModalObserver(
        ArmModel(arm_parameters(p)), conv, p["h"], p["Beq"], p["torque_std"], p["modal_std"], p["gauge_std"]
    )


class Bridge:
    """See the module docstring. ``conv`` and ``supervisor.limits`` may be replaced between samples."""

    def __init__(
        self, board: Board, conv: Conversions, observer: ModalObserver, supervisor: Supervisor
    ) -> None:
        self.board = board
        self.conv = conv
        self.observer = observer
        self.supervisor = supervisor
        self.lock = threading.Lock()
        self.missed = 0
        self.commands = 0
        self.gaps = Durations()  # between consecutive torque commands (for the run summary)
        self._t_command: float | None = None
        self._held = 0.0  # motor voltage over the current period [V]
        self.board_cuts = 0  # holds the board ended because the loop was late (commands flowing or not)
        self._expiry_age = math.inf  # command age at the end of the last write's hold [s]
        self._theta = self._tip = 0.0
        self._closed = False

    def start(self) -> None:
        self.board.start()
        self._held = self.conv.motor(self.board.write(0.0))

    def step(self, now: float | None = None) -> Frame:
        """One sample. ``now`` is the time of the safety decision on the commands' clock; None takes
        time.monotonic() once the sample has arrived (the node's use: the read blocks up to a period)."""
        s = self.board.read()
        if now is None:
            now = time.monotonic()
        conv = self.conv
        theta, tip = conv.hub_angle(s.encoder_counts), conv.gauge_deflection(s.gauge_volts)
        x = self.observer.update(theta, tip, self._held, 1 + s.missed)
        n = self.observer.n
        dtheta = float(x[n])
        tau = conv.torque(self._held, dtheta)
        self.missed += s.missed
        with self.lock:
            self._theta, self._tip = theta, tip
            sup = self.supervisor
            if s.watchdog_expired:
                sup.board_watchdog_expired()
            # the board ended the last write's hold (this loop was late): a command timeout if no fresh
            # command has come since, the status giving the age at the board's 0 V
            timed_out = False
            if s.command_expired:
                self.board_cuts += 1
                timed_out = sup.command_expired(now)
            age = self._expiry_age if timed_out else sup.command_age(now)
            out = sup.output(now, theta, tip, dtheta, conv.voltage)
            hold = None
            if out.volts != 0.0:
                hold = sup.hold(now, self.board.period)
                self._expiry_age = sup.command_age(now) + hold * self.board.period
            self._held = conv.motor(self.board.write(conv.dac(out.volts), hold))
            return Frame(
                s,
                theta,
                tip,
                tuple(x[:n]),
                tuple(x[n:]),
                tau,
                out.command,
                self._held,
                out.saturated,
                sup.armed,
                sup.fault,
                sup.watchdog_expired,
                self.missed,
                age,
            )

    def command(self, tau: float, now: float) -> None:
        with self.lock:
            self.supervisor.command(tau, now)
            self.commands += 1
            if self._t_command is not None:
                self.gaps.add(now - self._t_command)
            self._t_command = now

    def final_frame(self, last: Frame | None) -> Frame | None:
        """The state after ``close``: 0 V, disarmed (what the status reports last)."""
        if last is None:
            return None
        with self.lock:
            sup = self.supervisor
            return replace(
                last,
                voltage_command=0.0,
                voltage_applied=0.0,
                saturated=False,
                armed=False,
                fault=sup.fault,
                watchdog_expired=sup.watchdog_expired,
                missed_samples=self.missed,
                command_age=sup.command_age(time.monotonic()),
            )

    def arm(self, now: float, publishers: int, explicit: bool = True) -> None:
        with self.lock:
            self.supervisor.arm(now, publishers, explicit)

    def disarm(self) -> None:
        with self.lock:
            self.supervisor.disarm()

    def reset(self) -> None:
        with self.lock:
            self.supervisor.reset(self._theta, self._tip)

    def close(self) -> None:
        """0 V and close the board; idempotent. The board is closed even if the last write fails."""
        if self._closed:
            return
        self._closed = True
        try:
            with self.lock:
                self.supervisor.disarm()
            if math.isfinite(self._held) and self._held != 0.0:
                self._held = self.conv.motor(self.board.write(0.0))
        finally:
            self.board.close()


def make_bridge(p: dict) -> Bridge:
    """A bridge from a validated parameter set (CORE_PARAMS names)."""
    conv = Conversions.of(p)
    return Bridge(make_board(p), conv, make_observer(p, conv), Supervisor(Limits.of(p)))

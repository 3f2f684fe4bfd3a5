"""Conversions between the flexlink topics' messages and the core's plain values.

joint_states (sensor_msgs/JointState): names ``hub, mode1 .. modeN``; position ``[q_r, q_f1 .. q_fN]``
[rad, m], velocity likewise [rad/s, m/s]; effort ``[tau, 0 .. 0]`` where tau [N m] is the hub torque
*applied* over the period that ended at this sample (after the plant's clip; zero for a rejected
command), so the observer is fed the torque that acted, as DESIGN §3 asks. The stamp is the sample time.

Stamps are handled as integer nanoseconds for comparisons (exact) and converted to seconds only for the
core (correctly rounded; this differs from the batch loop's ``k * h`` by at most one ulp).
"""

from __future__ import annotations

import math
import struct
from array import array
from collections.abc import Sequence
from functools import cache
from typing import Any, NamedTuple, TypeVar

from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Header

from flexlink.control.laws import ControlOutput
from flexlink.errors import FlexlinkError
from flexlink.trajectory import RefSample
from flexlink_msgs.msg import ControllerStatus, EsoEstimate, Reference

_NS = 1_000_000_000
_M = TypeVar("_M")


class MessageError(FlexlinkError):
    """A received message cannot be used (wrong names or lengths, non-finite values); says which."""


def joint_names(modes: int) -> list[str]:
    """``['hub', 'mode1', ..., 'mode<modes>']``."""
    return list(_joint_names(modes))


@cache
def _joint_names(modes: int) -> tuple[str, ...]:
    return ("hub", *(f"mode{i}" for i in range(1, modes + 1)))


# --- building the loop's messages ---------------------------------------------------------------------
# rosidl's generated constructors build a default of every nested message they are then given (a JointState
# made 4 Time and 2 Header objects: 6 us of the loop's budget per message on the 2-core VM, 0.5 us this way).
# These store the fields as the generated setters do (rosidl_generator_py, Jazzy: a slot `_<field>` per
# field, `_check_fields`, float64 sequences as array('d')); tests/unit/test_convert.py pins that each
# message equals, and serializes as, the generated constructor's.
def _new(cls: type[_M], **slots: Any) -> _M:
    msg = cls.__new__(cls)
    msg._check_fields = False  # type: ignore[attr-defined]
    for name, value in slots.items():
        setattr(msg, name, value)
    return msg


def float64(value: float) -> Float64:
    """std_msgs/Float64 of ``value``."""
    return _new(Float64, _data=float(value))


def clock(ns: int) -> Clock:
    """rosgraph_msgs/Clock at ``ns`` nanoseconds."""
    return _new(Clock, _clock=to_time(ns))


# --- stamps -------------------------------------------------------------------------------------------
def to_time(ns: int) -> Time:
    """builtin_interfaces/Time of ``ns`` nanoseconds (>= 0)."""
    sec, nanosec = divmod(int(ns), _NS)
    t = Time.__new__(Time)  # as _new, spelt out: two of these per sample and topic
    t._check_fields, t._sec, t._nanosec = False, sec, nanosec  # type: ignore[attr-defined]
    return t


def seconds_to_ns(t: float) -> int:
    """Nearest integer nanoseconds of ``t`` seconds."""
    return round(t * _NS)


def to_ns(stamp: Time) -> int:
    return stamp.sec * _NS + stamp.nanosec


_STAMP_LE, _STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")


def raw_stamp_ns(data: bytes) -> int:
    """The header stamp [ns] of a serialized (CDR) message that starts with a std_msgs/Header (JointState,
    the flexlink messages), read without deserializing it: 4 bytes of encapsulation (byte 1 gives the
    byte order), then the stamp's int32 sec and uint32 nanosec. MessageError if too short or negative."""
    if len(data) < 12 or data[1] not in (0, 1):
        raise MessageError(f"not a CDR message with a header ({len(data)} bytes)")
    sec, nanosec = (_STAMP_LE if data[1] == 1 else _STAMP_BE).unpack_from(data, 4)
    if sec < 0 or nanosec >= _NS:
        raise MessageError(f"invalid stamp sec={sec}, nanosec={nanosec}")
    return sec * _NS + nanosec


def ns_to_seconds(ns: int) -> float:
    """Seconds of ``ns`` nanoseconds, correctly rounded (the nearest double to the exact decimal)."""
    return ns / _NS


def summary_values(summary: dict) -> dict:
    """A run summary for people: floats to 4 significant digits (a summary printed 16-digit floats, the
    last ten of them noise); counts and strings as they are."""
    return {k: float(f"{v:.4g}") if isinstance(v, float) else v for k, v in summary.items()}


def header(ns: int) -> Header:
    """std_msgs/Header stamped ``ns`` nanoseconds."""
    h = Header.__new__(Header)  # as _new, spelt out (see to_time)
    h._check_fields, h._stamp, h._frame_id = False, to_time(ns), ""  # type: ignore[attr-defined]
    return h


def _finite(values: Sequence[float]) -> bool:
    return all(map(math.isfinite, values))


# --- joint_states -------------------------------------------------------------------------------------
class JointSample(NamedTuple):
    """A checked joint_states sample: stamp [ns], q, dq (q_r first), applied torque tau [N m]."""

    ns: int
    q: tuple[float, ...]
    dq: tuple[float, ...]
    tau: float


def joint_state(ns: int, names: list[str], q: Sequence[float], dq: Sequence[float], tau: float) -> JointState:
    """The joint_states message of one sample (see the module docstring)."""
    effort = array("d", bytes(8 * len(names)))
    effort[0] = tau
    return _new(JointState, _header=header(ns), _name=list(names), _position=array("d", q),
                _velocity=array("d", dq), _effort=effort)


def joint_sample(msg: JointState) -> JointSample:
    """Check ``msg`` against the joint_states contract; raise MessageError saying what is wrong."""
    n = len(msg.name)
    if n < 2 or tuple(msg.name) != _joint_names(n - 1):
        raise MessageError(f"joint names must be {joint_names(max(n - 1, 1))}, got {list(msg.name)}")
    lengths = (len(msg.position), len(msg.velocity), len(msg.effort))
    if lengths != (n, n, n):
        raise MessageError(f"position, velocity and effort must have {n} entries (one per name), "
                           f"got {lengths[0]}, {lengths[1]}, {lengths[2]}")
    q, dq = tuple(msg.position), tuple(msg.velocity)
    tau = msg.effort[0]
    if not (_finite(q) and _finite(dq) and math.isfinite(tau)):
        raise MessageError(f"non-finite value in position {q}, velocity {dq} or effort[0] {tau!r}")
    return JointSample(to_ns(msg.header.stamp), q, dq, tau)


# --- reference ------------------------------------------------------------------------------------------
def reference(ns: int, ref: RefSample) -> Reference:
    return _new(Reference, _header=header(ns), _position=float(ref.position), _velocity=float(ref.velocity),
                _acceleration=float(ref.acceleration))


def ref_sample(msg: Reference) -> RefSample:
    ref = RefSample(msg.position, msg.velocity, msg.acceleration)
    if not _finite(ref):
        raise MessageError(f"non-finite reference {tuple(ref)}")
    return ref


# --- eso/estimate ---------------------------------------------------------------------------------------
def eso_estimate(ns: int, est: tuple[float, float, float], omega0: float, b0: float) -> EsoEstimate:
    x1, x2, f = est
    return _new(EsoEstimate, _header=header(ns), _x1_hat=float(x1), _x2_hat=float(x2), _f_hat=float(f),
                _omega0=float(omega0), _b0=float(b0))


def estimate(msg: EsoEstimate) -> tuple[float, float, float]:
    est = (msg.x1_hat, msg.x2_hat, msg.f_hat)
    if not _finite(est):
        raise MessageError(f"non-finite estimate {est}")
    return est


# --- controller/status ----------------------------------------------------------------------------------
def controller_status(ns: int, out: ControlOutput, stale: bool = False) -> ControllerStatus:
    return _new(ControllerStatus, _header=header(ns), _law=str(out.law), _s=float(out.s), _u0=float(out.u0),
                _tau_unsaturated=float(out.tau_unsaturated), _tau=float(out.tau),
                _saturated=bool(out.saturated), _lyapunov=float(out.lyapunov), _stale=bool(stale))

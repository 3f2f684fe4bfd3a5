"""A recorded run as numpy arrays: :func:`load_run` reads a bag and aligns its topics by header stamp.

The time base of a run is the plant's samples: one row per distinct ``joint_states`` stamp (sample time
t_k), in stamp order, t [s] counted from the first sample. Every other topic is matched to a sample by
identical stamp (the graph stamps reference, eso/estimate and controller/status with the stamp of the state
they answer, DESIGN §1). A repeated stamp (the plant re-publishes state 0 until the loop closes) is kept
once (the last copy). Torques: ``effort[0]`` of a state is the torque applied over the period that *ended*
at it, so ``tau_prev`` = effort[0] (what the observer is fed) and ``tau`` = effort[0] of the next state =
the torque applied from t_k on; the last sample's ``tau`` comes from its controller/status, else NaN.

Topic names may carry a namespace (``/arm1/joint_states``): roles are matched by suffix, an ambiguous match
is refused and ``namespace`` picks one. ``joint_states`` and ``reference`` are required; ``eso/estimate``,
``controller/status``, ``/parameter_events`` and ``diagnostics`` are optional and their absence is noted.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Connection
from rosbags.rosbag2 import Reader

from flexlink.analysis.cdr import LayoutError, decode_rows
from flexlink.analysis.errors import AnalysisError
from flexlink.analysis.raw import Progress, RawTopic, read_topics
from flexlink.bag import GRAPH_TOPICS, SYSTEM_TOPICS, BagError, open_reader, scan_mcap, typestore
from flexlink.model.arm import ARM_PARAMS, TABLE_I, ArmParameters

REQUIRED = ("joint_states", "reference")
OPTIONAL = ("eso/estimate", "controller/status", "/parameter_events", "diagnostics")
ROLES: dict[str, str] = {role: {**GRAPH_TOPICS, **SYSTEM_TOPICS}[role] for role in REQUIRED + OPTIONAL}
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_SKIPPED = {
    "eso/estimate": "no f_hat figure and no online estimation RMSE",
    "controller/status": "no s and unsaturated torque figures, no law name; the last sample has no torque",
    "/parameter_events": "no parameter changes marked",
    "diagnostics": "no run summary",
}


@dataclass(frozen=True)
class ParameterChange:
    """A parameter set during the run: time t [s] on the run's time base, node, name, new value."""

    t: float
    node: str
    name: str
    value: Any


@dataclass
class Series:
    """One topic's columns aligned with the run's samples: ``columns[name]`` has one row per sample (NaN,
    False or "" where ``present`` is False); ``messages`` counts its distinct stamps in the bag."""

    role: str
    topic: str
    present: np.ndarray
    columns: dict[str, np.ndarray]
    messages: int

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


@dataclass
class RunData:
    """A recorded run (see the module docstring); arrays have one row per sample. Units SI, radians."""

    bag: str
    stamp_ns: np.ndarray  # (N,) int64 sample stamps
    t: np.ndarray  # (N,) s from the first sample
    q: np.ndarray  # (N, m) q_r, q_f1, ... [rad, m]
    dq: np.ndarray  # (N, m)
    tau_prev: np.ndarray  # (N,) torque applied over [t_k-1, t_k) [N m] (effort[0])
    tau: np.ndarray  # (N,) torque applied from t_k on [N m]
    reference: Series  # position, velocity, acceleration
    eso: Series | None = None  # x1_hat, x2_hat, f_hat, omega0, b0
    status: Series | None = None  # law, s, u0, tau_unsaturated, tau, saturated, lyapunov, stale
    laws: list[tuple[float, str]] = field(default_factory=list)  # (t of the first sample, law) per switch
    parameter_changes: list[ParameterChange] = field(default_factory=list)
    declared: dict[str, dict[str, Any]] = field(default_factory=dict)  # node -> parameters it declared
    summary: dict[str, str] = field(default_factory=dict)  # the plant's end-of-run diagnostics
    topics: dict[str, str] = field(default_factory=dict)  # role -> topic name in the bag
    notes: list[str] = field(default_factory=list)  # what was skipped or repaired, and why

    def arm(self) -> ArmParameters:
        """The arm of the run: the plant's run summary's ``arm.*`` values (flexlink_sim), else its
        declarations on /parameter_events if the recorder heard them, else Table I's."""
        names = {spec.name for spec in ARM_PARAMS}
        if {f"arm.{k}" for k in names} <= set(self.summary):
            return ArmParameters.from_values(**{k: float(self.summary[f"arm.{k}"]) for k in names})
        for values in self.declared.values():
            if names <= set(values):
                return ArmParameters.from_values(**{k: values[k] for k in names})
        return TABLE_I

    @property
    def law(self) -> str | None:
        """The law name, or the laws in the order they ran ("robust_adrc -> ladrc"); None if unknown."""
        return " -> ".join(law for _, law in self.laws) if self.laws else None

    @property
    def aligned(self) -> np.ndarray:
        """Boolean (N,): samples that have a reference (the samples the metrics use)."""
        return self.reference.present

    def samples(self) -> dict[str, int]:
        """Samples of the run and how many of them each aligned topic covers."""
        out = {"joint_states": int(self.t.size), "reference": int(self.aligned.sum())}
        for series in (self.eso, self.status):
            if series is not None:
                out[series.role] = int(series.present.sum())
        return out


def match_topics(topics: dict[str, str], namespace: str | None = None) -> tuple[dict[str, str], list[str]]:
    """Topic of each role among ``topics`` (name -> type), and notes on optional roles left out.

    A role matches the topic named like it or ending in ``/<role>`` with the role's type; with
    ``namespace`` only ``<namespace>/<role>`` (or the absolute ``/parameter_events``) matches. Raises
    AnalysisError for a required role that is absent or for a role matched by several topics.
    """
    found, notes = {}, []
    ns = None if namespace is None else "/" + namespace.strip("/")
    for role, msgtype in ROLES.items():
        suffix = "/" + role.lstrip("/")
        names = _named(topics, role, ns)
        typed = [n for n in names if topics[n] == msgtype]
        if len(typed) > 1:
            raise AnalysisError(
                f"{role} is ambiguous: {', '.join(sorted(typed))} all match; choose one with --namespace "
                f"(e.g. --namespace {typed[0][: -len(suffix)] or '/'})")
        if typed:
            found[role] = typed[0]
            continue
        wrong = "".join(f"; {n} has type {topics[n]}, not {msgtype}" for n in names)
        if role in REQUIRED:
            where = f" in namespace {ns}" if ns is not None else ""
            raise AnalysisError(
                f"required topic {role} ({msgtype}) is not in the bag{where}{wrong}; its topics: "
                f"{', '.join(sorted(topics)) or 'none'}")
        notes.append(f"{role} is not in the bag{wrong}: {_SKIPPED[role]}")
    return found, notes


def _named(topics: dict[str, str], role: str, ns: str | None) -> list[str]:
    """The topics named like ``role`` or ending in ``/<role>`` (in namespace ``ns`` when given)."""
    suffix = "/" + role.lstrip("/")
    if ns is not None and not role.startswith("/"):
        return [n for n in topics if n == (ns if ns != "/" else "") + suffix]
    return [n for n in topics if n == role or n.endswith(suffix)]


def _open(bag: Path) -> Reader:
    try:
        return open_reader(bag)
    except BagError as exc:
        files = sorted(bag.glob("*.mcap")) if bag.is_dir() and (bag / "metadata.yaml").exists() else [bag]
        truncated = [p for p in files if p.suffix == ".mcap" and p.is_file() and _truncated(p)]
        if truncated:
            scan = scan_mcap(truncated[0])
            counts = ", ".join(f"{t}: {n}" for t, n in sorted(scan.messages.items())) or "no messages"
            after = "" if scan.stopped is None else f"; after them: {scan.stopped}"
            raise AnalysisError(
                f"{bag}: {truncated[0].name} is truncated (no MCAP footer: the recorder was killed or the "
                f"copy is incomplete), so nothing was analysed. Its {scan.chunks} complete chunks hold "
                f"{counts}{after}. Recover them with `flexlink bag info {bag} --recover NEW_BAG` and "
                "analyse NEW_BAG") from None
        raise AnalysisError(str(exc)) from None
    except Exception as exc:  # a damaged summary section can fail any parser step: report, never crash
        raise AnalysisError(f"{bag}: not a readable bag ({type(exc).__name__}: {exc})") from None


def _truncated(path: Path) -> bool:
    """An MCAP file (it starts with the magic) without the closing magic."""
    with open(path, "rb") as f:
        if f.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            return False
        f.seek(0, 2)
        if f.tell() < 2 * len(_MCAP_MAGIC):
            return True
        f.seek(-len(_MCAP_MAGIC), 2)
        return f.read() != _MCAP_MAGIC


def _decode(store: Any, name: str, raw: RawTopic, notes: list[str]) -> dict[str, np.ndarray]:
    """Columns of one topic plus ``_log`` (receive time [ns]) and ``_ns`` (header stamp [ns])."""
    parts = []
    for length, (log, rows) in sorted(raw.by_length().items()):
        try:
            cols = decode_rows(store, raw.msgtype, rows, on_fallback=lambda why: notes.append(
                f"{raw.topic}: {why}"))
        except LayoutError as exc:
            raise AnalysisError(f"{name}: {raw.topic}: {exc}") from None
        except Exception as exc:  # undecodable bytes: a damaged payload
            raise AnalysisError(f"{name}: {raw.topic}: messages of {length} bytes cannot be decoded "
                                f"({type(exc).__name__}: {exc})") from None
        cols["_log"] = log
        parts.append(cols)
    if not parts:
        return {}
    shapes = {k: {p[k].shape[1:] for p in parts if k in p} for k in parts[0]}
    if any(len(s) > 1 for s in shapes.values()) or any(p.keys() != parts[0].keys() for p in parts):
        odd = {k: sorted(s) for k, s in shapes.items() if len(s) > 1}
        raise AnalysisError(f"{name}: {raw.topic}: messages differ in shape: {odd}")
    cols = parts[0] if len(parts) == 1 else {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    stamp = "header.stamp" if "header.stamp.sec" in cols else "stamp" if "stamp.sec" in cols else None
    if stamp is not None:
        cols["_ns"] = cols[f"{stamp}.sec"].astype(np.int64) * 1_000_000_000 + cols[f"{stamp}.nanosec"]
    return cols


def _by_stamp(cols: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Columns sorted by stamp with each stamp once (its last copy), and the number of copies dropped."""
    if np.all(np.diff(cols["_ns"]) > 0):  # as recorded, usually
        return cols, 0
    order = np.argsort(cols["_ns"], kind="stable")
    ns = cols["_ns"][order]
    keep = order[np.append(ns[1:] != ns[:-1], True)]
    return {k: v[keep] for k, v in cols.items()}, int(ns.size - keep.size)


def _align(role: str, topic: str, base_ns: np.ndarray, cols: dict[str, np.ndarray],
           names: Sequence[str]) -> Series:
    idx = np.clip(np.searchsorted(cols["_ns"], base_ns), 0, cols["_ns"].size - 1)
    present = cols["_ns"][idx] == base_ns
    out = {}
    for name in names:
        src = cols[name]
        if src.dtype == bool:
            col = np.zeros(base_ns.size, bool)
        elif src.dtype.kind == "U":
            col = np.full(base_ns.size, "", src.dtype)
        else:
            col = np.full(base_ns.size, np.nan)
        col[present] = src[idx[present]]
        out[name] = col
    return Series(role, topic, present, out, int(cols["_ns"].size))


def _parameter_value(value: Any) -> Any:
    """The Python value of an rcl_interfaces/ParameterValue (None for PARAMETER_NOT_SET)."""
    kind = int(value.type)
    attr = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
            5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
            8: "double_array_value", 9: "string_array_value"}.get(kind)
    if attr is None:
        return None
    v = getattr(value, attr)
    return v.tolist() if isinstance(v, np.ndarray) else list(v) if isinstance(v, list) else v


def _parameter_changes(store: Any, raw: RawTopic, stamp_ns: np.ndarray, t: np.ndarray, log_ns: np.ndarray,
                       declared: dict[str, dict[str, Any]]) -> list[ParameterChange]:
    """Changed parameters, each placed on the run's time base: by its stamp if that lies within the
    samples' stamps (the node stamps in the plant's time), else by its receive time, interpolated on the
    samples' receive times (a node on another clock). The parameters each node declared (at its start,
    when the recorder was already listening) go into ``declared``."""
    out = []
    by_log = np.argsort(log_ns, kind="stable")
    for log, rows in raw.blocks:
        for i in range(rows.shape[0]):
            msg = store.deserialize_cdr(rows[i].tobytes(), raw.msgtype)
            ns = msg.stamp.sec * 1_000_000_000 + msg.stamp.nanosec
            if stamp_ns[0] <= ns <= stamp_ns[-1]:
                when = (ns - stamp_ns[0]) * 1e-9
            else:
                when = float(np.interp(log[i], log_ns[by_log], t[by_log]))
            out += [ParameterChange(when, msg.node, p.name, _parameter_value(p.value))
                    for p in msg.changed_parameters]
            declared.setdefault(msg.node, {}).update({p.name: _parameter_value(p.value)
                                                      for p in msg.new_parameters})
    return sorted(out, key=lambda c: c.t)


def _summary(store: Any, raw: RawTopic) -> dict[str, str]:
    """Key-value pairs of the last diagnostics message (the plant's run summary)."""
    last = None
    for log, rows in raw.blocks:
        i = int(np.argmax(log))
        if last is None or log[i] > last[0]:
            last = (log[i], rows[i].tobytes())
    if last is None:
        return {}
    msg = store.deserialize_cdr(last[1], raw.msgtype)
    return {kv.key: kv.value for status in msg.status for kv in status.values}


def _series(high: dict, roles: dict[str, str], base: np.ndarray, notes: list[str]) -> dict[str, Series]:
    """Reference, estimate and controller status aligned on the states' stamps ``base``; what does not
    align is said in ``notes``."""
    series = {}
    for role, names in (("reference", ("position", "velocity", "acceleration")),
                        ("eso/estimate", ("x1_hat", "x2_hat", "f_hat", "omega0", "b0")),
                        ("controller/status", ("law", "s", "u0", "tau_unsaturated", "tau", "saturated",
                                               "lyapunov", "stale"))):
        if role not in high:
            continue
        if not high[role]:
            notes.append(f"{roles[role]} has no messages: {_SKIPPED.get(role, 'no metrics')}")
            continue
        cols, dropped = _by_stamp(high[role])
        if dropped:
            notes.append(f"{roles[role]}: {dropped} repeated stamps kept once")
        series[role] = s = _align(role, roles[role], base, cols, names)
        unmatched = s.messages - int(s.present.sum())
        if unmatched:
            notes.append(f"{roles[role]}: {unmatched} messages have a stamp of no joint_states sample")
        missing = base.size - int(s.present.sum())
        if missing:
            notes.append(f"{roles[role]}: {missing} of {base.size} samples have no message")
    return series


def load_topic(bag: Path | str, role: str, msgtype: str, namespace: str | None = None,
               progress: Progress | None = None) -> tuple[dict[str, np.ndarray], str]:
    """The columns of the one topic of ``bag`` that plays ``role`` (matched as :func:`match_topics` does),
    sorted by header stamp with each stamp once (``_ns``), and that topic's name. Raises AnalysisError for
    an unreadable bag, a topic that is absent, ambiguous or empty."""
    path, name = Path(bag), str(bag)
    reader = _open(path)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        ns = None if namespace is None else "/" + namespace.strip("/")
        names = [n for n in _named(topics, role, ns) if topics[n] == msgtype]
        if len(names) != 1:
            why = "is ambiguous: " + ", ".join(sorted(names)) if names else "is not in the bag"
            raise AnalysisError(f"{name}: {role} ({msgtype}) {why}; its topics: "
                                f"{', '.join(sorted(topics)) or 'none'}")
        raw = read_topics(reader, name, {role: [c for c in reader.connections if c.topic == names[0]]},
                          progress)
    finally:
        reader.close()
    cols = _decode(typestore(), name, raw[role], [])
    if not cols:
        raise AnalysisError(f"{name}: {names[0]} has no messages")
    return _by_stamp(cols)[0], names[0]


def load_run(bag: Path | str, namespace: str | None = None, progress: Progress | None = None) -> RunData:
    """Read the run recorded in ``bag`` (see the module docstring). Raises AnalysisError for a bag that
    cannot be analysed, saying what was read. ``progress`` receives progress lines of long reads."""
    path = Path(bag)
    name = str(bag)
    reader = _open(path)
    try:
        topics = {c.topic: c.msgtype for c in reader.connections}
        try:
            roles, notes = match_topics(topics, namespace)
        except AnalysisError as exc:
            raise AnalysisError(f"{name}: {exc}") from None
        wanted: dict[str, list[Connection]] = {
            role: [c for c in reader.connections if c.topic == topic] for role, topic in roles.items()}
        raw = read_topics(reader, name, wanted, progress)
    finally:
        reader.close()
    store = typestore()
    high = {role: _decode(store, name, raw[role], notes) for role in roles
            if role not in ("/parameter_events", "diagnostics")}
    for role in REQUIRED:
        if not high[role]:
            raise AnalysisError(f"{name}: {roles[role]} has no messages")

    states, dropped = _by_stamp(high["joint_states"])
    if dropped:
        notes.append(f"{roles['joint_states']}: {dropped} repeated stamps kept once")
    base = states["_ns"]
    if base.size < 2:
        raise AnalysisError(f"{name}: {roles['joint_states']} has {base.size} distinct stamp; need 2")
    n = states["position"].shape[1]
    if n < 1 or states["velocity"].shape[1] != n or states["effort"].shape[1] != n:
        raise AnalysisError(f"{name}: {roles['joint_states']}: position, velocity and effort must have one "
                            f"entry per joint, got {n}, {states['velocity'].shape[1]}, "
                            f"{states['effort'].shape[1]}")
    t = (base - base[0]) / 1e9  # correctly rounded seconds

    series = _series(high, roles, base, notes)
    if not series["reference"].present.any():
        raise AnalysisError(f"{name}: no {roles['reference']} message has the stamp of a "
                            f"{roles['joint_states']} sample: nothing to compare")

    effort = states["effort"][:, 0]
    tau = np.append(effort[1:], np.nan)
    status = series.get("controller/status")
    if status is not None and status.present[-1]:
        tau[-1] = status["tau"][-1]
    laws: list[tuple[float, str]] = []
    if status is not None:
        k = np.flatnonzero(status.present)
        law = status["law"][k]
        for j in np.flatnonzero(np.append(True, law[1:] != law[:-1])):
            laws.append((float(t[k[j]]), str(law[j])))

    run = RunData(
        bag=name, stamp_ns=base, t=t, q=states["position"], dq=states["velocity"], tau_prev=effort, tau=tau,
        reference=series["reference"], eso=series.get("eso/estimate"), status=status, laws=laws,
        topics=roles, notes=notes)
    if "/parameter_events" in roles:
        run.parameter_changes = _parameter_changes(store, raw["/parameter_events"], base, t, states["_log"],
                                                   run.declared)
    if "diagnostics" in roles:
        run.summary = _summary(store, raw["diagnostics"])
    return run

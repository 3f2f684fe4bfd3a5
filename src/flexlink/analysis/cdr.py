"""Bulk CDR decoding with numpy for messages of fixed layout (and the inverse, for synthetic bags).

rosbags deserializes one message in ~8 us; a 10-minute 1 kHz run has 600 000 messages per topic. But the
high-rate topics of a run repeat one layout: the same strings and sequence lengths, so the same byte
length and the same offset for every numeric field. :class:`Layout` finds those offsets by serializing
probes of a template message with the typestore (each numeric leaf changed in turn, the changed bytes
locate it: no hand-written CDR rules), and then reads all messages of that layout as one numpy
structured array. A row belongs to the layout only if all its other ("structural") bytes equal the
template's, so strings and lengths are checked, not assumed; :func:`decode_rows` groups rows by layout,
verifies each group's first and last row against ``deserialize_cdr`` and falls back to per-message
deserialization for rows that fit no layout.

Columns are named by dotted field path (``header.stamp.sec``, ``position``, ``x1_hat``); a numeric
sequence of length m gives an (n, m) column, top-level strings (e.g. ``law``) a numpy string column.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

#: CDR base types read in bulk, with their numpy little-endian formats.
NUMERIC: dict[str, str] = {
    "bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1", "int16": "<i2", "uint16": "<u2",
    "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8",
}
_CDR_LE = b"\x00\x01"  # encapsulation identifier of little-endian plain CDR
_HEADER = 4  # encapsulation header; CDR aligns primitives relative to the end of it
_ALIGN = 4  # a serialized message may end in up to 3 padding bytes
MAX_LAYOUTS = 8  # per topic and message length; beyond this the rows are deserialized one by one
_NODE_BASE, _NODE_NAME, _NODE_ARRAY, _NODE_SEQUENCE = 1, 2, 3, 4  # rosbags Nodetype values


class LayoutError(ValueError):
    """A message cannot be read in bulk (big-endian CDR, no numeric fields, an unlocatable field)."""


@dataclass(frozen=True)
class Leaf:
    """A numeric field of a message: dotted path, CDR base type, element count (None: scalar)."""

    path: str
    base: str
    count: int | None

    def get(self, msg: Any) -> Any:
        for name in self.path.split("."):
            msg = getattr(msg, name)
        return msg


def leaves(store: Typestore, msgtype: str, msg: Any, prefix: str = "") -> list[Leaf]:
    """Numeric leaves of ``msg`` (nested messages recursed; sequences of strings or messages skipped)."""
    out: list[Leaf] = []
    for name, (kind, detail) in store.fielddefs[msgtype][1]:
        path = prefix + name
        if kind == _NODE_NAME:
            out += leaves(store, detail, getattr(msg, name), path + ".")
        elif kind == _NODE_BASE and detail[0] in NUMERIC:
            out.append(Leaf(path, detail[0], None))
        elif kind in (_NODE_ARRAY, _NODE_SEQUENCE):
            (elem_kind, elem), _ = detail
            if elem_kind == _NODE_BASE and elem[0] in NUMERIC:
                out.append(Leaf(path, elem[0], len(getattr(msg, name))))
    return out


def top_strings(store: Typestore, msgtype: str) -> list[str]:
    """Names of the top-level string fields of ``msgtype`` (constant within a layout)."""
    return [name for name, (kind, detail) in store.fielddefs[msgtype][1]
            if kind == _NODE_BASE and detail[0] == "string"]


def _changed(value: Any, base: str) -> Any:
    """A value that serializes differently from ``value`` (sign flip for floats, bit flip otherwise)."""
    if base == "bool":
        return not value
    if base.startswith("float"):
        return -value
    return type(value)(int(value) ^ 1)


def _set(msg: Any, leaf: Leaf, value: Any) -> Any:
    probe = copy.deepcopy(msg)
    *parents, name = leaf.path.split(".")
    target = probe
    for parent in parents:
        target = getattr(target, parent)
    if leaf.count is None:
        setattr(target, name, value)
    else:
        arr = getattr(target, name)
        arr[0] = value
    return probe


class Layout:
    """Byte layout of one template message: a structured dtype over its numeric leaves and the runs of
    its structural (all other) bytes. Build with :meth:`probe`."""

    def __init__(self, msgtype: str, template: bytes, fields: list[tuple[Leaf, int]], empty: list[Leaf],
                 strings: dict[str, str]) -> None:
        self.msgtype = msgtype
        self.length = len(template)
        self.template = np.frombuffer(template, np.uint8)
        self.fields = fields
        self.empty = empty
        self.strings = strings
        self.dtype = np.dtype({
            "names": [leaf.path for leaf, _ in fields],
            "formats": [NUMERIC[leaf.base] if leaf.count is None else (NUMERIC[leaf.base], (leaf.count,))
                        for leaf, _ in fields],
            "offsets": [offset for _, offset in fields],
            "itemsize": self.length,
        })
        structural = np.ones(self.length + 2, bool)  # padded with False at both ends to find the runs
        structural[0] = structural[-1] = False
        for leaf, offset in fields:
            structural[1 + offset:1 + offset + self.dtype.fields[leaf.path][0].itemsize] = False
        edges = np.flatnonzero(np.diff(structural.astype(np.int8)))
        self._runs = list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))  # [start, end) bytes

    @classmethod
    def probe(cls, store: Typestore, msgtype: str, raw: bytes) -> Layout:
        """The layout of the serialized message ``raw``; LayoutError if it cannot be read in bulk."""
        if raw[:2] != _CDR_LE:
            raise LayoutError(f"{msgtype}: encapsulation {raw[:4].hex()} is not little-endian CDR")
        msg = store.deserialize_cdr(raw, msgtype)
        base = np.frombuffer(bytes(store.serialize_cdr(msg, msgtype)), np.uint8)
        if not 0 <= len(raw) - base.size < _ALIGN:  # ROS 2's serializer pads the end to 4 bytes, rosbags not
            raise LayoutError(f"{msgtype}: re-serialized length {base.size} differs from {len(raw)}")
        fields, empty = [], []
        for leaf in leaves(store, msgtype, msg):
            if leaf.count == 0:
                empty.append(leaf)
                continue
            value = leaf.get(msg) if leaf.count is None else leaf.get(msg)[0]
            ser = np.frombuffer(bytes(store.serialize_cdr(_set(msg, leaf, _changed(value, leaf.base)),
                                                          msgtype)), np.uint8)
            diff = np.flatnonzero(ser != base) if ser.size == base.size else np.empty(0, int)
            size = np.dtype(NUMERIC[leaf.base]).itemsize
            if diff.size == 0:
                raise LayoutError(f"{msgtype}: cannot locate field {leaf.path}")
            offset = _HEADER + (int(diff[0]) - _HEADER) // size * size
            if diff[-1] >= offset + size:
                raise LayoutError(f"{msgtype}: field {leaf.path} is not one aligned {leaf.base}")
            fields.append((leaf, offset))
        if not fields:
            raise LayoutError(f"{msgtype}: no numeric fields")
        strings = {name: getattr(msg, name) for name in top_strings(store, msgtype)}
        return cls(msgtype, raw, fields, empty, strings)

    def matches(self, rows: np.ndarray) -> np.ndarray:
        """Boolean (n,): rows of this length whose structural bytes equal the template's."""
        ok = np.full(rows.shape[0], rows.shape[1] == self.length)
        if not ok.any():
            return ok
        rows = np.ascontiguousarray(rows)
        for a, b in self._runs:  # each run compared as one opaque value (memcmp), not byte by byte
            kind = f"V{b - a}"
            ok &= (rows[:, a:b].view(kind) == self.template[a:b].view(kind)).ravel()
        return ok

    def decode(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Columns of the rows (n, length) uint8 that match this layout."""
        rec = np.ascontiguousarray(rows).view(self.dtype).reshape(rows.shape[0])
        cols = {}
        for leaf, _ in self.fields:
            col = rec[leaf.path]
            cols[leaf.path] = col != 0 if leaf.base == "bool" else col.copy()
        for leaf in self.empty:
            kind = bool if leaf.base == "bool" else NUMERIC[leaf.base]
            cols[leaf.path] = np.empty((rows.shape[0], 0), kind)
        for name, value in self.strings.items():
            cols[name] = np.full(rows.shape[0], value)
        return cols

    def encode(self, columns: dict[str, Any], n: int) -> np.ndarray:
        """``n`` rows (n, length) uint8: the template with the given columns written in (others kept)."""
        rows = np.empty((n, self.length), np.uint8)
        rows[:] = self.template
        rec = rows.view(self.dtype).reshape(n)
        for name, values in columns.items():
            rec[name] = values
        return rows


def message_columns(store: Typestore, msgtype: str, msgs: list[Any]) -> dict[str, np.ndarray]:
    """Columns of deserialized messages (the per-message path); same names and shapes as Layout.decode.

    Raises LayoutError if a sequence has different lengths in different messages."""
    if not msgs:
        return {}
    first = leaves(store, msgtype, msgs[0])
    cols: dict[str, np.ndarray] = {}
    for leaf in first:
        values = [leaf.get(m) for m in msgs]
        if leaf.count is not None and any(len(v) != leaf.count for v in values):
            lengths = sorted({len(v) for v in values})
            raise LayoutError(f"{msgtype}: field {leaf.path} has different lengths {lengths} across messages")
        col = np.array(values, dtype=np.dtype(NUMERIC[leaf.base]).newbyteorder("="))
        cols[leaf.path] = col.astype(bool) if leaf.base == "bool" else col
    for name in top_strings(store, msgtype):
        cols[name] = np.array([getattr(m, name) for m in msgs], dtype=str)
    return cols


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a)


def decode_rows(store: Typestore, msgtype: str, rows: np.ndarray,
                on_fallback: Callable[[str], None] | None = None) -> dict[str, np.ndarray]:
    """Columns of ``rows`` (n, L) uint8: n serialized messages of ``msgtype``, all of length L.

    Rows are decoded in bulk per layout (at most MAX_LAYOUTS per call); each layout's first and last row
    are checked against ``deserialize_cdr``. Rows no layout covers are deserialized one by one, and
    ``on_fallback`` is told why. The output keeps the row order.
    """
    n = rows.shape[0]
    parts: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
    remaining = np.arange(n)
    reason = ""
    for _ in range(MAX_LAYOUTS):
        if remaining.size == 0:
            break
        try:
            layout = Layout.probe(store, msgtype, rows[remaining[0]].tobytes())
        except LayoutError as exc:
            reason = str(exc)
            break
        pending = rows if remaining.size == n else rows[remaining]
        ok = layout.matches(pending)
        chosen = remaining[ok]
        cols = layout.decode(pending if ok.all() else pending[ok])
        ends = [chosen[0], chosen[-1]]
        expected = message_columns(store, msgtype,
                                   [store.deserialize_cdr(rows[i].tobytes(), msgtype) for i in ends])
        if not _same({k: v[[0, -1]] for k, v in cols.items()}, expected):
            reason = f"{msgtype}: bulk decode disagrees with deserialize_cdr"
            break
        parts.append((chosen, cols))
        remaining = remaining[~ok]
    else:
        if remaining.size:
            reason = f"{msgtype}: more than {MAX_LAYOUTS} layouts of {rows.shape[1]} bytes"
    if remaining.size:
        if on_fallback is not None:
            on_fallback(f"{reason}; {remaining.size} messages deserialized one by one")
        msgs = [store.deserialize_cdr(rows[i].tobytes(), msgtype) for i in remaining]
        parts.append((remaining, message_columns(store, msgtype, msgs)))
    return _merge(parts, n)


def _merge(parts: list[tuple[np.ndarray, dict[str, np.ndarray]]], n: int) -> dict[str, np.ndarray]:
    if len(parts) == 1 and parts[0][0].size == n:
        return parts[0][1]
    names = parts[0][1].keys()
    out = {}
    for name in names:
        first = parts[0][1][name]
        if any(name not in cols or cols[name].shape[1:] != first.shape[1:] for _, cols in parts):
            raise LayoutError(f"field {name} has different shapes across messages")
        col = np.empty((n, *first.shape[1:]), dtype=np.result_type(*(cols[name] for _, cols in parts)))
        for index, cols in parts:
            col[index] = cols[name]
        out[name] = col
    return out

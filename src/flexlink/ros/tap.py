"""ROS messages in and out of the sample tap (flexlink.tap): publishers that also write it, and the view's
reader that gives the messages back as the CDR the publisher sent.

A launch with ``--view`` creates a tap for the loop topics (:data:`TAPPED_ROLES`) and names it to every
process it starts in ``FLEXLINK_TAP``. A node process (flexlink.ros.node_main) then :func:`attach`\\ es it:
each of its publishers on a tapped topic also writes every message's stamp and numeric fields (float64
scalars and sequences, in field order) to the tap, :data:`BATCH` messages at a time (so a message must not
be changed after it is published: the flexlink nodes build one per sample); the first message, serialized,
is the stream's template for the rest (names, frame id). The view (flexlink.ros.view)
:meth:`TapReader.poll`\\ s it.

This wraps ``Publisher.publish`` on the instance (rclpy 7.1: a plain class without ``__slots__``; pinned by
tests/nodes/test_tap_publishers.py), so the nodes stay unaware of the tap.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message

from flexlink.ros.convert import to_ns
from flexlink.tap import Record, Stream, Tap, TapError

# messages a tapped publisher gathers before writing them: one warm pass over 16 costs half what 16 passes
# after each DDS write cost (5.5 against 12 us a publish on the 2-core VM); the view gets them 16 ms late
BATCH = 16
_Runs = list[tuple[int, int, int, struct.Struct]]  # where a record's values go in its CDR (see _layout)
TAPPED_ROLES = ("joint_states", "reference")  # one message per loop sample, drawn by the view's scene
NUMERIC = ("double", "sequence<double>")


def tapped_topics(topics: dict[str, str]) -> dict[str, str]:
    """Those of ``topics`` ({name: type}) a launch taps, the loop's per-sample topics, by their names in
    the root namespace (a launch's), as its publishers resolve them."""
    from flexlink.ros.recorder import graph_role  # (not in the node processes, which only attach)

    return {name if name.startswith("/") else f"/{name}": t for name, t in topics.items()
            if graph_role(name) in TAPPED_ROLES}


def numeric_fields(msg_class: type) -> list[tuple[str, bool]]:
    """(field, is a sequence) of the float64 fields of ``msg_class``, in field order: what a record holds."""
    fields = msg_class.get_fields_and_field_types()  # type: ignore[attr-defined]
    return [(name, kind.startswith("sequence")) for name, kind in fields.items() if kind in NUMERIC]


def _flattener(msg_class: type) -> Callable[[Any], list[float]]:
    fields = numeric_fields(msg_class)

    def flatten(msg: Any) -> list[float]:
        out: list[float] = []
        for name, seq in fields:
            value = getattr(msg, name)
            if seq:
                out.extend(value)
            else:
                out.append(value)
        return out

    return flatten


def _tap_publisher(publisher: Any, stream: Stream) -> None:
    publish = publisher.publish
    flatten = _flattener(publisher.msg_type)
    width: int | None = None
    pending: list[tuple[Any, int]] = []  # (message, wall time) published since the last write to the tap

    def tapped(msg: Any) -> None:
        publish(msg)
        if isinstance(msg, bytes):
            return  # a serialized message: its values are not at hand (the flexlink nodes publish objects)
        pending.append((msg, time.time_ns()))
        if len(pending) >= BATCH:
            write()

    def write() -> None:
        nonlocal width
        for msg, wall_ns in pending:
            values = flatten(msg)
            if width is None:
                width = len(values) if stream.begin(serialize_message(msg), len(values)) else -1
            if len(values) == width:  # a message of another shape than the template is not tapped
                stream.write(to_ns(msg.header.stamp), wall_ns, values)
        pending.clear()

    publisher.publish = tapped


def attach(nodes: Iterable[Node], path: str) -> Tap:
    """Tap the publishers of ``nodes`` on the topics of the tap file ``path``. The tap, to keep open while
    the nodes publish."""
    tap = Tap(path)
    for node in nodes:
        for publisher in node.publishers:
            stream = tap.streams.get(publisher.topic_name)
            if stream is not None:
                _tap_publisher(publisher, stream)
    return tap


class TapReader:
    """The view's side: the tapped messages since the last poll, as the publisher's CDR.

    A record's CDR is its stream's template with the stamp and the values written in place: the sequence
    lengths are the template's, so every value sits at a fixed offset of the serialized message (found once,
    from a serialization of the template with distinct marker values). 2-5 us a message instead of rclpy's
    15 us serialization. The bytes may differ from the publisher's in CDR padding, which rclpy leaves
    uninitialised; tests/nodes/test_tap_publishers.py pins that they decode to the published message."""

    def __init__(self, path: str) -> None:
        from flexlink.ros.introspect import message_type  # (the view's process has it; a node's need not)

        self._message_type = message_type
        self.tap = Tap(path)
        self._layout: dict[str, tuple[bytes, _Runs, type]] = {}

    @property
    def topics(self) -> set[str]:
        """The topics the tap carries, unless its writer found them too wide (then they are subscribed)."""
        return {t for t, s in self.tap.streams.items() if not s.refused()}

    def poll(self, topic: str) -> list[Record]:
        """``topic``'s new records (none before its first message)."""
        stream = self.tap.streams[topic]
        records = stream.read()
        if records and topic not in self._layout:
            template = stream.template()
            assert template is not None  # a stream has records only after its template
            self._layout[topic] = _layout(template, self._message_type(stream.msgtype))
        return records

    def lost(self, topic: str) -> int:
        return self.tap.streams[topic].lost

    def cdr(self, topic: str, record: Record) -> bytes:
        """What the publisher sent for ``record``, serialized."""
        template, runs, _ = self._layout[topic]
        out = bytearray(template)
        values = (*divmod(record.stamp_ns, 1_000_000_000), *record.values)
        for offset, first, count, packer in runs:
            packer.pack_into(out, offset, *values[first : first + count])
        return bytes(out)

    def message(self, topic: str, record: Record) -> Any:
        """``topic``'s message of ``record``."""
        return deserialize_message(self.cdr(topic, record), self._layout[topic][2])

    def close(self) -> None:
        self.tap.close()


def _layout(template: bytes, msg_class: type) -> tuple[bytes, _Runs, type]:
    """(template, [(offset, first value, count, Struct)] packing the stamp (values 0, 1: sec, nanosec) and
    each run of adjacent numeric values in place, the class)."""
    msg = deserialize_message(template, msg_class)
    fields = numeric_fields(msg_class)
    width = sum(len(getattr(msg, name)) if seq else 1 for name, seq in fields)
    # distinct NaN payloads: no real value, length or header byte run looks like them
    markers = [struct.unpack("<d", struct.pack("<Q", 0x7FF4_0000_5AB0_0000 + k))[0] for k in range(width)]
    at = 0
    for name, seq in fields:
        n = len(getattr(msg, name)) if seq else 1
        setattr(msg, name, markers[at : at + n] if seq else markers[at])
        at += n
    marked = serialize_message(msg)
    order = "<" if marked[1] == 1 else ">"  # CDR encapsulation: byte 1 is 1 for little-endian
    runs = [[4, 0, 2, "iI"]]  # offset, first value, count, format; after the encapsulation: the stamp
    end = 12
    for k, m in enumerate(markers):
        pattern = struct.pack(f"{order}d", m)
        off = marked.find(pattern)
        if off < end or marked.count(pattern) != 1:
            raise TapError(f"tap: cannot locate the values of {msg_class.__name__} in its CDR")
        if off == end and len(runs) > 1:  # adjacent to the previous value: the same run
            runs[-1][2] += 1
            runs[-1][3] += "d"
        else:
            runs.append([off, k + 2, 1, "d"])
        end = off + 8
    packers = [(off, first, count, struct.Struct(order + fmt)) for off, first, count, fmt in runs]
    return template, packers, msg_class

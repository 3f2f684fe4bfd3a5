"""ROS messages in and out of the sample tap (flexlink.tap): publishers that also write it, and the readers
(the live view, the launch's recorder) that get the messages back as the CDR the publisher sent.

A launch creates a tap for the per-sample topics its observers read (the view: :data:`TAPPED_ROLES`; the
recorder: every per-sample graph topic, :data:`RECORDED_ROLES`) and names it to every process it starts in
``FLEXLINK_TAP``. A node process (flexlink.ros.node_main) then :func:`attach`\\ es it: each of its
publishers on a tapped topic also writes every message's stamp and numeric leaves (floats, integers and
bools, nested messages such as the header included, in field order) to the tap, :data:`BATCH` messages at
a time (so a message must not be changed after it is published: the flexlink nodes build one per sample).
What is not numeric (strings, sequence lengths: joint names, a law's name, a fault) is the template's: the
first message, serialized, and a new one whenever that changes. :meth:`TapWriters.flush` writes what a
publisher still holds (node_main does at shutdown). A message with a sequence of messages, or wider than a
record, marks its stream not tappable: its readers subscribe to it instead.

This wraps ``Publisher.publish`` on the instance (rclpy 7.1: a plain class without ``__slots__``; pinned by
tests/nodes/test_tap_publishers.py), so the nodes stay unaware of the tap.
"""

from __future__ import annotations

import operator
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.serialization import serialize_message

from flexlink.ros.convert import to_ns
from flexlink.tap import Records, Stream, Tap, TapError

# messages a tapped publisher gathers before writing them: one warm pass over 16 costs half what 16 passes
# after each DDS write cost (5.5 against 12 us a publish on the 2-core VM); readers get them 16 ms late
BATCH = 16
TAPPED_ROLES = ("joint_states", "reference")  # one message per loop sample, drawn by the view's scene
# every per-sample topic of a graph: what the launch's recorder reads from the tap
RECORDED_ROLES = ("joint_states", "reference", "eso/estimate", "torque_command", "controller/status",
                  "/clock", "hardware_bridge/status")
NUMERIC = frozenset({"boolean", "octet", "char", "byte", "int8", "uint8", "int16", "uint16", "int32",
                     "uint32", "int64", "uint64", "float", "double"})


def tapped_topics(topics: dict[str, str], roles: Sequence[str] = TAPPED_ROLES) -> dict[str, str]:
    """Those of ``topics`` ({name: type}) whose graph role is one of ``roles``, by their names in the root
    namespace (a launch's), as its publishers resolve them."""
    from flexlink.ros.tools.recorder import graph_role  # (not in the node processes, which only attach)

    return {name if name.startswith("/") else f"/{name}": t for name, t in topics.items()
            if graph_role(name) in roles}


def _element(kind: str) -> tuple[str, bool]:
    """rclpy's field type -> (element type, is a sequence or array): 'sequence<double, 3>' -> ('double',
    True), 'double[3]' -> ('double', True), 'string<8>' -> ('string', False)."""
    if kind.startswith("sequence<"):
        return kind[len("sequence<"):-1].split(",")[0].split("<")[0].strip(), True
    if kind.endswith("]"):
        return kind[: kind.index("[")].split("<")[0], True
    return kind.split("<")[0], False


class Plan:
    """How one message class goes into a record: its numeric leaves (field paths, in field order), the
    non-numeric ``shape`` a template holds, and where its stamp is. TapError if it cannot be tapped."""

    def __init__(self, msg: Any) -> None:
        self.leaves: list[tuple[Callable[[Any], Any], bool]] = []  # (getter, is a sequence)
        self._shape: list[Callable[[Any], Any]] = []
        self._walk(msg, "")
        fields = type(msg).get_fields_and_field_types()
        stamp = "header.stamp" if "header" in fields else next(
            (name for name, kind in fields.items() if kind == "builtin_interfaces/Time"), None)
        self._stamp = operator.attrgetter(stamp) if stamp else None

    def _walk(self, msg: Any, prefix: str) -> None:
        for name, kind in type(msg).get_fields_and_field_types().items():
            path, (element, seq) = prefix + name, _element(kind)
            get = operator.attrgetter(path)
            if element in NUMERIC:
                self.leaves.append((get, seq))
                if seq:
                    self._shape.append(lambda m, g=get: len(g(m)))
            elif element in ("string", "wstring"):
                self._shape.append((lambda m, g=get: tuple(g(m))) if seq else get)
            elif seq:
                raise TapError(f"{type(msg).__name__}.{path}: a sequence of messages is not tapped")
            else:
                self._walk(getattr(msg, name), path + ".")

    def values(self, msg: Any) -> list[Any]:
        out: list[Any] = []
        for get, seq in self.leaves:
            if seq:
                out.extend(get(msg))
            else:
                out.append(get(msg))
        return out

    def shape(self, msg: Any) -> tuple:
        return tuple(f(msg) for f in self._shape)

    def stamp_ns(self, msg: Any) -> int:
        return to_ns(self._stamp(msg)) if self._stamp is not None else 0


class _Writer:
    """One tapped publisher: what it published since its last batch, written to its stream."""

    def __init__(self, stream: Stream) -> None:
        self.stream = stream
        self.pending: list[tuple[Any, int]] = []  # (message, wall time published)
        self._plan: Plan | None = None
        self._shape: tuple | None = None
        self._width = 0
        self.live = True  # False once the stream was found not tappable

    def flush(self) -> None:
        pending, self.pending = self.pending, []
        for msg, wall_ns in pending:
            if self.live:
                self._write(msg, wall_ns)

    def _write(self, msg: Any, wall_ns: int) -> None:
        stream = self.stream
        if self._plan is None:
            try:
                self._plan = Plan(msg)
            except TapError:
                self.live = False
                stream.refuse()
                return
        plan = self._plan
        values = plan.values(msg)
        shape = plan.shape(msg)
        if shape != self._shape:
            template = serialize_message(msg)
            if self._shape is None:
                self.live = stream.begin(template, len(values))
                self._width = len(values)
            elif len(values) != self._width or not stream.retemplate(template):
                self.live = False  # another width than the record's: the readers subscribe instead
                stream.refuse()
            if not self.live:
                return
            self._shape = shape
        stream.write(plan.stamp_ns(msg), wall_ns, values)


class TapWriters:
    """The tapped publishers of a process; :meth:`flush` at shutdown writes what they still hold."""

    def __init__(self, tap: Tap) -> None:
        self.tap = tap
        self.writers: list[_Writer] = []

    def add(self, publisher: Any, stream: Stream) -> None:
        writer = _Writer(stream)
        self.writers.append(writer)
        publish = publisher.publish

        def tapped(msg: Any) -> None:
            publish(msg)
            if isinstance(msg, bytes):
                return  # serialized: its values are not at hand (the flexlink nodes publish objects)
            writer.pending.append((msg, time.time_ns()))
            if len(writer.pending) >= BATCH:
                writer.flush()

        publisher.publish = tapped

    def flush(self) -> None:
        for writer in self.writers:
            writer.flush()


def attach(nodes: Iterable[Node], path: str) -> TapWriters:
    """Tap the publishers of ``nodes`` on the topics of the tap file ``path``. Keep the result while the
    nodes publish, and flush it when they stop."""
    writers = TapWriters(Tap(path))
    for node in nodes:
        for publisher in node.publishers:
            stream = writers.tap.streams.get(publisher.topic_name)
            if stream is not None:
                writers.add(publisher, stream)
    return writers


def _generations(records: Records) -> list[int]:
    """The template generations of ``records``: a stream's only grow, so mostly one, seen at its ends."""
    if not len(records):
        return []
    first, last = records.generation[[0, -1]].tolist()
    return [first] if first == last else np.unique(records.generation).tolist()


class TapReader:
    """A reader's side: the tapped messages since the last poll, as the publisher's CDR.

    A record's CDR is its template with the record's values written in place: within one template the
    strings and sequence lengths are fixed, so every numeric leaf sits at a fixed offset of the serialized
    message (flexlink.analysis.cdr.Layout finds them from the template and writes a batch of records as
    one numpy array). The bytes may differ from the publisher's in CDR padding, which rclpy leaves
    uninitialised; tests/nodes/test_tap_publishers.py pins that they decode to the published message."""

    def __init__(self, path: str) -> None:
        from flexlink.analysis.cdr import Layout  # (a reader's process has rosbags; a node's need not)
        from flexlink.bag import typestore

        self._probe, self._store = Layout.probe, typestore()
        self.tap = Tap(path)
        self._layouts: dict[tuple[str, int], Any] = {}
        self._lost: dict[str, int] = {}  # records whose template was gone before they were read

    @property
    def topics(self) -> set[str]:
        """The topics the tap carries, unless their writer found them untappable (then subscribed)."""
        return {t for t, s in self.tap.streams.items() if not s.refused()}

    def poll(self, topic: str) -> Records:
        """``topic``'s new records (none before its first message), each with its template at hand."""
        records = self.tap.streams[topic].read()
        gone = [g for g in _generations(records) if self._layout(topic, g) is None]
        if gone:
            kept = ~np.isin(records.generation, gone)
            self._lost[topic] = self._lost.get(topic, 0) + len(records) - int(np.count_nonzero(kept))
            records = records.take(kept)
        return records

    def skip(self, topic: str) -> None:
        """Pass over ``topic``'s records since the last poll unread: a reader with no use for them now."""
        self.tap.streams[topic].skip()

    def _layout(self, topic: str, generation: int) -> Any:
        key = (topic, generation)
        if key not in self._layouts:
            stream = self.tap.streams[topic]
            template = stream.template(generation)
            if template is None:
                return None
            self._layouts = {k: v for k, v in self._layouts.items() if k[0] != topic or k[1] > generation - 8}
            self._layouts[key] = self._probe(self._store, stream.msgtype, template)
        return self._layouts[key]

    def lost(self, topic: str) -> int:
        """Records of ``topic`` this reader missed: lapped by the writer, or their template gone (also after
        :meth:`close`)."""
        stream = self.tap.streams.get(topic)
        return (stream.lost if stream is not None else 0) + self._lost.get(topic, 0)

    def _groups(self, topic: str, records: Records) -> Iterator[tuple[Any, np.ndarray, dict]]:
        """Per template of ``records``: its layout, the records' indices and their numeric fields as
        columns by dotted path (a sequence field: one column per element)."""
        every = _generations(records)
        for generation in every:
            index = (np.arange(len(records)) if len(every) == 1
                     else np.flatnonzero(records.generation == generation))
            layout = self._layouts[(topic, generation)]
            values = records.values if len(every) == 1 else records.values[index]
            columns, at = {}, 0
            for leaf, _ in layout.fields:
                n = leaf.count or 1
                columns[leaf.path] = values[:, at] if leaf.count is None else values[:, at : at + n]
                at += n
            yield layout, index, columns

    def rows(self, topic: str, records: Records) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """What the publisher sent for ``records`` (from :meth:`poll`), serialized: per template, the
        records' indices and their CDR as rows (n, length) uint8."""
        for layout, index, columns in self._groups(topic, records):
            yield index, layout.encode(columns, index.size)

    def cdrs(self, topic: str, records: Records) -> list[bytes]:
        """What the publisher sent for each of ``records`` (from :meth:`poll`), serialized."""
        out: list[bytes] = [b""] * len(records)
        for index, rows in self.rows(topic, records):
            for i, row in zip(index.tolist(), rows, strict=True):
                out[i] = row.tobytes()
        return out

    def field(self, topic: str, records: Records, path: str) -> list[Any]:
        """The numeric field ``path`` (dotted, e.g. 'position') of each of ``records``: a float, or an
        array for a sequence field."""
        out: list[Any] = [None] * len(records)
        for _, index, columns in self._groups(topic, records):
            for i, value in zip(index.tolist(), columns[path], strict=True):
                out[i] = value
        return out

    def close(self) -> None:
        for topic, stream in self.tap.streams.items():
            self._lost[topic] = self._lost.get(topic, 0) + stream.lost
        self.tap.close()

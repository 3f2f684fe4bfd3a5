"""rosbag2 bags of flexlink runs: the graph's topics, a typestore that knows flexlink_msgs, and the writer.

Bags are rosbag2 version 9 with MCAP storage (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages),
written by the rosbags library from serialized CDR bytes. The recorder (:mod:`flexlink.ros.tools.recorder`)
and synthetic-bag writers (benchmarks, tests) share :class:`BagWriter`, and the analysis reads with
:func:`open_reader`. ROS-free: rclpy is not imported.

:meth:`BagWriter.write_blocks` writes a batch of messages (the recorder's tap poll: about 140 of them
every 20 ms) as one buffer into rosbags' open MCAP chunk instead of a call chain per message (5 us a
message on the 2-core VM, the recorder's largest cost). It uses rosbags 0.11.9's McapWriter internals
(its pending chunk, the chunk's message index, the statistics its close writes; pinned in
requirements/runtime.txt) and the Message record of the MCAP specification (https://mcap.dev/spec);
tests/unit/test_bag.py pins that it writes the very bytes that per-message :meth:`BagWriter.write` calls do.
"""

from __future__ import annotations

import io
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from types import TracebackType

import numpy as np
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from flexlink.errors import InputError

#: Topics of a simulated graph, relative names, with their types (DESIGN.md §1).
GRAPH_TOPICS: dict[str, str] = {
    "joint_states": "sensor_msgs/msg/JointState",
    "reference": "flexlink_msgs/msg/Reference",
    "eso/estimate": "flexlink_msgs/msg/EsoEstimate",
    "torque_command": "std_msgs/msg/Float64",
    "controller/status": "flexlink_msgs/msg/ControllerStatus",
    "/clock": "rosgraph_msgs/msg/Clock",
    "diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "hardware_bridge/status": "flexlink_msgs/msg/BridgeStatus",
}
#: The per-sample graph topics a node of each executable publishes (whatever the node's name).
PUBLISHED_BY: dict[str, tuple[str, ...]] = {
    "plant": ("joint_states", "/clock", "diagnostics"),
    "hardware_bridge": ("joint_states", "hardware_bridge/status"),
    "eso": ("eso/estimate",),
    "controller": ("torque_command", "controller/status"),
    "trajectory": ("reference",),
}
#: Published by only one kind of plant: a recording of the other kind leaves them out.
SIM_ONLY, RIG_ONLY = ("/clock",), ("hardware_bridge/status",)


def plant_topics(simulated: bool) -> dict[str, str]:
    """GRAPH_TOPICS of a graph whose plant is simulated (flexlink_sim) or the hardware bridge: a
    simulation's bag listed /hardware_bridge/status with 0 messages, a rig's /clock."""
    skip = RIG_ONLY if simulated else SIM_ONLY
    return {name: msgtype for name, msgtype in GRAPH_TOPICS.items() if name not in skip}


#: Recorded besides the graph topics by `flexlink launch --record`.
SYSTEM_TOPICS: dict[str, str] = {
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
    "/rosout": "rcl_interfaces/msg/Log",
}


class BagError(InputError):
    """A bag cannot be written or read; the message names the bag and what was wrong."""


def _msg_dirs() -> list[Path]:
    prefixes = os.environ.get("AMENT_PREFIX_PATH", sys.prefix).split(os.pathsep)
    return [Path(p) / "share" / "flexlink_msgs" / "msg" for p in prefixes if p]


@cache
def typestore() -> Typestore:
    """ROS 2 Jazzy types plus flexlink_msgs, read from the installed .msg files (share/flexlink_msgs/msg)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for folder in _msg_dirs():
        files = sorted(folder.glob("*.msg"))
        if files:
            types = {}
            for path in files:
                types.update(get_types_from_msg(path.read_text(), f"flexlink_msgs/msg/{path.stem}"))
            store.register(types)
            return store
    raise BagError(
        "flexlink_msgs is not installed: no share/flexlink_msgs/msg/*.msg under AMENT_PREFIX_PATH "
        "(run make setup)"
    )


@dataclass(frozen=True)
class Topic:
    """One topic to write: name, type, offered QoS (rosbags Qos records) and the RIHS01 type hash."""

    name: str
    msgtype: str
    offered_qos: Sequence[object] = ()
    type_hash: str | None = None


class BagWriter:
    """rosbag2 v9 + MCAP writer that is always closed (context manager); counts messages per topic.

    ``compress=True`` compresses each MCAP chunk with zstd (storage-level compression). MCAP chunks are
    self-contained, so a writer killed without closing leaves every completed chunk readable.
    """

    def __init__(self, path: Path | str, topics: Iterable[Topic], compress: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path}: already exists; choose a new bag directory")
        typestore()  # fail before creating anything if flexlink_msgs is missing
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except WriterError as exc:
            raise BagError(f"{self.path}: cannot create the bag: {exc}") from None
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        for topic in topics:
            self.add_topic(topic)

    def add_topic(self, topic: Topic) -> None:
        """Declare a topic (before its first message); unknown types raise BagError."""
        store = typestore()
        if topic.msgtype not in store.types:
            raise BagError(f"{self.path}: type {topic.msgtype} of {topic.name} is unknown to the typestore")
        self.connections[topic.name] = self._writer.add_connection(
            topic.name,
            topic.msgtype,
            typestore=store,
            rihs01=topic.type_hash or store.hash_rihs01(topic.msgtype),
            offered_qos_profiles=list(topic.offered_qos),
        )
        self.counts[topic.name] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message received at ``timestamp_ns``."""
        self._writer.write(self.connections[topic], timestamp_ns, data)
        self.counts[topic] += 1

    def write_blocks(self, blocks: Sequence[tuple[str, np.ndarray, np.ndarray]]) -> None:
        """Append blocks of serialized messages, each (topic, log times [ns] (n,), CDR rows (n, L) uint8),
        in log-time order (a stable merge: equal times keep the blocks' order). The bag is the one that
        :meth:`write` of every message in that order gives, byte for byte."""
        blocks = [b for b in blocks if b[1].size]
        if not blocks:
            return
        writer, storage = self._writer, self._writer.storage
        assert isinstance(storage, McapWriter) and writer.compression_mode != CompressionMode.MESSAGE
        ids = [self.connections[topic].id for topic, _, _ in blocks]  # type: ignore[attr-defined]
        # every message as its whole MCAP record, a block's records as rows of one array
        records = [_message_records(cid, log, rows) for cid, (_, log, rows) in zip(ids, blocks, strict=True)]
        log = np.concatenate([b[1] for b in blocks]).astype(np.int64)
        count = [r.shape[0] for r in records]
        channel = np.repeat(np.array(ids, np.int64), count)
        length = np.repeat(np.array([r.shape[1] for r in records], np.int64), count)
        source = np.cumsum(length) - length  # where each record starts in the blocks' bytes
        flat = np.concatenate([r.ravel() for r in records])
        order = np.argsort(log, kind="stable")
        log, channel, length, source = log[order], channel[order], length[order], source[order]
        end = np.cumsum(length)  # each record's end in the merged bytes
        done = 0
        while done < order.size:
            chunk = storage.chunk
            # the chunk's positions of the records from `done` on, ends and starts
            ends = chunk.bio.tell() + end[done:] - (end[done - 1] if done else 0)
            over = np.flatnonzero(ends > _CHUNK_BYTES)  # rosbags closes its chunk after the first of them
            part = slice(done, done + int(over[0]) + 1 if over.size else order.size)
            ends = ends[: part.stop - done]
            starts = ends - length[part]
            gather = np.repeat(source[part] - starts, length[part]) + np.arange(starts[0], ends[-1])
            chunk.bio.write(flat[gather].tobytes())
            times, ids_ = log[part], channel[part]
            cids, first_seen = np.unique(ids_, return_index=True)
            for cid in cids[np.argsort(first_seen)].tolist():  # the index's order: a channel's first message
                mine = ids_ == cid
                chunk.msgs[cid].extend(zip(times[mine].tolist(), starts[mine].tolist(), strict=True))
                storage.channel_stats[cid] += int(np.count_nonzero(mine))
                writer.counts[cid] += int(np.count_nonzero(mine))
            first, last = int(times.min()), int(times.max())
            chunk.message_start_time = min(first, chunk.message_start_time)
            chunk.message_end_time = max(last, chunk.message_end_time)
            storage.message_start_time = min(first, storage.message_start_time)
            storage.message_end_time = max(last, storage.message_end_time)
            writer.min_timestamp = min(first, writer.min_timestamp)
            writer.max_timestamp = max(last, writer.max_timestamp)
            if chunk.bio.tell() > _CHUNK_BYTES:
                storage.close_chunk()
            done = part.stop
        for topic, log_ns, _ in blocks:
            self.counts[topic] += log_ns.size

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


_CHUNK_BYTES = 2**20  # rosbags' McapWriter closes a chunk past this many bytes
# an MCAP Message record's head: opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                          ("log", "<u8"), ("publish", "<u8")])


def _message_records(channel: int, log_ns: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The MCAP Message records (n, head + L) uint8 of CDR ``rows`` (n, L) on ``channel``, as rosbags
    writes them: sequence 0, publish time = log time."""
    n, width = rows.shape
    head = np.zeros(n, _MESSAGE_HEAD)
    head["op"], head["length"], head["channel"] = 0x05, width + _MESSAGE_HEAD.itemsize - 9, channel
    head["log"] = head["publish"] = log_ns
    out = np.empty((n, _MESSAGE_HEAD.itemsize + width), np.uint8)
    out[:, : _MESSAGE_HEAD.itemsize] = head.view(np.uint8).reshape(n, -1)
    out[:, _MESSAGE_HEAD.itemsize :] = rows
    return out


def open_reader(path: Path | str) -> Reader:
    """An opened rosbags Reader, or BagError saying why the directory is not a readable bag."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        if not any(path.glob("*.mcap")):  # nothing to recover: say so, not "bag info recovers it"
            raise BagError(f"{path}: not a bag (no metadata.yaml and no .mcap file)")
        raise BagError(
            f"{path}: missing metadata.yaml (the recorder was killed before closing it: "
            f"`flexlink bag info {path}` recovers what is readable)"
        )
    try:
        reader = Reader(path)
        reader.open()
    except ReaderError as exc:
        raise BagError(f"{path}: not a readable rosbag2 bag: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - damaged bytes can fail any parser step (the fault campaign
        # found a UnicodeDecodeError from a flipped byte in the summary section): report, never crash
        raise BagError(f"{path}: damaged, not readable ({type(exc).__name__}: {exc}); "
                       f"`flexlink bag info {path} --recover NEW_BAG` saves the complete chunks") from None
    return reader


@dataclass
class Scan:
    """What a sequential read of an MCAP file found: complete chunks and messages, and where it stopped."""

    file: Path
    chunks: int = 0
    messages: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int | None = None
    stopped: str | None = None  # why reading ended before the footer (None: the file is complete)


def read_mcap(file: Path | str, scan: Scan | None = None) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, type, log time [ns], CDR bytes) of every message in the file's complete chunks, in order.

    Reads record by record as far as the file is readable (a killed writer leaves no footer and a partial
    last chunk); each MCAP chunk carries its own schemas and channels, so every complete chunk is usable.
    ``scan`` is filled in on the way: chunks, counts, time range, and why and where reading stopped.
    """
    from mcap.records import Channel, Chunk, Footer, Message, Schema
    from mcap.stream_reader import StreamReader

    path = Path(file)
    scan = scan if scan is not None else Scan(path)
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with path.open("rb") as handle:
        try:
            for record in StreamReader(handle, emit_chunks=True).records:
                if isinstance(record, Footer):
                    return
                if not isinstance(record, Chunk):
                    continue
                scan.chunks += 1
                for inner in _chunk_records(record):
                    if isinstance(inner, Schema):
                        schemas[inner.id] = inner.name
                    elif isinstance(inner, Channel):
                        channels[inner.id] = (inner.topic, schemas.get(inner.schema_id, ""))
                        scan.types[inner.topic] = channels[inner.id][1]
                    elif isinstance(inner, Message):
                        topic, msgtype = channels[inner.channel_id]
                        scan.messages[topic] = scan.messages.get(topic, 0) + 1
                        scan.first_ns = inner.log_time if scan.first_ns is None else scan.first_ns
                        scan.last_ns = inner.log_time
                        yield topic, msgtype, inner.log_time, inner.data
        except Exception as exc:  # noqa: BLE001 - any decoding failure ends the readable part
            scan.stopped = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def scan_mcap(file: Path | str) -> Scan:
    """Count what :func:`read_mcap` can read from ``file``."""
    scan = Scan(Path(file))
    for _ in read_mcap(file, scan):
        pass
    return scan


def recover(bag: Path | str, out: Path | str) -> Scan:
    """Write the readable messages of an unclosed bag ``bag`` into a new, properly closed bag ``out``."""
    files = sorted(Path(bag).glob("*.mcap"))
    if not files:
        raise BagError(f"{bag}: no .mcap file to recover")
    scan = Scan(files[0])
    with BagWriter(out, ()) as writer:
        for topic, msgtype, stamp, data in read_mcap(files[0], scan):
            if topic not in writer.connections:
                writer.add_topic(Topic(topic, msgtype))
            writer.write(topic, stamp, data)
    return scan


def _chunk_records(chunk: object) -> Iterator[object]:
    """The records inside a complete MCAP chunk (its end is the end of its data, not a footer)."""
    from mcap.exceptions import EndOfFile
    from mcap.stream_reader import StreamReader

    try:
        yield from StreamReader(io.BytesIO(_chunk_data(chunk)), skip_magic=True).records
    except EndOfFile:
        return


def _chunk_data(chunk: object) -> bytes:
    """Decompressed records of an MCAP chunk (zstd or none)."""
    data = chunk.data  # type: ignore[attr-defined]
    if chunk.compression == "zstd":  # type: ignore[attr-defined]
        from backports import zstd  # rosbags' own zstd dependency

        return zstd.decompress(data)
    if chunk.compression:  # type: ignore[attr-defined]
        raise BagError(f"unsupported chunk compression {chunk.compression!r}")  # type: ignore[attr-defined]
    return data

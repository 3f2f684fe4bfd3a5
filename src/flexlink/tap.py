"""The sample tap: a launch's loop samples handed to its live view through shared memory, off the loop's path.

A reader in another process on a loop topic costs the publishing process a DDS delivery per sample (50-60 us
on the 2-core machine this was measured on, docs/performance.md), inside the 1 kHz loop; the live view took
0.26 of the deadlines that way (issue 12). The tap costs the loop a record written into a memory-mapped file
(a few microseconds) and wakes nobody: the view polls it at its own pace, in its own process.

One file holds a ring per tapped topic. A stream carries a *template* (a message, serialized: what does not
change from sample to sample, such as joint names or a law's name) and one fixed-width record per sample:
its stamp, the writer's wall-clock time, the template it goes with and the message's numeric values. When
what the template holds changes (a law switched, a fault latched), the writer gives the stream a new one,
of the next *generation*; the last TEMPLATE_SLOTS generations are kept, so a reader that fell behind by more
template changes than that counts those records lost. Each stream has one
writer (the process whose node publishes the topic). A record is written between two copies of its index
and read back only if both match, so a record the writer is overwriting (a reader more than ``capacity``
samples behind) is counted lost, never returned torn. Readers start at the newest record.

The file is ``create``d by the launcher, which removes it when the run ends (the files of launchers that
died without doing so are swept by the next ``create``); writers and readers ``open`` it. ROS-free:
flexlink.ros.tap puts messages in and takes them out.
"""

from __future__ import annotations

import mmap
import os
import struct
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexlink.errors import FlexlinkError

TAP_ENV = "FLEXLINK_TAP"  # names the tap file to the processes of a launch
PREFIX = "flexlink-tap-"  # a tap file's name: PREFIX, the creating process's pid, a random part
MAGIC = b"FLXTAP2\0"
CAPACITY = 8192  # records per stream: 8 s at 1 kHz (a SCHED_IDLE reader can be starved for seconds)
MAX_VALUES = 32  # numeric values per record (a JointState of 3 joints has 9)
TEMPLATE_MAX = 4096  # bytes of a stream's template
TEMPLATE_SLOTS = 4  # template generations a stream keeps
NAME_MAX = 128  # bytes of a topic's or type's name

_FILE = struct.Struct("<8sIIII")  # magic, streams, capacity, max values, template max
_NAMES = struct.Struct(f"<{NAME_MAX}s{NAME_MAX}s")  # topic, type (NUL-padded UTF-8)
_STREAM = struct.Struct("<QiI")  # head (records written), status / width, newest template generation
_INDEX = struct.Struct("<q")
_TEMPLATE = struct.Struct("<qI")  # a template slot's generation and length, then its bytes
_TEMPLATE_SLOT = _TEMPLATE.size + TEMPLATE_MAX
_RECORD_HEAD = 4 * 8  # index, stamp, wall time, template generation
_SLOT = _RECORD_HEAD + 8 * MAX_VALUES + 8  # ... values, index again
_BLOCK = _STREAM.size + TEMPLATE_SLOTS * _TEMPLATE_SLOT + CAPACITY * _SLOT  # header, templates, ring
_PAGE = 4096

NOT_TAPPABLE = -1  # status: the writer's messages do not fit a record; the reader subscribes instead


class TapError(FlexlinkError):
    """A tap file that cannot be made, opened or written as asked."""


@dataclass(frozen=True)
class Record:
    stamp_ns: int  # the message's header stamp
    wall_ns: int  # when the writer published it (time.time_ns)
    values: tuple[float, ...]
    generation: int = 1  # the template it goes with


@dataclass(frozen=True)
class Records:
    """Records read from a stream, as columns: a reader takes a poll's records in a few numpy operations
    instead of an object per record (3.4 us a record that way, 7000 records a second for a recorder)."""

    stamp_ns: np.ndarray  # (n,) int64
    wall_ns: np.ndarray  # (n,) int64
    generation: np.ndarray  # (n,) int64
    values: np.ndarray  # (n, width) float64

    @classmethod
    def empty(cls) -> Records:
        none = np.empty(0, np.int64)
        return cls(none, none, none, np.empty((0, 0)))

    def __len__(self) -> int:
        return self.stamp_ns.size

    def __iter__(self) -> Iterator[Record]:
        columns = (self.stamp_ns, self.wall_ns, self.generation, self.values)
        for stamp, wall, generation, values in zip(*(c.tolist() for c in columns), strict=True):
            yield Record(stamp, wall, tuple(values), generation)

    def take(self, index: np.ndarray) -> Records:
        """The records at ``index`` (indices or a boolean mask), in its order."""
        return Records(self.stamp_ns[index], self.wall_ns[index], self.generation[index], self.values[index])


def _first_block(streams: int) -> int:
    """Offset of the first stream's block: past the file header, page aligned."""
    return -(-(_FILE.size + streams * _NAMES.size) // _PAGE) * _PAGE


def create(streams: Mapping[str, str], directory: str | None = None) -> Path:
    """A new tap file for ``streams`` ({topic: type}) in ``directory`` (default /dev/shm where there is
    one: memory, not disk); the caller removes it."""
    if directory is None:
        directory = "/dev/shm" if os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()
    sweep(directory)
    first = _first_block(len(streams))
    fd, name = tempfile.mkstemp(prefix=f"{PREFIX}{os.getpid()}-", dir=directory)
    try:
        entries = []
        for topic, msgtype in streams.items():
            t, m = topic.encode(), msgtype.encode()
            if len(t) > NAME_MAX or len(m) > NAME_MAX:
                raise TapError(f"tap stream {topic!r} ({msgtype}): names over {NAME_MAX} bytes")
            entries.append(_NAMES.pack(t, m))
        os.ftruncate(fd, first + len(streams) * _BLOCK)  # zeros: no record, no template yet
        head = _FILE.pack(MAGIC, len(streams), CAPACITY, MAX_VALUES, TEMPLATE_MAX)
        os.pwrite(fd, head + b"".join(entries), 0)
    except BaseException:
        os.close(fd)
        os.unlink(name)
        raise
    os.close(fd)
    return Path(name)


def sweep(directory: str) -> list[Path]:
    """Remove the tap files in ``directory`` whose launcher is gone (one killed with SIGKILL cannot remove
    its own); the paths removed."""
    removed = []
    for path in Path(directory).glob(f"{PREFIX}*-*"):
        pid = path.name[len(PREFIX) :].split("-", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            path.unlink(missing_ok=True)
            removed.append(path)
        except PermissionError:
            pass  # alive, another user's
    return removed


class Stream:
    """One topic's ring in a tap file: written by one process, read by any number."""

    def __init__(self, buf: mmap.mmap, offset: int, topic: str, msgtype: str) -> None:
        self.topic, self.msgtype = topic, msgtype
        self._buf, self._offset = buf, offset
        self._templates = offset + _STREAM.size
        self._ring = self._templates + TEMPLATE_SLOTS * _TEMPLATE_SLOT
        self._head = self._read_head()  # the writer's next index; a reader's next index
        self._record: struct.Struct | None = None
        self._slots: np.dtype | None = None  # a reader's view of a ring slot (fields of _record)
        self._generation = 0  # the writer's newest template
        self.lost = 0  # records a reader found overwritten (or their template gone) before it read them

    def _read_head(self) -> int:
        return _STREAM.unpack_from(self._buf, self._offset)[0]

    def _status(self) -> tuple[int, int]:
        _, status, length = _STREAM.unpack_from(self._buf, self._offset)
        return status, length

    # writer

    def begin(self, template: bytes, width: int) -> bool:
        """Give the stream its first template and its record width (once, before the first :meth:`write`);
        False, and the stream marked not tappable, if they do not fit."""
        if width > MAX_VALUES or not self.retemplate(template):
            self.refuse()
            return False
        self._record = struct.Struct(f"<qqqq{width}dq")
        _STREAM.pack_into(self._buf, self._offset, self._head, width, self._generation)
        return True

    def retemplate(self, template: bytes) -> bool:
        """The template of the records written from now on (the next generation); False if it does not fit
        (the caller stops tapping: :meth:`refuse`)."""
        if len(template) > TEMPLATE_MAX:
            return False
        generation = self._generation + 1
        at = self._templates + (generation % TEMPLATE_SLOTS) * _TEMPLATE_SLOT
        _TEMPLATE.pack_into(self._buf, at, -1, 0)  # a reader meanwhile finds the slot in change
        self._buf[at + _TEMPLATE.size : at + _TEMPLATE.size + len(template)] = template
        _TEMPLATE.pack_into(self._buf, at, generation, len(template))
        self._generation = generation
        if self._record is not None:
            status = _STREAM.unpack_from(self._buf, self._offset)[1]
            _STREAM.pack_into(self._buf, self._offset, self._head, status, generation)
        return True

    def refuse(self) -> None:
        """Mark the stream not tappable: its readers subscribe to the topic instead."""
        _STREAM.pack_into(self._buf, self._offset, self._head, NOT_TAPPABLE, 0)
        self._record = None

    def write(self, stamp_ns: int, wall_ns: int, values: Sequence[float]) -> None:
        """Append one sample published at ``wall_ns`` (``values`` of the width given to :meth:`begin`),
        with the newest template."""
        if self._record is None:
            raise TapError(f"tap stream {self.topic}: write before begin")
        i = self._head
        at = self._ring + (i % CAPACITY) * _SLOT
        self._record.pack_into(self._buf, at, i, stamp_ns, wall_ns, self._generation, *values, i)
        self._head = i + 1
        _INDEX.pack_into(self._buf, self._offset, i + 1)  # published after the record is whole

    # reader

    def template(self, generation: int | None = None) -> bytes | None:
        """The writer's template of ``generation`` (default: its newest); None before it has one, once a
        newer generation took its slot, or if the stream is :meth:`refused`."""
        status, newest = self._status()
        if status <= 0:
            return None
        if self._slots is None:
            self._record = self._record or struct.Struct(f"<qqqq{status}dq")
            self._slots = np.dtype({"names": ["first", "stamp", "wall", "generation", "values", "last"],
                                    "formats": ["<i8", "<i8", "<i8", "<i8", ("<f8", (status,)), "<i8"],
                                    "offsets": [0, 8, 16, 24, 32, 32 + 8 * status], "itemsize": _SLOT})
        generation = newest if generation is None else generation
        at = self._templates + (generation % TEMPLATE_SLOTS) * _TEMPLATE_SLOT
        held, length = _TEMPLATE.unpack_from(self._buf, at)
        if held != generation:
            return None
        template = bytes(self._buf[at + _TEMPLATE.size : at + _TEMPLATE.size + length])
        return template if _TEMPLATE.unpack_from(self._buf, at)[0] == generation else None

    def refused(self) -> bool:
        """True if the writer found its messages too wide to tap."""
        return self._status()[0] == NOT_TAPPABLE

    def newest(self) -> Record | None:
        """The newest record, without moving this reader on (None before the first, or if the writer is
        overwriting it as we look)."""
        head = self._read_head()
        if head == 0 or (self._record is None and self.template() is None):
            return None
        assert self._record is not None
        first, stamp, wall, generation, *values, last = self._record.unpack_from(
            self._buf, self._ring + ((head - 1) % CAPACITY) * _SLOT)
        return Record(stamp, wall, tuple(values), generation) if first == last == head - 1 else None

    def read(self) -> Records:
        """The records written since the last read (at most the last ``capacity``; older ones count as
        :attr:`lost`); none until the stream has a template."""
        head = self._read_head()
        if head == self._head or (self._slots is None and self.template() is None):
            return Records.empty()
        assert self._slots is not None
        start = max(self._head, head - CAPACITY)
        self.lost += start - self._head
        index = np.arange(start, head)
        # copied out of the ring first, then checked: a slot the writer was overwriting as we copied it
        # (it lapped us) has a leading index other than its trailing one, or another record's
        ring = np.frombuffer(self._buf, self._slots, CAPACITY, self._ring)
        a, b = start % CAPACITY, head % CAPACITY
        slots = ring[a : b or CAPACITY].copy() if a < (b or CAPACITY) else ring[index % CAPACITY]
        del ring  # no view of the mapping outlives the read: the file is closed with the reader
        whole = (slots["first"] == index) & (slots["last"] == index)
        self._head = head
        if not whole.all():
            self.lost += int(index.size - np.count_nonzero(whole))
            slots = slots[whole]
        return Records(slots["stamp"], slots["wall"], slots["generation"], slots["values"])

    def skip(self) -> None:
        """Move this reader past every record written so far without reading them (none count as lost):
        for a reader that has no use for them now."""
        self._head = self._read_head()


class Tap:
    """An open tap file: its :attr:`streams` by topic. Close it when done."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        try:
            fd = os.open(path, os.O_RDWR)
        except OSError as exc:
            raise TapError(f"tap {path}: cannot open: {exc.strerror}") from None
        try:
            size = os.fstat(fd).st_size
            if size < _FILE.size:
                raise TapError(f"tap {path}: not a tap file ({size} bytes)")
            self._buf = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        magic, count, capacity, max_values, template_max = _FILE.unpack_from(self._buf, 0)
        if (magic, capacity, max_values, template_max) != (MAGIC, CAPACITY, MAX_VALUES, TEMPLATE_MAX):
            self._buf.close()
            raise TapError(f"tap {path}: not a tap file of this flexlink (magic {magic!r})")
        first = _first_block(count)
        if size < first + count * _BLOCK:
            self._buf.close()
            raise TapError(f"tap {path}: truncated ({size} bytes for {count} streams)")
        self.streams: dict[str, Stream] = {}
        for k in range(count):
            names = _NAMES.unpack_from(self._buf, _FILE.size + k * _NAMES.size)
            topic, msgtype = (s.rstrip(b"\0").decode() for s in names)
            self.streams[topic] = Stream(self._buf, first + k * _BLOCK, topic, msgtype)

    def close(self) -> None:
        self.streams = {}
        self._buf.close()

    def __enter__(self) -> Tap:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""The sample tap's file (flexlink.tap): records written by one process come back whole, in order, to
readers of another mapping; a reader lapped by the writer counts what it lost and never returns a torn
record; bad files are refused with the reason."""

from __future__ import annotations

import os
import struct
import subprocess
import sys

import pytest

from flexlink.tap import CAPACITY, MAX_VALUES, TEMPLATE_SLOTS, Record, Tap, TapError, create

WALL = 1_797_000_000_000_000_000  # a wall-clock time [ns] the writer stamps records with
SLOT = 32 + 8 * MAX_VALUES + 8  # a record's slot: index, stamp, wall time, template, values, index
STREAMS = {"/joint_states": "sensor_msgs/msg/JointState", "/reference": "flexlink_msgs/msg/Reference"}


@pytest.fixture
def path(tmp_path):
    return create(STREAMS, directory=str(tmp_path))


def test_records_come_back_in_order_with_their_stamps_and_values(path):
    with Tap(path) as writer, Tap(path) as reader:  # two mappings of one file, as two processes have
        js = writer.streams["/joint_states"]
        assert len(reader.streams["/joint_states"].read()) == 0  # no template yet: nothing
        assert js.begin(b"template", 3)
        for k in range(10):
            js.write(1_000_000 * k, WALL + 1_000_000 * k, (k, -k, 0.5 * k))
        got = reader.streams["/joint_states"].read()
        assert [(r.stamp_ns, r.values) for r in got] == [(1_000_000 * k, (k, -k, 0.5 * k)) for k in range(10)]
        assert [r.wall_ns for r in got] == [WALL + 1_000_000 * k for k in range(10)]
        assert reader.streams["/joint_states"].template() == b"template"
        assert len(reader.streams["/joint_states"].read()) == 0  # read once
        assert len(reader.streams["/reference"].read()) == 0  # the other stream untouched
        js.write(10_000_000, WALL + 10_000_000, (1.0, 2.0, 3.0))
        (last,) = reader.streams["/joint_states"].read()
        assert last == Record(10_000_000, WALL + 10_000_000, (1.0, 2.0, 3.0))


def test_a_reader_starts_at_the_newest_record(path):
    with Tap(path) as writer:
        ref = writer.streams["/reference"]
        ref.begin(b"t", 1)
        ref.write(1, WALL + 1, (1.0,))
        with Tap(path) as late:
            assert len(late.streams["/reference"].read()) == 0
            ref.write(2, WALL + 2, (2.0,))
            assert [r.stamp_ns for r in late.streams["/reference"].read()] == [2]


def test_a_lapped_reader_counts_the_lost_records_and_gets_the_rest_whole(path):
    with Tap(path) as writer, Tap(path) as reader:
        js, rd = writer.streams["/joint_states"], reader.streams["/joint_states"]
        js.begin(b"t", 2)
        total = CAPACITY + 100
        for k in range(total):
            js.write(k, WALL + k, (float(k), float(-k)))
        got = rd.read()
        assert rd.lost == 100 and got.stamp_ns.tolist() == list(range(100, total))
        assert got.values.tolist() == [[k, -k] for k in range(100, total)]


def _written(writer: Tap, reader: Tap, n: int):
    """``writer``'s joint_states stream begun one value wide with records 0 .. n - 1, and ``reader``'s."""
    js, rd = writer.streams["/joint_states"], reader.streams["/joint_states"]
    js.begin(b"t", 1)
    for k in range(n):
        js.write(k, WALL + k, (float(k),))
    return js, rd


def test_a_record_being_overwritten_is_counted_lost_not_returned(path):
    with Tap(path) as writer, Tap(path) as reader:
        js, rd = _written(writer, reader, 5)
        # the writer lapping the reader, caught halfway through record 2's slot: its leading index is the
        # new one, its trailing one still the old
        slot = js._ring + 2 * SLOT
        struct.pack_into("<q", js._buf, slot, 2 + CAPACITY)
        got = rd.read()
        assert got.stamp_ns.tolist() == [0, 1, 3, 4] and rd.lost == 1
        assert got.values.tolist() == [[0.0], [1.0], [3.0], [4.0]]


def test_a_message_too_wide_for_a_record_marks_the_stream_not_tappable(path):
    with Tap(path) as writer, Tap(path) as reader:
        assert not writer.streams["/joint_states"].begin(b"t", MAX_VALUES + 1)
        refused = reader.streams["/joint_states"]
        assert refused.refused() and refused.template() is None
        assert not reader.streams["/reference"].refused()
        with pytest.raises(TapError, match="write before begin"):
            writer.streams["/joint_states"].write(0, WALL + 0, ())


def test_bad_tap_files_are_refused_saying_why(tmp_path, path):
    with pytest.raises(TapError, match="cannot open"):
        Tap(tmp_path / "missing")
    (tmp_path / "short").write_bytes(b"FLX")
    with pytest.raises(TapError, match=r"not a tap file \(3 bytes\)"):
        Tap(tmp_path / "short")
    (tmp_path / "other").write_bytes(b"\0" * 4096)
    with pytest.raises(TapError, match="not a tap file of this flexlink"):
        Tap(tmp_path / "other")
    data = path.read_bytes()
    (tmp_path / "cut").write_bytes(data[: len(data) // 2])
    with pytest.raises(TapError, match="truncated"):
        Tap(tmp_path / "cut")
    with pytest.raises(TapError, match="names over"):
        create({"/" + "x" * 200: "std_msgs/msg/Float64"}, directory=str(tmp_path))


def test_a_new_tap_sweeps_the_files_of_launchers_that_are_gone(tmp_path):
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    stale = tmp_path / f"flexlink-tap-{int(gone.stdout)}-abc"  # its launcher killed before it removed it
    stale.write_bytes(b"x")
    live = tmp_path / f"flexlink-tap-{os.getppid()}-def"  # a launcher still running
    live.write_bytes(b"x")
    other = tmp_path / "flexlink-tap-notes.txt"
    other.write_bytes(b"x")
    made = create(STREAMS, directory=str(tmp_path))
    assert not stale.exists() and live.exists() and other.exists()
    assert made.name.startswith(f"flexlink-tap-{os.getpid()}-")


def test_a_new_template_goes_with_the_records_after_it_and_old_ones_are_kept_a_while(path):
    with Tap(path) as writer, Tap(path) as reader:
        js, rd = writer.streams["/joint_states"], reader.streams["/joint_states"]
        js.begin(b"first", 1)
        js.write(0, WALL, (0.0,))
        assert js.retemplate(b"second")
        js.write(1, WALL + 1, (1.0,))
        got = rd.read()
        assert got.stamp_ns.tolist() == [0, 1] and got.generation.tolist() == [1, 2]
        assert rd.template(1) == b"first" and rd.template(2) == rd.template() == b"second"
        for k in range(TEMPLATE_SLOTS):
            js.retemplate(f"t{k}".encode())
        assert rd.template(1) is None  # its slot reused by a newer generation: those records are lost
        assert not js.retemplate(b"x" * 5000)  # longer than a template slot


def test_a_reader_that_skips_passes_the_records_unread_and_counts_none_lost(path):
    with Tap(path) as writer, Tap(path) as reader:
        js, rd = _written(writer, reader, 3)
        rd.skip()
        js.write(3, WALL + 3, (3.0,))
        assert rd.read().stamp_ns.tolist() == [3] and rd.lost == 0


def test_the_newest_record_is_read_without_moving_the_reader(path):
    with Tap(path) as writer, Tap(path) as reader:
        js, rd = writer.streams["/joint_states"], reader.streams["/joint_states"]
        assert rd.newest() is None
        js.begin(b"t", 2)
        js.write(5, WALL + 5, (1.0, 2.0))
        assert rd.newest() == Record(5, WALL + 5, (1.0, 2.0))
        assert list(rd.read()) == [Record(5, WALL + 5, (1.0, 2.0))]

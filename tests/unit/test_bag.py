"""flexlink.bag's batched write: a batch of messages written with BagWriter.write_blocks makes the very bag
(the .mcap bytes and metadata.yaml) that rosbags' own per-message write makes of the same messages in
log-time order. This pins the rosbags internals write_blocks relies on (McapWriter's pending chunk, its
message index and statistics; rosbags 0.11.9)."""

from __future__ import annotations

import numpy as np

from flexlink.bag import BagWriter, Topic, open_reader

TOPICS = {"/joint_states": "sensor_msgs/msg/JointState", "/torque_command": "std_msgs/msg/Float64"}
T0 = 1_797_000_000_000_000_000  # a wall-clock time [ns]


def _blocks(rng: np.random.Generator, polls: int) -> list[list[tuple[str, np.ndarray, np.ndarray]]]:
    """Polls of two topics' CDR-like rows (random bytes: the writer does not parse them), interleaved
    times with ties across the topics, rows of two lengths on one topic (a template change)."""
    out, t = [], T0
    for k in range(polls):
        n = int(rng.integers(1, 40))
        states = t + np.sort(rng.integers(0, 20_000_000, n))
        torques = np.concatenate([states[: n // 2], t + np.sort(rng.integers(0, 20_000_000, n - n // 2))])
        width = 188 if k % 7 else 196
        out.append([("/joint_states", states, rng.integers(0, 256, (n, width), dtype=np.uint8)),
                    ("/torque_command", np.sort(torques), rng.integers(0, 256, (n, 12), dtype=np.uint8))])
        t += 20_000_000
    return out


def _write(path, polls, batched: bool) -> None:
    path.parent.mkdir()
    with BagWriter(path, [Topic(name, msgtype) for name, msgtype in TOPICS.items()]) as writer:
        for blocks in polls:
            if batched:
                writer.write_blocks(blocks)
                continue
            messages = [(int(t), topic, row.tobytes()) for topic, log, rows in blocks
                        for t, row in zip(log, rows, strict=True)]
            for t, topic, data in sorted(messages, key=lambda m: m[0]):  # stable: equal times in block order
                writer.write(topic, t, data)


def test_a_batched_write_makes_the_bag_that_per_message_writes_make(tmp_path):
    # 600 polls of up to 80 messages: several MCAP chunks (closed past 1 MiB) in both bags
    polls = _blocks(np.random.default_rng(7), 600)
    each, batched = tmp_path / "each" / "bag", tmp_path / "batched" / "bag"  # one name: metadata names it
    _write(each, polls, batched=False)
    _write(batched, polls, batched=True)
    assert (each / "bag.mcap").stat().st_size > 3 * 2**20
    assert (batched / "bag.mcap").read_bytes() == (each / "bag.mcap").read_bytes()
    assert (batched / "metadata.yaml").read_text() == (each / "metadata.yaml").read_text()
    reader = open_reader(batched)
    try:
        got = [(c.topic, t, bytes(d)) for c, t, d in reader.messages()]
    finally:
        reader.close()
    sent = sorted(((topic, int(t), row.tobytes()) for blocks in polls for topic, log, rows in blocks
                   for t, row in zip(log, rows, strict=True)), key=lambda m: m[1])
    assert sorted(got, key=lambda m: m[1]) == sent


def test_an_empty_batch_writes_nothing(tmp_path):
    with BagWriter(tmp_path / "bag", [Topic("/torque_command", TOPICS["/torque_command"])]) as writer:
        writer.write_blocks([("/torque_command", np.empty(0, np.int64), np.empty((0, 12), np.uint8))])
        assert writer.counts == {"/torque_command": 0}

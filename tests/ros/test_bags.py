"""Recording and replay with the real recorder and player; rosbags writes, mcap and rosbags read."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from foxglove_client import Client
from harness import Proc, flexlink, flexlink_path
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from flexlink.analysis import load_run
from flexlink.bag import open_reader, read_mcap, typestore
from flexlink.scene import ArmScene
from flexlink.viewer import SCENE_TOPIC

REFERENCE = Path(__file__).resolve().parents[2] / "bags" / "reference"
GRAPH = {"/joint_states", "/reference", "/eso/estimate", "/torque_command", "/controller/status", "/clock"}


def messages(bag: Path, topics: set[str]) -> dict[str, list[bytes]]:
    reader = open_reader(bag)
    try:
        out: dict[str, list[bytes]] = {t: [] for t in topics}
        conns = [c for c in reader.connections if c.topic in topics]
        if not conns:  # rosbags reads every topic when given none
            return out
        for conn, _, data in reader.messages(connections=conns):
            out[conn.topic].append(bytes(data))
        return out
    finally:
        reader.close()


def test_reference_bag_is_small_and_a_complete_rosbag2_v9_mcap():
    assert sum(f.stat().st_size for f in REFERENCE.iterdir()) < 1_000_000
    meta = yaml.safe_load((REFERENCE / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert GRAPH | {"/parameter_events", "/rosout"} <= set(topics)
    for topic in GRAPH:
        info = topics[topic]["topic_metadata"]
        assert info["serialization_format"] == "cdr"
        assert info["type_description_hash"].startswith("RIHS01_")
        assert info["offered_qos_profiles"], f"{topic}: the publishers' QoS is recorded"
    counts = {t: topics[t]["message_count"] for t in GRAPH}
    assert len(set(counts.values())) == 1, counts  # one message per sample on every loop topic: none lost
    with (REFERENCE / "reference.mcap").open("rb") as handle:
        reader = make_reader(handle)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}


def test_launch_record_counts_and_reports_no_loss(ros_env, tmp_path):
    bag = tmp_path / "run"
    done = flexlink("launch", "sim_ladrc", "--duration", "1", "--record", str(bag), env=ros_env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "missing in total: 0" in done.stderr
    assert "/joint_states                    1001 of 1001 expected, 0 missing" in done.stderr
    assert "/clock                           1001" in done.stderr  # gated on too: its first sample kept
    assert "hardware_bridge/status" not in done.stderr  # a simulation's recording lists the sim's topics
    got = messages(bag, GRAPH)
    # every sample is in the bag; state 0 may appear twice, as the plant re-sends it until the loop closes
    assert all(1001 <= len(v) <= 1002 for v in got.values()), {t: len(v) for t, v in got.items()}
    # and /rosout holds every line the plant logged, the ones before the recorder matched it included
    logged = [line.split("[plant]: ", 1)[1] for line in done.stdout.splitlines() if "[plant]: " in line]
    store = typestore()
    recorded = [m.msg for m in (store.deserialize_cdr(d, "rcl_interfaces/msg/Log")
                                for d in messages(bag, {"/rosout"})["/rosout"]) if m.name == "plant"]
    assert len(logged) >= 3 and recorded == logged


def test_a_bag_from_the_tap_decodes_to_the_bag_over_dds_of_the_same_run(ros_env, tmp_path, monkeypatch):
    """The launch's recorder takes the per-sample topics from the shared-memory tap; a second recorder of the
    same lockstep run subscribes to them over DDS (the plant counts both among its joint_states subscribers
    and the second among its /clock ones, so each hears every sample): both bags hold the same messages."""
    from flexlink.bag import SYSTEM_TOPICS, plant_topics
    from flexlink.ros.tap import RECORDED_ROLES, tapped_topics
    from flexlink.ros.tools.launcher import Launch, load_graph
    from flexlink.ros.tools.recorder import Recorder, message_class
    from flexlink.tap import TAP_ENV, create

    for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
        monkeypatch.setenv(name, ros_env[name])
    topics = {**plant_topics(True), **SYSTEM_TOPICS}
    tap = create(tapped_topics(topics, RECORDED_ROLES), directory=str(tmp_path))
    tapped = Recorder(tmp_path / "tap", topics, gate=True, tap=tap)
    dds = Recorder(tmp_path / "dds", topics, gate=True)
    try:
        with Launch(load_graph("sim_robust_adrc"), "lockstep", 1.0, observers=2, env={TAP_ENV: str(tap)},
                    clock_observers=int(dds.hears_over_dds("/clock")),
                    out=open(os.devnull, "w")) as launch:  # noqa: SIM115 - closed with the process
            assert launch.wait(timeout=300).returncode == 0
    finally:
        for recorder in (tapped, dds):
            recorder.settle()
            recorder.close()
    per_sample = {n if n.startswith("/") else f"/{n}" for n in tapped_topics(topics, RECORDED_ROLES)}
    assert per_sample == {"/joint_states", "/reference", "/eso/estimate", "/torque_command",
                          "/controller/status", "/clock"}
    a, b = messages(tmp_path / "tap", per_sample), messages(tmp_path / "dds", per_sample)
    counts = {topic: (len(a[topic]), len(b[topic])) for topic in sorted(per_sample)}
    for topic in per_sample:
        assert len(a[topic]) == len(b[topic]) >= 1001, counts
        cls = message_class(topics[topic.lstrip("/") if topic != "/clock" else topic])
        decoded = [deserialize_message(d, cls) for d in a[topic]]
        assert decoded == [deserialize_message(d, cls) for d in b[topic]], topic
    assert tapped.tap_lost() == dict.fromkeys(per_sample, 0)


def test_recorder_killed_with_sigkill_leaves_the_complete_chunks_readable(ros_env, tmp_path):
    bag = tmp_path / "killed"
    rec = Proc([flexlink_path(), "bag", "record", "--all", "-o", str(bag)], ros_env)
    run = None
    try:
        rec.wait_for_line("recording", timeout=60)
        run = Proc([flexlink_path(), "launch", "sim_robust_adrc", "--duration", "3600"], ros_env)
        # killed once the recorder has written at least two of rosbags' 1 MiB MCAP chunks (a fixed run
        # length ended, on a fast day, before the recorder had discovered the topics)
        end = time.monotonic() + 300
        while sum(f.stat().st_size for f in bag.glob("*.mcap")) < 2.5 * 2**20:
            assert time.monotonic() < end and run.popen.poll() is None, "".join(run.lines[-20:])
            time.sleep(0.05)
    finally:
        os.killpg(rec.popen.pid, signal.SIGKILL)
        rec.popen.wait(timeout=10)
        if run is not None:
            run.stop(timeout=60)
    assert not (bag / "metadata.yaml").exists()
    info = flexlink("bag", "info", str(bag), env=ros_env)
    assert info.returncode == 0, info.stderr
    assert "the recorder did not close it" in info.stdout and "complete chunks" in info.stdout
    readable = sum(1 for _ in read_mcap(next(bag.glob("*.mcap"))))
    assert readable > 10000
    fixed = tmp_path / "fixed"
    assert flexlink("bag", "info", str(bag), "--recover", str(fixed), env=ros_env).returncode == 0
    reader = open_reader(fixed)  # a properly closed bag again
    try:
        assert reader.message_count == readable
    finally:
        reader.close()


def test_play_while_recording_reproduces_payloads_and_order(ros_env, tmp_path):
    again = tmp_path / "again"
    topics = sorted(GRAPH - {"/clock"})
    # absolute names as ros2 bag record takes them, and the graph's relative ones
    names = [topics[0], *(t.lstrip("/") for t in topics[1:])]
    rec = Proc([flexlink_path(), "bag", "record", *names, "-o", str(again)], ros_env)
    try:
        rec.wait_for_line("recording", timeout=60)
        played = subprocess.run(
            [flexlink_path(), "bag", "play", str(REFERENCE), "--rate", "4", "--topics", *topics],
            env=ros_env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert played.returncode == 0, played.stderr
        # it says what it plays and what it played (no status line: not a terminal)
        said = played.stderr
        assert re.search(r"playing .*reference: \d+ messages on 5 topics, \d+\.\d s of the bag at 4x", said)
        assert re.search(r"played \d+ messages in \d+\.\d s", played.stderr) and "\033[K" not in played.stderr
        os.killpg(rec.popen.pid, signal.SIGINT)  # a clean stop closes the bag
        assert rec.finish(timeout=60) == 0
    finally:
        rec.kill()
    original, replayed = messages(REFERENCE, set(topics)), messages(again, set(topics))
    for topic in topics:
        assert replayed[topic] == original[topic], f"{topic}: payloads or order differ"


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["bag", "record", "nope", "-o", "/tmp/x"], "unknown: nope"),
        (["bag", "info", "/no/such/bag"], "no such bag"),
        (["bag", "play", "/no/such/bag"], "no such bag"),
        (["bag", "play", str(REFERENCE), "--rate", "0"], "argument --rate: must be finite and > 0"),
        (["bag", "play", str(REFERENCE), "--topics", "/nope"], "no topic"),
    ],
)
def test_bag_commands_refuse_bad_input_with_exit_2(ros_env, args, match):
    done = flexlink(*args, env=ros_env)
    assert done.returncode == 2 and match in done.stderr, done.stderr


def test_not_a_bag_is_refused(ros_env, tmp_path):
    (tmp_path / "empty").mkdir()
    done = flexlink("bag", "info", str(tmp_path / "empty"), env=ros_env)
    assert done.returncode == 2 and "not a bag" in done.stderr


def test_bag_play_with_the_live_view_serves_the_recorded_arm(ros_env):
    play = Proc(
        [flexlink_path(), "bag", "play", str(REFERENCE), "--loop", "--view", "--view-port", "0"], ros_env
    )
    try:
        url = re.search(r"live view: (ws://\S+)", play.wait_for_line("live view: ws://", timeout=120)).group(
            1
        )
        with Client(url) as client:
            client.wait_for([SCENE_TOPIC, "/joint_states"])
            client.subscribe(SCENE_TOPIC, "/joint_states")
            got = client.receive(lambda g: len(g[SCENE_TOPIC]) >= 10 and len(g["/joint_states"]) >= 300)
            decode = client.decoder(SCENE_TOPIC)
    finally:
        play.stop()
        play.kill()
    assert len(got[SCENE_TOPIC]) >= 10 and len(got["/joint_states"]) >= 300
    raw = messages(REFERENCE, {"/joint_states"})["/joint_states"]
    assert {data for _, data in got["/joint_states"]} <= set(raw)  # the recorded bytes, as recorded
    recorded = {}
    for data in raw:
        m = deserialize_message(data, JointState)
        recorded[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = m.position
    scene = ArmScene.of(load_run(REFERENCE).arm())
    for _, data in got[SCENE_TOPIC]:
        e = decode.FromString(data).entities[0]
        q = recorded[e.timestamp.seconds * 10**9 + e.timestamp.nanos]  # drawn at a recorded sample
        tip = scene.beam(q[0], np.array(q[1:]), 20.0)[-1]
        assert (e.lines[0].points[-1].x, e.lines[0].points[-1].y) == pytest.approx((tip[0], tip[1]), abs=1e-9)


def test_play_paces_on_the_recording_or_with_stamps_on_the_samples_own_time():
    # the reference bag: 3 s of a lockstep run that took 13.3 s of wall time to record
    from flexlink.ros.tools.player import STATE_TYPE, schedule

    reader = open_reader(REFERENCE)
    try:
        states = {c.id for c in reader.connections if c.msgtype == STATE_TYPE}
        by_log = list(schedule(reader.messages(), None))
        by_stamps = list(schedule(reader.messages(), states))
    finally:
        reader.close()
    log_span = by_log[-1][1] - by_log[0][1]
    assert by_log[-1][3] == log_span and log_span > 10e9  # the recording's pace
    # with stamps: the states' own time (3 s of simulated time), every other message at its state's
    state_times = [at for conn, _, _, at in by_stamps if conn.id in states]
    assert state_times[0] == 0 and state_times[-1] == by_stamps[-1][3] == 3_000_000_000
    assert all(b - a in (0, 1_000_000) for a, b in zip(state_times, state_times[1:], strict=False))
    assert [m[:3] for m in by_stamps] == [m[:3] for m in by_log]  # the same messages, in the same order


def test_play_with_stamps_needs_the_states(ros_env):
    done = flexlink("bag", "play", str(REFERENCE), "--stamps", "--topics", "/reference", env=ros_env)
    assert done.returncode == 2 and "--stamps paces on the states' stamps" in done.stderr, done.stderr

"""plant node: topics, stamps, start-up and stall reports, lockstep and realtime timing, bad torque and
payload changes."""

from __future__ import annotations

import math
import time
from dataclasses import asdict

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flexlink.model.arm import TABLE_I
from flexlink.model.plant import Plant
from flexlink.ros.convert import to_ns
from flexlink.ros.qos import CLOCK_QOS, CONTROL_QOS, SUMMARY_QOS
from flexlink_msgs.msg import ControllerStatus
from flexlink_sim.plant_node import PlantNode


class FakeController:
    """Answers each joint_states with ``policy(k)`` on torque_command (None: no answer) and, with
    ``status``, a controller/status stamped like the state."""

    def __init__(self, ros, policy, status: bool = False) -> None:
        self.policy, self.status, self.answered = policy, status, 0
        self.states: list[JointState] = []
        self.cmd = ros.publisher(Float64, "torque_command")
        self.stat = ros.publisher(ControllerStatus, "controller/status") if status else None
        ros.helper.create_subscription(JointState, "joint_states", self._on, CONTROL_QOS)

    def _on(self, msg: JointState) -> None:
        self.states.append(msg)
        tau = self.policy(len(self.states) - 1)
        if tau is None:
            return
        self.answered += 1
        self.cmd.publish(Float64(data=tau))
        if self.stat is not None:
            self.stat.publish(ControllerStatus(header=msg.header, law="fake", tau=tau))


def test_lockstep_contract_topics_stamps_clock_and_final_summary(ros):
    clock = ros.recorder(Clock, "/clock", qos=CLOCK_QOS)
    summary = ros.recorder(DiagnosticArray, "diagnostics", qos=SUMMARY_QOS)
    fake = FakeController(ros, lambda k: 0.1)
    plant = ros.node(PlantNode, duration=0.02, min_subscribers=1)
    ros.wait_for(plant.done.done, what="the end of the run")
    assert plant.done.result() == 0
    types = dict(plant.get_publisher_names_and_types_by_node("plant", "/"))
    assert types["/joint_states"] == ["sensor_msgs/msg/JointState"]
    assert types["/clock"] == ["rosgraph_msgs/msg/Clock"]
    subs = dict(plant.get_subscriber_names_and_types_by_node("plant", "/"))
    assert subs["/torque_command"] == ["std_msgs/msg/Float64"]
    assert subs["/controller/status"] == ["flexlink_msgs/msg/ControllerStatus"]
    states = fake.states
    assert len(states) == 21  # t = 0, 1 ms, ..., 20 ms: the final state is published, then the plant ends
    assert [to_ns(s.header.stamp) for s in states] == [k * 1_000_000 for k in range(21)]
    ros.wait_for(lambda: len(clock) >= 21, what="21 clock ticks")
    assert [to_ns(c.clock) for c in clock.snapshot()] == [k * 1_000_000 for k in range(21)]
    assert all(s.name == ["hub", "mode1", "mode2"] and len(s.position) == len(s.velocity) == 3
               for s in states)
    assert [list(s.effort) for s in states[:2]] == [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]
    twin = Plant(TABLE_I)
    for _ in range(20):
        twin.advance(0.1)
    np.testing.assert_array_equal(states[-1].position, twin.q)
    report = ros.wait_for(summary.snapshot, what="the diagnostics summary")[0].status[0]
    values = {kv.key: kv.value for kv in report.values}
    assert values["steps"] == "20" and values["rejected_torques"] == "0" and values["mode"] == "lockstep"
    # the arm the run started with, which an analysis draws the arm's scene from (RunData.arm)
    assert {k: float(values[f"arm.{k}"]) for k in asdict(TABLE_I)} == asdict(TABLE_I)


class Console:
    """The plant's console log lines (the node's stderr, captured by pytest), read as they come."""

    def __init__(self, capfd) -> None:
        self.capfd, self.lines = capfd, []

    def find(self, text: str) -> tuple[float, str] | None:
        self.lines += self.capfd.readouterr().err.splitlines()
        for line in self.lines:  # "[WARN] [1797225204.873107624] [plant]: message"
            if "[plant]:" in line and text in line:
                return float(line.split("] [", 2)[1]), line
        return None


def test_time_does_not_start_before_the_graph_is_connected_and_says_what_is_missing(ros, capfd):
    # read on the console: /rosout to an in-process subscriber was seen to miss every one of these lines
    console = Console(capfd)
    states = ros.recorder(JointState, "joint_states")
    started = time.time()
    # one joint_states subscriber (the recorder), none on /clock and no command publisher
    ros.node(PlantNode, min_subscribers=2, min_clock_subscribers=1)
    stamp, line = ros.wait_for(lambda: console.find("waiting for the graph"), what="the report")
    assert stamp - started < 5.0  # the plant says it within 5 s (its log time)
    assert "joint_states has 1 of 2 subscribers matched" in line
    assert "/clock has 0 of 1 subscribers matched" in line
    assert "torque_command has no publisher matched" in line
    assert len(states) == 0


def test_a_stalled_step_reports_within_5_s_which_input_it_waits_for(ros, capfd):
    console = Console(capfd)  # see the test above: the console, not an in-process /rosout subscriber
    fake = FakeController(ros, lambda k: 0.0 if k < 3 else None)
    ros.node(PlantNode, min_subscribers=1)
    ros.wait_for(lambda: len(fake.states) == 4, what="state 3")
    stalled = time.time()
    stamp, line = ros.wait_for(lambda: console.find("waiting for torque_command"), what="the report")
    assert stamp - stalled < 5.0  # said by the plant within 5 s (its log time)
    assert "for t=0.003 s (publisher matched, no message" in line
    ros.helper.destroy_publisher(fake.cmd)
    _, line = ros.wait_for(lambda: console.find("no publisher matched"), what="the second report")
    assert "waiting for torque_command for t=0.003 s (no publisher matched" in line


def test_state_0_is_repeated_until_the_loop_closes(ros):
    """A command lost at start-up (here: withheld) does not deadlock: state 0 comes again, same payload."""
    fake = FakeController(ros, lambda k: None if k == 0 else 0.0)
    plant = ros.node(PlantNode, min_subscribers=1, duration=0.005)
    ros.wait_for(plant.done.done, what="the end of the run")
    stamps = [to_ns(s.header.stamp) for s in fake.states]
    assert stamps == [0, 0, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 5_000_000]
    assert fake.states[0] == fake.states[1]


def test_bad_torque_commands_apply_zero_torque_and_are_counted(ros):
    commands = [math.nan, 1e6, -math.inf, 20.0, 0.5]  # max_abs_torque 100 N m, torque_limit 10 N m
    fake = FakeController(ros, lambda k: commands[k] if k < len(commands) else 0.0)
    plant = ros.node(PlantNode, min_subscribers=1, duration=0.006)
    ros.wait_for(plant.done.done, what="the end of the run")
    applied = [s.effort[0] for s in fake.states[1:6]]
    assert applied == [0.0, 0.0, 0.0, 10.0, 0.5]
    assert plant.stats["rejected_torques"] == 3
    twin = Plant(TABLE_I)
    for tau in applied:
        twin.advance(tau)
    np.testing.assert_array_equal(fake.states[5].position, twin.q)
    assert all(np.isfinite(s.position).all() for s in fake.states)


def test_a_flood_of_bad_torque_commands_is_counted_and_said_once_a_second(ros):
    # a throttled rclpy log call costs ~0.4 ms even when it prints nothing: a 1 kHz flood on
    # torque_command cost the realtime loop 0.019 of its deadlines while each refusal made one
    plant = ros.node(PlantNode, min_subscribers=1)
    said = []
    plant._torque_refusals._say = said.append
    for _ in range(1000):
        assert plant._admit(math.nan) == 0.0
    assert plant.stats["rejected_torques"] == 1000 and plant._torque_refusals.count == 1000
    assert len(said) == 1 and "rejected torque_command" in said[0] and "nan is non-finite" in said[0]


def test_payload_changes_at_run_time_through_the_parameter_service(ros):
    FakeController(ros, lambda k: 0.0)
    plant = ros.node(PlantNode, min_subscribers=1)
    assert ros.set_param("plant", "Mc", 0.5).successful
    assert plant.plant.model.params.Mc == 0.5
    refused = ros.set_param("plant", "Mc", -1.0)
    assert not refused.successful and "Mc" in refused.reason
    refused = ros.set_param("plant", "I_M", 0.03)
    assert not refused.successful and "read-only" in refused.reason
    assert plant.plant.model.params.Mc == 0.5 and plant.plant.model.params.I_M == 0.02
    assert ros.get_param("plant", "Mc") == 0.5


def test_realtime_counts_missed_deadlines_and_measures_latency(ros):
    """Only state 0 is answered: every later state misses its deadline; the run still ends on time."""
    fake = FakeController(ros, lambda k: 0.0 if k == 0 else None, status=True)
    plant = ros.node(PlantNode, min_subscribers=1, mode="realtime", duration=0.2)
    ros.wait_for(plant.done.done, what="the end of the realtime run")
    s = plant.summary()
    assert s["steps"] == 200 and s["sim_time"] == pytest.approx(0.2)
    assert s["deadline_misses"] == s["samples"] - 1
    assert s["samples"] - 1 + s["overruns"] == 200
    assert 0.2 <= s["wall_time"] < 5.0
    stamps = [to_ns(m.header.stamp) * 1e-9 for m in fake.states]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert abs(stamps[0] - time.time()) < 60.0  # realtime stamps are system time, as on the hardware


@pytest.mark.parametrize("timeout", [0.05, 0.0])
def test_realtime_a_command_older_than_the_timeout_gives_way_to_the_motor_brake(ros, timeout):
    """The controller answers states 0-4 with 0.5 N m, then falls silent for the rest of the 0.5 s run:
    after command_timeout the hub gets -motor_brake * dq_r (the rig at 0 V); with 0 it keeps the command."""
    fake = FakeController(ros, lambda k: 0.5 if k < 5 else None)
    plant = ros.node(PlantNode, min_subscribers=1, mode="realtime", h=0.01, duration=0.5,
                     command_timeout=timeout)
    ros.wait_for(plant.done.done, what="the end of the realtime run")
    s, states = plant.summary(), fake.states
    last = states[-1]
    assert fake.answered == 5
    if timeout:
        assert s["command_timeouts"] >= 1  # 1 on an idle machine; a starved one can also time out in 0-4
        # the brake of each period from the hub speed at its start: the previous sample's, where no
        # overrun lies between (stamps one h apart)
        pairs = [(a, b) for a, b in zip(states[-10:], states[-9:], strict=False)
                 if abs(to_ns(b.header.stamp) - to_ns(a.header.stamp) - 10_000_000) < 2_000_000]
        assert pairs and all(b.effort[0] == -plant.p["motor_brake"] * a.velocity[0] for a, b in pairs)
    else:
        assert s["command_timeouts"] == 0 and last.effort[0] == 0.5


def test_realtime_with_an_answering_controller_meets_its_deadlines(ros):
    """A 50 Hz plant (h = 20 ms) leaves an in-process echo ample time, even on a loaded machine."""
    FakeController(ros, lambda k: 0.0, status=True)
    plant = ros.node(PlantNode, min_subscribers=1, mode="realtime", h=0.02, duration=0.4)
    ros.wait_for(plant.done.done, what="the end of the realtime run")
    s = plant.summary()
    assert s["samples"] - 1 + s["overruns"] == 20
    assert s["deadline_misses"] <= 2
    assert plant.latencies.count >= s["samples"] - s["deadline_misses"]
    assert 0.0 < s["latency_ms_p50"] < 1e3


def test_encoder_counts_quantise_the_published_hub_angle_as_the_batch_loop_does(ros):
    from flexlink.sim import run as batch_run

    step = 2 * math.pi / 4096
    out = ros.lockstep(0.3, plant={"encoder_counts": 4096}, controller={"law": "ladrc"})
    hub = np.array([m.position[0] for m in out["joint_states"]])
    assert np.allclose(hub / step, np.round(hub / step), atol=1e-9)  # every reading is a whole count
    batch = batch_run("ladrc", duration=0.3, encoder_counts=4096)
    np.testing.assert_allclose([m.data for m in out["torque_command"]], batch.tau, rtol=0, atol=1e-12)


def test_draws_of_a_run_without_end_are_the_streams_in_order_and_only_one_block_is_kept():
    from flexlink.model.draws import UnitNormals

    seed, block = 7, UnitNormals.BLOCK
    draws = UnitNormals(seed, None)
    ks = [*range(0, 3 * block, 37), 5 * block + 1, 5 * block + 2]  # a jump: blocks 3 and 4 passed over
    got = [(draws.disturbance(k), draws.noise(k)) for k in ks]
    gens = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]
    want = [g.standard_normal(6 * block) for g in gens]
    assert got == [(want[0][k], want[1][k]) for k in ks]
    assert all(len(v) == block for v in draws._values)  # a 30-minute run kept 1.8 M draws per stream
    with pytest.raises(IndexError, match="before the kept block"):
        draws.noise(block)

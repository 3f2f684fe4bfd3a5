"""The virtual_robust_adrc graph end to end: hardware bridge on the virtual board + ESO + controller +
trajectory in real time, recorded, analysed; and the controller killed in the middle of the move.
The board is emulated (flexlink.hw.virtual); nothing here is a hardware test."""

from __future__ import annotations

import json
import math
import os
import signal
import time

import rclpy
import yaml
from harness import Proc, flexlink, flexlink_path, processes_on_domain
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from flexlink.bag import open_reader
from flexlink.hw.board_process import CLOSED_AT_ZERO_LINE, ZERO_VOLTS_LINE
from flexlink.ros.tools.launcher import resolve_graph
from flexlink_hw.bridge_node import BRIDGE_PARAMS
from flexlink_msgs.msg import BridgeStatus, Reference

SHIPPED = yaml.safe_load(resolve_graph("virtual_robust_adrc").read_text())
GRAPH = SHIPPED["parameters"]
BRIDGE = {s.name: s.default for s in BRIDGE_PARAMS} | GRAPH["hardware_bridge"]["ros__parameters"]
H = BRIDGE["h"]  # board period [s]
PERIOD = BRIDGE["publish_every"] * H  # control period of the graph [s]
TIMEOUT = BRIDGE["command_timeout"]


def test_the_shipped_virtual_rig_runs_at_1_khz_with_the_documented_timeout():
    assert PERIOD == H == 1e-3 and TIMEOUT == 0.01
    assert GRAPH["eso"]["ros__parameters"]["h"] == PERIOD
    # the executor thread that holds the GIL the loop thread waits for runs just below it
    # (flexlink_hw.bridge_node: what the loop thread needs)
    assert SHIPPED["containers"]["rig"]["thread_priority"] == BRIDGE["thread_priority"] - 1 == 49


def test_the_virtual_rig_tracks_the_default_move_in_real_time(ros_env, tmp_path):
    bag = tmp_path / "virtual"
    # the move: 0 -> pi/4 rad in 5 s from t0 = 3 s (the graph's trajectory), then 2 s at rest
    done = flexlink("launch", "virtual_robust_adrc", "--duration", "10", "--record", str(bag), env=ros_env,
                    timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "graph connected" in done.stdout and "armed" in done.stdout
    report = flexlink("analyze", str(bag), "--json", env=ros_env, timeout=300)
    assert report.returncode == 0, report.stderr
    q_r = json.loads(report.stdout)["runs"][0]["metrics"]["q_r"]
    # the closed loop drives the arm to the target: within a quarter of the move over the last second. How
    # well is a realtime figure, judged by `make bench` (virtual_rig_tracking_rmse: 0.38 mrad measured on a
    # day this VM held 1 kHz); on starved days it measured 40, 80 and 210 mrad RMSE here (late commands,
    # timeouts re-armed), which a test must not fail on (a machine that is slow is not a broken loop)
    assert q_r["SSE"] < 0.25 * (math.pi / 4), q_r


def _on_domain(ros_env: dict[str, str]) -> tuple[Context, Node, SingleThreadedExecutor]:
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    node = Node("test_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    return context, node, executor


def _records(bag, topic: str, msg_type: type) -> list[tuple[int, object]]:
    reader = open_reader(bag)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        messages = reader.messages(connections=conns)
        return [(t, deserialize_message(bytes(d), msg_type)) for _, t, d in messages]
    finally:
        reader.close()


def _cmdline(pid: int) -> list[bytes]:
    with open(f"/proc/{pid}/cmdline", "rb") as handle:
        return handle.read().split(b"\0")


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _kill_mid_move(ros_env, bag, *launch: str) -> Proc:
    """Launch the virtual rig recorded, wait until it is armed and the reference moves, SIGKILL the
    controller's process (the container, or the node alone with ``--layout processes``); the launcher has
    ended when this returns."""
    proc = Proc([flexlink_path(), "launch", "virtual_robust_adrc", "--record", str(bag), *launch],
                {**ros_env})
    context, probe, executor = _on_domain(ros_env)
    moving: list[float] = []
    driving: list[BridgeStatus] = []
    controller: list[int] = []  # its pid, once the rig is armed
    killed: list[BridgeStatus] = []

    def on_status(m: BridgeStatus) -> None:
        # mid-move (the reference goes at > 0.05 rad/s) with the bridge driving the motor: killed then, the
        # board (or the bridge, its controller gone) is what puts 0 V. Killed in this callback, at once: a
        # starved bridge that disarms and re-arms every few ms (a busy core) may have put 0 V itself by the
        # time the pid is looked up, and a kill at 0 V would not test the hold
        driving.append(m)
        if controller and not killed and moving and moving[-1] > 0.05 and m.armed and m.voltage_applied:
            os.kill(controller[0], signal.SIGKILL)
            killed.append(m)

    newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # the probe reads the present
    probe.create_subscription(Reference, "reference", lambda m: moving.append(m.velocity), newest)
    probe.create_subscription(BridgeStatus, "hardware_bridge/status", on_status, newest)
    try:
        proc.wait_for_line("armed", timeout=120)
        end = time.monotonic() + 120
        while not killed:
            assert time.monotonic() < end and proc.popen.poll() is None, (
                f"the bridge never drove the motor mid-move; last status {driving[-1] if driving else None}")
            if not controller:  # looked up before the kill, not between the status and the kill
                controller.extend(
                    pid for pid in processes_on_domain(ros_env["ROS_DOMAIN_ID"])
                    if b"flexlink_control/controller:controller" in _cmdline(pid)
                    or b"__node:=controller" in _cmdline(pid)
                )
                assert len(controller) <= 1, controller
            executor.spin_once(timeout_sec=1.0)
        assert proc.finish(timeout=120) == 1  # the launcher reports the dead process and stops the graph
    finally:
        executor.shutdown()
        probe.destroy_node()
        context.try_shutdown()
        proc.stop(timeout=60)  # SIGINT: the launcher stops its nodes (a no-op once it has ended)
    # the virtual board's process too: the launcher read the container's output to its end, which the
    # board process holds until it exits
    assert processes_on_domain(ros_env["ROS_DOMAIN_ID"]) == []
    return proc


def _invariant(statuses: list) -> None:
    assert any(m.voltage_applied != 0.0 for m in statuses), "the bridge drove the motor during the move"
    # never a voltage unless armed on a fresh command
    assert all(m.armed and m.command_age <= TIMEOUT for m in statuses if m.voltage_applied != 0.0)


def test_the_rig_container_sigkilled_leaves_the_board_to_put_zero_volts_at_command_expiry(ros_env, tmp_path):
    """The shipped layout: bridge and control in one container, killed together. Nothing in it can put
    0 V: the board (a process of its own, as a card) does, at the end of the last write's hold (the command
    stale, command_timeout + at most a period after it), before its watchdog would (board_watchdog).

    Or the bridge already had: killed from the status that shows it driving, the container is still
    killed some periods later (the status's delivery), and a rig starved of the CPU (a busy core: 305 of
    3618 commands in one run) disarms within those periods and writes 0 V itself. The board then says the
    link closed at 0 V, which is the same safety property met earlier."""
    bag = tmp_path / "killed"
    proc = _kill_mid_move(ros_env, bag)
    out = "".join(proc.lines)
    assert "container 'rig' (hardware_bridge, eso, controller, trajectory) died with exit code -9" in out, out
    # once in the output, and again in the launcher's last lines of the container; board time: exact
    found = set(ZERO_VOLTS_LINE.findall(out))
    if not found:
        assert CLOSED_AT_ZERO_LINE in out, out
    else:
        assert len(found) == 1, out
        ((what, ms),) = found
        assert what == "the command's hold"
        assert float(ms) <= (TIMEOUT + H) * 1e3 < BRIDGE["board_watchdog"] * 1e3
    _invariant([m for _, m in _records(bag, "/hardware_bridge/status", BridgeStatus)])


def test_killing_the_controller_mid_move_shows_zero_volts_in_the_recorded_status(ros_env, tmp_path):
    """A node per process (DDS between them): the bridge lives on and its command timeout puts 0 V."""
    bag = tmp_path / "killed"
    proc = _kill_mid_move(ros_env, bag, "--layout", "processes")
    assert "node 'controller' died with exit code -9" in "".join(proc.lines)
    statuses = [m for _, m in _records(bag, "/hardware_bridge/status", BridgeStatus)]
    _invariant(statuses)
    last_armed = max(i for i, m in enumerate(statuses) if m.armed)
    after = statuses[last_armed + 1 :]
    assert after and all(m.voltage_applied == 0.0 and not m.armed for m in after), "0 V to the last status"
    # the first status after that is the command timeout's (watchdog_expired) or, if the launcher stopped
    # the bridge first, its last one: either way within the timeout of the last command. The bridge's
    # command_age is the measure: the recorder lags under load, and a SIGKILLed controller's samples it
    # had not yet received are gone with it, so the bag's last torque_command can be a second early.
    first = after[0]
    late = (first.missed_samples - statuses[last_armed].missed_samples) * H  # samples the bridge missed
    assert first.command_age <= TIMEOUT + PERIOD + 2 * H + late, first
    log = tmp_path / "launch.log"  # the nodes' output, to see what else stopped the motor
    log.write_text("".join(proc.lines))
    # or, on a starved machine (2026-12-18: the VM 3-4x slower), the bridge's own loop stalled past the
    # card's watchdog (400 samples missed) and the card put 0 V itself: a latched fault, as on the Q8
    board = first.fault.startswith("the board watchdog expired")
    assert first.watchdog_expired or board or first is statuses[-1], f"{first}; see {log}"

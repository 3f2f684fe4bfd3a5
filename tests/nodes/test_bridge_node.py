"""hardware_bridge node with the virtual board: contract, arming, command timeout, limits and faults,
conflicts, refusals, 0 V at shutdown. The board is emulated (flexlink.hw.virtual); nothing here is a
hardware test. Every check reads the bridge's own status messages over DDS."""

from __future__ import annotations

import math
import os
import signal
import threading

import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from flexlink.hw.rig import C1_SRV02
from flexlink_hw.bridge_node import BridgeNode
from flexlink_msgs.msg import BridgeStatus

H = 1e-3  # the bridge's default sample period [s]
# command_timeout of these tests: the commands come from a Python timer in the test process, which shares
# its GIL with the in-process bridge and the recorders, and were measured 14 ms apart at times; the rule
# is the same for any timeout (the default, 10 ms, is checked in tests/unit/test_hw_safety.py)
TIMEOUT = 0.1


class Commander:
    """Publishes ``tau`` on torque_command every ``period`` s from the helper node (a controller)."""

    def __init__(self, ros, tau: float = 0.01, period: float = 0.002) -> None:
        self.tau = tau
        self.pub = ros.publisher(Float64, "torque_command")
        self._lock = threading.Lock()
        self.timer = ros.helper.create_timer(period, self._tick)

    def _tick(self) -> None:
        with self._lock:
            self.pub.publish(Float64(data=self.tau))

    def stop(self) -> None:
        with self._lock:  # after this returns, nothing more is published
            self.timer.cancel()

    def resume(self) -> None:
        self.timer.reset()


def call(ros, srv_type, name: str, request):
    client = ros.helper.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=ros.timeout), f"{name} not offered"
    future = client.call_async(request)
    ros.wait_for(future.done, what=f"the answer of {name}")
    return future.result()


def arm(ros, on: bool = True):
    return call(ros, SetBool, "hardware_bridge/arm", SetBool.Request(data=on))


def reset(ros):
    return call(ros, Trigger, "hardware_bridge/reset", Trigger.Request())


@pytest.fixture
def bridge(ros):
    """A bridge on the virtual board, its status recorder and a commander (not yet publishing)."""
    status = ros.recorder(BridgeStatus, "hardware_bridge/status")
    node = ros.node(BridgeNode, min_subscribers=0, command_timeout=TIMEOUT)
    ros.wait_for(lambda: len(status) > 10, what="bridge statuses")
    return node, status


def statuses_after(status, n: int) -> list[BridgeStatus]:
    return status.snapshot()[n:]


def wait_status(ros, status, predicate, what: str, start: int = 0) -> BridgeStatus:
    def found():
        return next((m for m in status.snapshot()[start:] if predicate(m)), None)

    return ros.wait_for(found, what=what)


def test_starts_disarmed_at_zero_volts_streaming_the_joint_states_contract(ros):
    states = ros.recorder(JointState, "joint_states")
    status = ros.recorder(BridgeStatus, "hardware_bridge/status")
    Commander(ros, tau=0.05)  # commands alone never drive the motor
    ros.node(BridgeNode, min_subscribers=0)
    ros.wait_for(lambda: len(status) > 200 and len(states) > 200, what="200 samples")
    assert all(not m.armed and m.voltage_applied == 0.0 for m in status.snapshot())
    assert all(m.command_age < 1.0 for m in status.snapshot()[-50:]), "the commands arrive"
    msg = states.snapshot()[-1]
    assert list(msg.name) == ["hub", "mode1", "mode2"]
    assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 3


def test_arming_needs_a_fresh_command_then_a_positive_voltage_increases_theta(ros, bridge):
    _, status = bridge
    refused = arm(ros)
    assert not refused.success and "no torque_command" in refused.message
    Commander(ros, tau=0.01)  # 0.08 V: the sign check of the commissioning guide
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands")
    accepted = arm(ros)
    assert accepted.success, accepted.message
    first = wait_status(ros, status, lambda m: m.armed and m.voltage_applied > 0, "a positive output")
    # V = (tau + C2 dtheta_hat) / C1: at rest the speed estimate's quantisation noise (~0.02 rad/s) moves
    # it by ~0.01 V
    assert first.voltage_applied == pytest.approx(0.01 / C1_SRV02, abs=0.02)
    n = len(status)
    moved = wait_status(ros, status, lambda m: m.encoder_counts > first.encoder_counts + 20, "theta up", n)
    # theta rose under a positive voltage: every armed status on the way drove positive (a starved CI run's
    # bridge missed 125 samples on the way and was disarmed, rightly (a late command), before the 20 counts)
    driven = [m for m in statuses_after(status, n) if m.armed and m.encoder_counts <= moved.encoder_counts]
    assert driven and all(m.voltage_applied > 0 for m in driven)


def test_command_timeout_gives_zero_volts_within_the_timeout_plus_two_samples_and_needs_rearming(ros, bridge):
    _, status = bridge
    cmd = Commander(ros, tau=0.01)
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands")
    assert arm(ros).success
    wait_status(ros, status, lambda m: m.voltage_applied > 0, "a positive output")
    cmd.stop()
    n = len(status)
    expired = wait_status(ros, status, lambda m: m.watchdog_expired, "the command timeout", n)
    after = statuses_after(status, n)
    driven = [m for m in after if m.voltage_applied != 0.0]
    # while driving, the last command was never older than the timeout; 0 V no later than 2 samples after
    assert all(m.command_age <= TIMEOUT for m in driven)
    assert expired.voltage_applied == 0.0 and not expired.armed
    assert expired.command_age <= TIMEOUT + 2 * H + expired.missed_samples * H
    cmd.resume()  # commands resume: still 0 V until the bridge is re-armed
    n = len(status)
    ros.wait_for(lambda: sum(m.command_age < TIMEOUT for m in statuses_after(status, n)) > 50,
                 what="50 samples with fresh commands")
    assert all(m.voltage_applied == 0.0 and not m.armed for m in statuses_after(status, n))
    assert arm(ros).success
    wait_status(ros, status, lambda m: m.armed and m.voltage_applied > 0, "driving after re-arming", n)


def test_with_auto_arm_an_operators_disarm_holds_until_the_operator_arms(ros):
    """auto_arm arms at the start and after a command timeout, never over an operator's disarm (issue: it
    re-armed 82 ms after `flexlink bridge disarm`)."""
    status = ros.recorder(BridgeStatus, "hardware_bridge/status")
    Commander(ros, tau=0.0)  # fresh commands that hold the arm where it is
    ros.node(BridgeNode, min_subscribers=0, command_timeout=TIMEOUT, auto_arm=True)
    wait_status(ros, status, lambda m: m.armed, "the automatic arm at the start")
    answer = arm(ros, False)
    assert answer.success and answer.message == "disarmed: 0 V"
    n = len(status)
    wait_status(ros, status, lambda m: not m.armed, "the disarm", n)
    held = len(status)
    # fresh commands all the while: 300 samples in which auto_arm would have armed at once
    ros.wait_for(lambda: sum(m.command_age < TIMEOUT for m in statuses_after(status, held)) > 300,
                 what="300 samples with fresh commands after the disarm")
    assert not any(m.armed or m.voltage_applied != 0.0 for m in statuses_after(status, held))
    assert arm(ros).success  # the operator's arm
    wait_status(ros, status, lambda m: m.armed, "armed by the operator", held)
    assert reset(ros).message == "no fault was latched"


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_command_latches_a_fault_at_zero_volts_until_reset(ros, bridge, bad):
    _, status = bridge
    cmd = Commander(ros, tau=0.01)
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands")
    assert arm(ros).success
    cmd.tau = bad
    faulted = wait_status(ros, status, lambda m: m.fault, "the fault")
    assert "non-finite torque command" in faulted.fault
    assert faulted.voltage_applied == 0.0 and not faulted.armed
    cmd.tau = 0.01
    refused = arm(ros)
    assert not refused.success and "reset it first" in refused.message
    assert reset(ros).success
    n = len(status)
    wait_status(ros, status, lambda m: not m.fault, "the fault cleared", n)
    assert all(m.voltage_applied == 0.0 for m in statuses_after(status, n)), "a reset does not re-arm"
    assert arm(ros).success


def test_hub_beyond_its_limit_latches_a_fault_and_reset_is_refused_until_it_is_back(ros, bridge):
    _, status = bridge
    assert ros.set_param("hardware_bridge", "hub_limit", 0.05).successful
    cmd = Commander(ros, tau=0.05)
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands")
    assert arm(ros).success
    faulted = wait_status(ros, status, lambda m: m.fault, "the hub-limit fault")
    assert "hub angle" in faulted.fault and "hub_limit" in faulted.fault
    assert faulted.voltage_applied == 0.0
    cmd.stop()
    refused = reset(ros)
    assert not refused.success and "cannot reset" in refused.message and "hub angle" in refused.message
    assert ros.set_param("hardware_bridge", "hub_limit", 1.6).successful  # "bring it back"
    assert reset(ros).success


def test_tip_deflection_beyond_its_limit_latches_a_fault(ros, bridge):
    _, status = bridge
    assert ros.set_param("hardware_bridge", "tip_limit", 1e-3).successful
    Commander(ros, tau=0.3)  # a sharp start bends the beam
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands")
    assert arm(ros).success
    faulted = wait_status(ros, status, lambda m: m.fault, "the tip-limit fault")
    assert "tip deflection" in faulted.fault and faulted.voltage_applied == 0.0


def test_voltage_is_clipped_at_its_limit_and_a_command_beyond_voltage_fault_is_a_fault(ros, bridge):
    _, status = bridge
    assert ros.set_param("hardware_bridge", "voltage_limit", 1.0).successful
    cmd = Commander(ros, tau=0.5)  # 3.9 V at rest: clipped to 1 V
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands")
    assert arm(ros).success
    clipped = wait_status(ros, status, lambda m: m.saturated, "a clipped output")
    assert clipped.voltage_command > 1.0
    assert clipped.voltage_applied == pytest.approx(1.0, abs=20 / 2**16)
    cmd.tau = 5.0  # 39 V: beyond the DAC range, a unit or gain error
    faulted = wait_status(ros, status, lambda m: m.fault, "the voltage fault")
    assert "voltage_fault" in faulted.fault and faulted.voltage_applied == 0.0


def test_two_publishers_on_torque_command_refuse_arming(ros, bridge):
    node, status = bridge
    Commander(ros)
    second = ros.helper.create_publisher(Float64, "torque_command", 10)
    ros.wait_for(lambda: node._cmd_sub.get_publisher_count() == 2, what="both publishers matched")
    refused = arm(ros)
    assert not refused.success and "command conflict" in refused.message and "2 publishers" in refused.message
    ros.helper.destroy_publisher(second)


def test_a_second_torque_command_publisher_while_armed_disarms(ros, bridge):
    node, status = bridge
    Commander(ros)
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands")
    assert arm(ros).success
    wait_status(ros, status, lambda m: m.armed, "armed")
    n = len(status)
    ros.helper.create_publisher(Float64, "torque_command", 10)
    disarmed = wait_status(ros, status, lambda m: not m.armed, "disarmed by the conflict", n)
    assert disarmed.voltage_applied == 0.0 and not disarmed.fault


def test_refuses_bad_limits_at_run_time_with_a_reason_and_keeps_the_old_ones(ros, bridge):
    result = ros.set_param("hardware_bridge", "voltage_fault", 2.0)  # below voltage_limit = 6 V
    assert not result.successful and "voltage_fault" in result.reason and "voltage_limit" in result.reason
    assert ros.get_param("hardware_bridge", "voltage_fault") == 10.0
    assert not ros.set_param("hardware_bridge", "command_timeout", -0.01).successful
    assert not ros.set_param("hardware_bridge", "encoder_sign", 0).successful
    assert ros.get_param("hardware_bridge", "command_timeout") == TIMEOUT  # unchanged


@pytest.mark.parametrize(
    ("args", "text"),
    [
        (["-p", "mode:=lockstep"], "real time only"),
        (["-p", "board:=quanser", "-p", "auto_arm:=true"], "auto_arm: only with board:=virtual"),
        (["-p", "voltage_limit:=12.0"], "voltage_limit"),
    ],
)
def test_refused_start_up_parameters_exit_2_with_the_reason(ros, args, text):
    proc = ros.start("flexlink_hw", "hardware_bridge", *args)
    assert proc.finish() == 2
    assert text in "".join(proc.lines)


def test_quanser_board_without_the_hil_library_exits_1_saying_what_is_missing(ros):
    proc = ros.start("flexlink_hw", "hardware_bridge", "-p", "board:=quanser")
    assert proc.finish() == 1
    out = "".join(proc.lines)
    assert "quanser.hardware" in out and "board:=virtual" in out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_bridge_with_a_last_status_at_zero_volts(ros, sig):
    status = ros.recorder(BridgeStatus, "hardware_bridge/status")
    Commander(ros, tau=0.01)
    proc = ros.start("flexlink_hw", "hardware_bridge", "-p", "min_subscribers:=0", "-p",
                     f"command_timeout:={TIMEOUT}")
    ros.wait_for(lambda: len(status) > 10 and status.snapshot()[-1].command_age < TIMEOUT,
                 what="statuses with fresh commands")
    assert arm(ros).success
    wait_status(ros, status, lambda m: m.armed and m.voltage_applied > 0, "a driven output")
    proc.popen.send_signal(sig)
    assert proc.finish() == 0, "".join(proc.lines)
    last = ros.wait_for(lambda: (m := status.snapshot()[-1]) and not m.armed and m, what="the final status")
    assert last.voltage_applied == 0.0
    assert "run summary" in "".join(proc.lines)


def test_a_failure_after_0_v_on_the_way_out_still_ends_the_node_with_exit_1(ros, monkeypatch):
    # the stop's reporting (last status, run summary) failing must not leave the node waiting for ever
    def broken(self) -> dict:
        raise RuntimeError("summary broken")

    monkeypatch.setattr(BridgeNode, "summary", broken)
    node = ros.node(BridgeNode, min_subscribers=0)
    node.stop()
    ros.wait_for(node.done.done, what="the node's end")
    assert node.done.result() == 1


class _Said:
    """A node's log that notes which thread said each line and passes it on."""

    def __init__(self, logger) -> None:
        self._logger = logger
        self.lines: list[tuple[str, str]] = []

    def _note(self, text: str) -> None:
        self.lines.append((threading.current_thread().name, text))

    def info(self, text: str, **kwargs) -> None:
        self._note(text)
        self._logger.info(text, **kwargs)

    def warning(self, text: str, **kwargs) -> None:
        self._note(text)
        self._logger.warning(text, **kwargs)

    def error(self, text: str, **kwargs) -> None:
        self._note(text)
        self._logger.error(text, **kwargs)


def test_the_loop_thread_says_nothing_itself_and_takes_the_gil_back_within_a_tenth_of_a_period(ros):
    """What the loop thread needs (flexlink_hw.bridge_node): its state changes (armed, a command timeout,
    a fault) are said by the executor's thread, and the switch interval is at most h / 10 while the bridge
    runs (the process's own again once it is destroyed)."""
    import sys

    before = sys.getswitchinterval()
    status = ros.recorder(BridgeStatus, "hardware_bridge/status")
    node = ros.make(BridgeNode, min_subscribers=0, command_timeout=TIMEOUT)
    said = node.log = _Said(node.log)
    ros.add(node)
    assert sys.getswitchinterval() <= 0.1 * H
    cmd = Commander(ros, tau=0.01)
    ros.wait_for(lambda: status.snapshot() and status.snapshot()[-1].command_age < TIMEOUT,
                 what="fresh commands")
    assert arm(ros).success
    wait_status(ros, status, lambda m: m.voltage_applied > 0, "a positive output")
    cmd.stop()
    n = len(status)
    wait_status(ros, status, lambda m: m.watchdog_expired, "the command timeout", n)
    cmd.resume()
    ros.wait_for(lambda: status.snapshot()[-1].command_age < TIMEOUT, what="fresh commands again")
    assert arm(ros).success
    cmd.tau = math.nan
    wait_status(ros, status, lambda m: m.fault, "the fault", n)
    lines = ros.wait_for(lambda: [x for x in said.lines if x[1].startswith("fault:")] and said.lines,
                         what="the fault said")
    changes = [(who, text) for who, text in lines if text == "armed" or text.startswith(("no torque_command",
                                                                                        "fault:"))]
    assert [text.split(" ")[0] for _, text in changes] == ["armed", "no", "armed", "fault:"], lines
    assert {who for who, _ in changes} == {"spin-hardware_bridge"}, changes
    ros.remove(node)
    assert sys.getswitchinterval() == before


def _fifo_permitted() -> bool:
    try:
        pid = os.fork()
    except OSError:
        return False
    if pid == 0:  # the child tries, so this process's policy is left alone
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os._exit(0)
        except OSError:
            os._exit(1)
    return os.waitpid(pid, 0)[1] == 0


def test_run_alone_its_executor_thread_runs_at_fifo_just_below_the_loop_thread(ros):
    """What the loop thread needs (flexlink_hw.bridge_node): in a process of its own (`ros2 run`, `--layout
    processes`) the executor thread, which holds the GIL the loop thread takes back after every blocking call,
    is SCHED_FIFO one below the loop thread, as the shipped rig container sets it; where the machine refuses
    SCHED_FIFO, one warning says so."""
    status = ros.recorder(BridgeStatus, "hardware_bridge/status")
    proc = ros.start("flexlink_hw", "hardware_bridge", "-p", "min_subscribers:=0",
                     "-p", "thread_priority:=30")
    ros.wait_for(lambda: len(status) > 10, what="bridge statuses")
    pid = proc.popen.pid
    if not _fifo_permitted():
        proc.wait_for_line("real-time settings not applied")
        assert "thread_priority 29 (SCHED_FIFO)" in "".join(proc.lines)
        return
    tasks = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    policies = {t: (os.sched_getscheduler(t), os.sched_getparam(t).sched_priority) for t in tasks}
    assert policies[pid] == (os.SCHED_FIFO, 29), policies  # the main thread: the executor's
    assert list(policies.values()).count((os.SCHED_FIFO, 30)) == 1, policies  # the loop thread
    assert proc.stop() == 0


def _shared_memory_maps(pid: int) -> list[str]:
    """Fast DDS shared-memory segments and port locks (fastrtps_*, fast_datasharing*) mapped into ``pid``."""
    with open(f"/proc/{pid}/maps") as f:
        return sorted({line.split()[-1] for line in f if "/dev/shm/fast" in line})


def test_its_process_talks_dds_over_udp_only_and_still_meets_localhost_participants(ros):
    """No write that waits for another process (flexlink.ros.transport): under the tests' LOCALHOST range,
    where rmw_fastrtps adds shared memory itself, the bridge's process maps no Fast DDS shared memory, and
    its topics reach this (shared-memory) process and its parameter service answers it. A node without
    DDS_UDP_ONLY, run the same way, does map it: the check sees what it looks for."""
    status = ros.recorder(BridgeStatus, "hardware_bridge/status")
    proc = ros.start("flexlink_hw", "hardware_bridge", "-p", "min_subscribers:=0")
    ros.wait_for(lambda: len(status) > 10, what="bridge statuses over UDP")
    assert _shared_memory_maps(proc.popen.pid) == []
    assert ros.get_param("hardware_bridge", "min_subscribers") == 0
    trajectory = ros.start("flexlink_control", "trajectory")
    ros.wait_for(lambda: _shared_memory_maps(trajectory.popen.pid), what="the trajectory's shared memory")
    assert proc.stop() == 0 and trajectory.stop() == 0

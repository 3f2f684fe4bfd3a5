"""Two hosts: the hardware bridge (virtual board) in one network namespace, the control nodes in another,
joined by a veth pair, as a rig PC and a control PC on one Ethernet link (issue 10 item 3). DDS discovers
across the link (multicast on the subnet); Fast DDS's shared-memory transport is turned off
(FASTDDS_BUILTIN_TRANSPORTS=UDPv4) so that, as between two machines, every sample crosses the link. The link
is cut: the bridge must reach 0 V within command_timeout + 2 samples and stay at 0 V while the link is
down; restored, the virtual board's auto_arm arms again. Needs root (network namespaces); skipped, saying
so, where they cannot be made."""

from __future__ import annotations

import subprocess
import time
import uuid

import pytest
from graphrun import bridge_statuses
from harness import Proc, flexlink_path

COMMAND_TIMEOUT_MS = 10.0  # the bridge's documented default (flexlink_hw)
SETTLE_NS = 500_000_000  # commands sent before the cut that a starved bridge may still take


def ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True)


@pytest.fixture
def two_hosts():
    tag = uuid.uuid4().hex[:6]
    a, b = f"flrig{tag}", f"flctl{tag}"
    made = ip("netns", "add", a)
    if made.returncode != 0:
        pytest.skip(f"network namespaces not permitted here: {made.stderr.strip()}")
    ip("netns", "add", b)
    try:
        for cmd in (("link", "add", f"va{tag}", "type", "veth", "peer", "name", f"vb{tag}"),
                    ("link", "set", f"va{tag}", "netns", a), ("link", "set", f"vb{tag}", "netns", b),
                    ("-n", a, "addr", "add", "10.77.0.1/24", "dev", f"va{tag}"),
                    ("-n", b, "addr", "add", "10.77.0.2/24", "dev", f"vb{tag}"),
                    ("-n", a, "link", "set", f"va{tag}", "up"), ("-n", b, "link", "set", f"vb{tag}", "up"),
                    ("-n", a, "link", "set", "lo", "up"), ("-n", b, "link", "set", "lo", "up")):
            done = ip(*cmd)
            assert done.returncode == 0, f"ip {' '.join(cmd)}: {done.stderr}"
        yield a, b, f"va{tag}"
    finally:
        ip("netns", "del", a)
        ip("netns", "del", b)


def test_bridge_and_control_on_two_hosts_survive_a_cut_link(two_hosts, ros_env, tmp_path):
    rig, ctl, link = two_hosts
    env = {**ros_env, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    bag = tmp_path / "rig"
    launch = [flexlink_path(), "launch", "virtual_robust_adrc"]
    bridge = Proc(["ip", "netns", "exec", rig, *launch, "--only", "hardware_bridge", "--record", str(bag)],
                  env)
    control = Proc(["ip", "netns", "exec", ctl, *launch, "--only", "eso,controller,trajectory"], env)
    try:
        bridge.wait_for_line("graph connected", timeout=120)  # discovered across the link
        time.sleep(5.0)  # the fault's schedule: into the move (t0 = 3 s), armed
        cut = time.time_ns()
        assert ip("-n", rig, "link", "set", link, "down").returncode == 0
        time.sleep(2.0)  # the link stays down this long
        restored = time.time_ns()
        assert ip("-n", rig, "link", "set", link, "up").returncode == 0
        time.sleep(5.0)  # and up again this long
    finally:
        bridge.stop(timeout=30)
        control.stop(timeout=30)
    st = bridge_statuses(bag)
    # the control host's topics reach the rig side's recording over DDS (this host's tap has none of them)
    from flexlink.bag import open_reader

    reader = open_reader(bag)
    try:
        counts = {c.topic: c.msgcount for c in reader.connections}
    finally:
        reader.close()
    assert all(counts.get(t, 0) > 1000 for t in ("/torque_command", "/reference", "/eso/estimate")), counts
    stamp = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in st]
    before = [m for m, t in zip(st, stamp, strict=True) if t < cut]
    assert any(m.armed and m.voltage_applied != 0.0 for m in before), "the loop never closed across the link"
    # the bridge stops on its own once the link is down: its last armed sample before the restore comes within
    # SETTLE of the cut (commands that crossed before the cut can still be taken late by a starved bridge; on
    # such a machine a command timeout may also have tripped it already before the cut)
    armed = [i for i in range(len(st)) if stamp[i] < restored and st[i].armed]
    last = armed[-1]
    assert stamp[last] < cut + SETTLE_NS, (
        f"still armed {(stamp[last] - cut) * 1e-9:.2f} s after the cut, with the link down")
    trip = last + 1
    assert not st[trip].armed and st[trip].voltage_applied == 0.0
    assert st[trip].command_age * 1e3 <= COMMAND_TIMEOUT_MS + 2.0
    rearm = next((i for i in range(trip, len(st)) if st[i].armed), None)
    assert rearm is not None, "not re-armed after the link came back"
    assert stamp[rearm] >= restored  # latched at 0 V for as long as the link was down
    assert all(m.voltage_applied == 0.0 for m in st[trip:rearm])
    assert any(m.armed and m.voltage_applied != 0.0 for m in st[rearm:]), "no control after the restore"
    held = st[trip:rearm]
    print(f"0 V at command age {st[trip].command_age * 1e3:.1f} ms after the cut; then {len(held)} statuses "
          f"at 0 V, {sum(not m.armed for m in held)} of them disarmed, max |V| "
          f"{max(abs(m.voltage_applied) for m in held):g}; re-armed {(stamp[rearm] - restored) * 1e-9:.2f} s "
          "after the restore")

"""Nodes never outlive their launcher, and every flexlink process obeys SIGINT whatever it inherited
(issue 10 item 1; flexlink.proc). Real `flexlink launch` processes over real DDS; waits, no sleeps."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
from harness import Proc, flexlink_path, processes_on_domain

TIMEOUT_S = 60.0


def wait_gone(did: str, timeout: float = TIMEOUT_S) -> list[int]:
    end = time.monotonic() + timeout
    while (left := processes_on_domain(did)) and time.monotonic() < end:
        time.sleep(0.02)  # polling /proc for a condition, not synchronisation
    return left


@pytest.mark.parametrize("layout", ["graph", "processes"])
def test_a_killed_launcher_takes_every_node_with_it(ros_env, layout):
    proc = Proc([flexlink_path(), "launch", "sim_robust_adrc", "--mode", "realtime", "--layout", layout],
                ros_env)
    did = ros_env["ROS_DOMAIN_ID"]
    try:
        proc.wait_for_line("loop closed: time starts", timeout=120)
        nodes = [p for p in processes_on_domain(did) if p != proc.popen.pid]
        assert len(nodes) == (1 if layout == "graph" else 4)
        os.kill(proc.popen.pid, signal.SIGKILL)  # no handler runs: only the kernel can tell the nodes
        proc.popen.wait(timeout=10)
        assert wait_gone(did) == [], "nodes outlived their launcher"
    finally:
        proc.kill()


def test_a_background_launch_with_sigint_ignored_still_stops_on_sigint(ros_env):
    # what a shell does to `flexlink launch ... &` in a script: the job starts with SIGINT ignored
    argv = [flexlink_path(), "launch", "sim_robust_adrc", "--mode", "realtime"]
    popen = subprocess.Popen(argv, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             start_new_session=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        assert popen.stdout is not None
        for line in popen.stdout:
            if "loop closed: time starts" in line:
                break
        popen.send_signal(signal.SIGINT)
        assert popen.wait(timeout=TIMEOUT_S) == 130
        assert wait_gone(ros_env["ROS_DOMAIN_ID"]) == []
    finally:
        if popen.poll() is None:
            os.killpg(popen.pid, signal.SIGKILL)

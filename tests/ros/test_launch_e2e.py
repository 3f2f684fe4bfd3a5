"""End-to-end: `flexlink launch`, `flexlink run` and `flexlink param` as a user types them, over real DDS.

Every test runs the installed `flexlink` command in subprocesses on its own ROS_DOMAIN_ID (reserved with
domain_coordinator) with localhost discovery, and waits on output or exit, never on fixed sleeps.
"""

from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from harness import Proc, flexlink, flexlink_path, processes_on_domain

from flexlink.ros.tools.launcher import resolve_graph
from flexlink.sim import run as batch_run


def test_lockstep_launch_tracks_and_matches_the_batch_simulation(ros_env):
    done = flexlink(
        "launch", "sim_robust_adrc", "--duration", "2", "--metrics", "--json", env=ros_env, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["samples"]["aligned"] == 2001  # t = 0 .. 2 s at 1 kHz, none lost
    graph = result["metrics"]["q_r"]
    assert graph["MAE"] < 2e-3  # the hub yields about 1 mrad to damp the link (kf)
    batch = batch_run("robust_adrc", duration=2.0).metrics()["q_r"]
    # same core objects in the same order: the graph reproduces the batch loop
    assert graph["MAE"] == pytest.approx(batch["MAE"], rel=1e-6, abs=1e-12)
    assert graph["RMSE"] == pytest.approx(batch["RMSE"], rel=1e-6, abs=1e-12)
    # no terminal, no status line
    assert "sim time" not in done.stderr and "\033[K" not in done.stdout + done.stderr


def in_a_terminal(argv: list[str], env: dict[str, str], timeout: float = 300.0,
                  interrupt_on: str | None = None) -> tuple[int, str]:
    """Run ``argv`` with a pseudo-terminal as its stdin, stdout and stderr: (exit code, all it wrote).
    ``interrupt_on``: a pattern; once the output holds it, SIGINT, as Ctrl-C in that terminal."""
    main, child = pty.openpty()
    proc = subprocess.Popen(argv, stdin=child, stdout=child, stderr=child, env=env, start_new_session=True)
    os.close(child)
    out = b""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if interrupt_on is not None and re.search(interrupt_on, out.decode(errors="replace")):
            os.killpg(proc.pid, signal.SIGINT)
            interrupt_on = None
        ready, _, _ = select.select([main], [], [], end - time.monotonic())
        if not ready:
            break
        try:
            data = os.read(main, 65536)
        except OSError:  # EIO: the terminal's last writer has gone
            break
        if not data:
            break
        out += data
    os.close(main)
    return proc.wait(timeout=60), out.decode(errors="replace")


def test_on_a_terminal_a_launch_shows_sim_time_rate_and_eta_without_garbling_the_log(ros_env):
    # the progress reads the plant's states from the launch's tap: no discovery to wait for, so a run of any
    # length shows them; this one is interrupted once the line has shown them (the machine's speed decides
    # only when)
    status = r"launch: sim time \d+\.\d/3600 s, \d+\.\d\dx real time, ETA \d+ s"
    code, out = in_a_terminal([flexlink_path(), "launch", "sim_robust_adrc", "--duration", "3600"], ros_env,
                              interrupt_on=status)
    assert code == 130, out[-2000:]
    assert re.search(status, out), out[-2000:]
    # every log line arrives whole: the status is erased before it, never inside it
    assert "[plant]: loop closed: time starts" in out and "flexlink launch: interrupted, nodes stopped" in out
    assert not re.search(r"[^\n]\r\033\[K\r?\n", out), "a line was erased before its end"


def test_a_dying_node_stops_the_graph_and_is_named_with_its_last_log_lines(ros_env, tmp_path):
    graph = yaml.safe_load(resolve_graph("sim_ladrc").read_text())
    graph["parameters"]["controller"]["ros__parameters"]["omega_c"] = -5.0  # refused at start-up
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(graph))
    # the shipped layout (the controller inside the sim container) and one process per node
    in_sim = "node 'controller' (container 'sim': plant, eso, controller, trajectory)"
    for layout, where in (("graph", in_sim), ("processes", "node 'controller'")):
        done = flexlink("launch", str(path), "--duration", "2", "--layout", layout, env=ros_env, timeout=300)
        assert done.returncode == 1
        assert f"{where} died with exit code 2" in done.stderr, done.stderr
        assert "omega_c" in done.stderr  # its last log lines say why
        assert processes_on_domain(ros_env["ROS_DOMAIN_ID"]) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_every_node_and_closes_the_bag(ros_env, tmp_path, sig):
    bag = tmp_path / "stopped"
    proc = Proc(
        [flexlink_path(), "launch", "sim_computed_torque", "--mode", "realtime", "--record", str(bag)],
        ros_env,
    )
    try:
        proc.wait_for_line("loop closed: time starts", timeout=120)
        assert len(processes_on_domain(ros_env["ROS_DOMAIN_ID"])) >= 2  # launcher + the sim container
        os.kill(proc.popen.pid, sig)  # the launcher only, as a terminal or supervisor would
        assert proc.finish(timeout=60) == 130
    finally:
        proc.kill()
    assert processes_on_domain(ros_env["ROS_DOMAIN_ID"]) == []
    assert (bag / "metadata.yaml").exists()  # closed properly although the run was cut short


def test_param_cli_lists_gets_sets_and_refuses_on_a_running_node(ros_env, tmp_path):
    def param(*args: str):
        # each call is a new process that must discover the node first: seconds on a loaded CI machine
        return flexlink("param", *args, "--timeout", "30", env=ros_env, timeout=120)

    argv = [flexlink_path(), "run", "flexlink_control", "controller", "--ros-args", "-p", "Ks:=0.5"]
    node = Proc(argv, ros_env)
    try:
        listed = param("list", "/controller")
        assert listed.returncode == 0, listed.stderr
        assert "  Ks\n" in listed.stdout and "  law\n" in listed.stdout
        got = param("get", "/controller", "Ks")
        assert got.stdout.strip() == "Double value is: 0.5", got.stderr  # -p at start-up reached the node
        # an integer for a double parameter, as `ros2 param set controller Ks 2` sends it
        ok = param("set", "/controller", "Ks", "2")
        assert ok.returncode == 0 and "successful" in ok.stdout, ok.stderr
        # refusals are bad input: exit 2 and the node's reason, the names it knows where a name was wrong
        refused = param("set", "/controller", "Ks", "-1")
        assert refused.returncode == 2 and "Ks" in refused.stderr and "out of range" in refused.stderr
        bad_law = param("set", "/controller", "law", "pid")
        assert bad_law.returncode == 2 and "pid" in bad_law.stderr
        typo = param("set", "/controller", "ks", "20")
        assert typo.returncode == 2 and "has no parameter 'ks' (did you mean Ks" in typo.stderr, typo.stderr
        assert param("get", "/controller", "lamda").returncode == 2
        # describe as ros2 param describe: type, range, read-only
        ks = param("describe", "/controller", "Ks").stdout
        assert "Type: double" in ks and "Min value: 0.0" in ks and "Read only" not in ks
        assert "Read only: true" in param("describe", "/controller", "h").stdout
        # dump -> a parameter file that loads back (read-only ones skipped where unchanged)
        dumped = param("dump", "/controller")
        values = yaml.safe_load(dumped.stdout)["/controller"]["ros__parameters"]
        # Ks 2.0: the integer set as a double, the refused -1 not set; dotted names nested, as ros2 does
        assert values["Ks"] == 2.0 and values["model"]["Mc"] == 0.3
        path = tmp_path / "controller.yaml"
        path.write_text(dumped.stdout.replace("Ks: 2.0", "Ks: 3.0"))
        loaded = param("load", "/controller", str(path))
        assert loaded.returncode == 0 and "Set parameter Ks successful" in loaded.stdout, loaded.stderr
        assert param("get", "/controller", "Ks").stdout.strip() == "Double value is: 3.0"
        # a bad file changes nothing: all or none
        path.write_text("/controller:\n  ros__parameters:\n    Ks: 4.0\n    lambda: -1.0\n")
        refused = param("load", "/controller", str(path))
        assert refused.returncode == 2 and "lambda" in refused.stderr and "nothing set" in refused.stderr
        assert param("get", "/controller", "Ks").stdout.strip() == "Double value is: 3.0"
        path.write_text("/controller:\n  ros__parameters:\n    Ks: 4.0\n    lamda: 20.0\n")  # misspelt
        misspelt = param("load", "/controller", str(path))
        assert misspelt.returncode == 2 and "'lamda' (did you mean lambda" in misspelt.stderr, misspelt.stderr
        assert "Traceback" not in misspelt.stderr and "nothing set" in misspelt.stderr
        path.write_text("/controller:\n  ros__parameters:\n    h: 0.002\n")
        fixed = param("load", "/controller", str(path))
        assert fixed.returncode == 2 and "read-only parameter(s) h" in fixed.stderr
    finally:
        node.kill()


def test_param_cli_refuses_a_node_that_is_not_on_the_graph_listing_those_that_are(ros_env):
    done = flexlink("param", "list", "/nobody", "--timeout", "1", env=ros_env)
    line = done.stderr.strip()
    assert done.returncode == 2 and "Traceback" not in done.stderr and len(line.splitlines()) == 1
    assert line.startswith("flexlink: error: node '/nobody' not found within 1 s; nodes:")


def _tap_of(pid: int) -> str | None:
    """The FLEXLINK_TAP a process was started with, if any."""
    try:
        environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    except OSError:
        return None
    return next((e.split(b"=", 1)[1].decode() for e in environ if e.startswith(b"FLEXLINK_TAP=")), None)


def test_a_launch_with_the_view_gives_its_processes_one_tap_and_removes_it_when_stopped(ros_env):
    launch = [flexlink_path(), "launch", "sim_robust_adrc", "--view", "--view-port", "0"]  # lockstep
    proc = Proc(launch, ros_env)
    try:
        proc.wait_for_line("loop closed: time starts", timeout=120)
        taps = [_tap_of(pid) for pid in processes_on_domain(ros_env["ROS_DOMAIN_ID"])]
        named = [t for t in taps if t is not None]
        assert len(named) == 2 and len(set(named)) == 1, taps  # the sim container and the view: the same file
        tap = Path(named[0])
        assert tap.exists() and tap.name.startswith("flexlink-tap-")
        os.kill(proc.popen.pid, signal.SIGINT)
        assert proc.finish(timeout=60) == 130
    finally:
        proc.kill()
    assert not tap.exists()  # removed with the run, however it ended

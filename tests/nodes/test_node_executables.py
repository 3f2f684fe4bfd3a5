"""The node executables as ``ros2 run`` finds and starts them: ament index, --ros-args, exit codes, and
the four processes closing the loop over DDS between processes."""

from __future__ import annotations

import os

import pytest
from rcl_interfaces.msg import ParameterType
from sensor_msgs.msg import JointState

EXECUTABLES = [("flexlink_sim", "plant"), ("flexlink_control", "eso"), ("flexlink_control", "controller"),
               ("flexlink_control", "trajectory")]


@pytest.mark.parametrize("pkg, exe", EXECUTABLES)
def test_the_ament_index_resolves_each_executable_as_ros2_run_does(ros, pkg, exe):
    path = ros.executable(pkg, exe)
    assert path.is_file() and os.access(path, os.X_OK), f"{path} missing or not executable"


def test_ros_args_set_parameters_namespace_and_params_file_and_sigint_ends_cleanly(ros, tmp_path):
    params = tmp_path / "controller.yaml"
    params.write_text("/arm1/controller:\n  ros__parameters:\n    lambda: 30\n    law: ladrc\n")
    proc = ros.start("flexlink_control", "controller", "-r", "__ns:=/arm1", "--params-file", str(params),
                     "-p", "Ks:=1")
    ros.wait_for(lambda: ("controller", "/arm1") in ros.helper.get_node_names_and_namespaces(),
             what="/arm1/controller in the graph")
    ks = ros.get_param_msg("/arm1/controller", "Ks")
    assert ks.type == ParameterType.PARAMETER_DOUBLE and ks.double_value == 1.0
    assert ros.get_param("/arm1/controller", "lambda") == 30.0
    assert ros.get_param("/arm1/controller", "law") == "ladrc"
    topics = dict(ros.helper.get_publisher_names_and_types_by_node("controller", "/arm1"))
    assert "/arm1/torque_command" in topics and "/arm1/controller/status" in topics
    assert proc.stop() == 0


def test_a_refused_start_up_value_exits_2_with_the_reason(ros):
    proc = ros.start("flexlink_control", "controller", "-p", "b_min:=60.0")
    assert proc.popen.wait(timeout=ros.timeout) == 2
    ros.wait_for(lambda: any("b_min must be <= b_max" in line for line in proc.lines), timeout=10.0,
             what="the reason on the output")


@pytest.mark.parametrize("arg, line", [
    ("Ks:=-1.0", "refused parameters: Ks: out of range Min: 0.0, Max: inf, value: -1.0\n"),
    ("lambda:=0.0", "refused parameters: lambda: must be > 0 1/s, got 0.0\n"),
])
def test_a_start_up_refusal_reads_name_reason_without_rclpys_wrapping(ros, arg, line):
    """It read "Invalid parameter value (-1) for parameter. Reason: ...: Ks"."""
    proc = ros.start("flexlink_control", "controller", "-p", arg)
    assert proc.popen.wait(timeout=ros.timeout) == 2
    ros.wait_for(lambda: line in proc.lines, timeout=10.0, what=f"{line!r} on the output")


def test_four_processes_close_the_lockstep_loop_and_the_plant_ends_the_run(ros):
    states = ros.recorder(JointState, "joint_states")
    nodes = [ros.start("flexlink_control", exe, "-p", "use_sim_time:=true")
             for exe in ("eso", "controller", "trajectory")]
    plant = ros.start("flexlink_sim", "plant", "-p", "duration:=0.3", "-p", "min_subscribers:=4")
    assert plant.popen.wait(timeout=ros.timeout * 2) == 0
    summary = plant.wait_for_line("run summary", timeout=10.0)
    assert '"steps": 300' in summary and '"rejected_torques": 0' in summary
    ros.wait_for(lambda: len(states) >= 301, what="301 states")
    for node in nodes:
        assert node.stop() == 0

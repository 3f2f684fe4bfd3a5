"""Parameters of the nodes: declared once from the core's ParamSpecs, with descriptors; start-up values
validated like run-time ones; an integer for a double is the same value."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.exceptions import InvalidParameterValueException

from flexlink.control import ESO_PARAMS
from flexlink.control.laws import LAW_PARAMS
from flexlink.errors import ParameterError
from flexlink.model.arm import ARM_PARAMS
from flexlink.trajectory import TRAJECTORY_PARAMS
from flexlink_control.controller_node import CONTROLLER_PARAMS, ControllerNode
from flexlink_control.eso_node import EsoNode
from flexlink_control.trajectory_node import TrajectoryNode
from flexlink_sim.plant_node import PLANT_PARAMS, PlantNode


def test_each_node_declares_its_core_parameter_specs_once():
    names = [s.name for s in CONTROLLER_PARAMS]
    assert len(names) == len(set(names))
    law_names = {s.name for specs in LAW_PARAMS.values() for s in specs} - {"lam"} | {"lambda"}
    node_only = {"law", "switch_samples", "rejoin_time", "stale_timeout", "h", "max_gap"}
    assert law_names | node_only | {f"model.{s.name}" for s in ARM_PARAMS} == set(names)
    plant = {s.name for s in PLANT_PARAMS}
    assert {s.name for s in ARM_PARAMS} <= plant and {"h", "seed", "mode", "duration"} <= plant


def test_descriptors_carry_description_unit_range_and_choices(ros):
    ros.node(ControllerNode)
    ks = ros.describe("controller", "Ks")
    assert "rad/s^2" in ks.description and ks.type == ParameterType.PARAMETER_DOUBLE
    assert (ks.floating_point_range[0].from_value, ks.floating_point_range[0].to_value) == (0.0, math.inf)
    lam = ros.describe("controller", "lambda")
    assert "> 0" in lam.additional_constraints and "sliding-surface" in lam.description
    law = ros.describe("controller", "law")
    assert "robust_adrc, ladrc, computed_torque" in law.additional_constraints
    modes = ros.describe("controller", "model.modes")
    assert modes.read_only and (modes.integer_range[0].from_value, modes.integer_range[0].to_value) == (1, 6)


def test_integer_start_up_values_for_doubles_are_stored_as_doubles(ros):
    ros.node(ControllerNode, Ks=2, **{"lambda": 30})
    ros.node(EsoNode, omega0=300)
    for node, name, value in (("controller", "Ks", 2.0), ("controller", "lambda", 30.0),
                              ("eso", "omega0", 300.0)):
        msg = ros.get_param_msg(node, name)
        assert msg.type == ParameterType.PARAMETER_DOUBLE and msg.double_value == value
    assert ros.set_param("controller", "Ks", 1).successful  # as `ros2 param set controller Ks 1` sends
    msg = ros.get_param_msg("controller", "Ks")
    assert msg.type == ParameterType.PARAMETER_DOUBLE and msg.double_value == 1.0


def test_an_integral_double_for_an_integer_parameter_is_accepted(ros):
    plant = ros.node(PlantNode, seed=5.0, min_subscribers=1)
    assert plant.p["seed"] == 5 and ros.get_param_msg("plant", "seed").type == ParameterType.PARAMETER_INTEGER


@pytest.mark.parametrize("cls, values, match", [
    (ControllerNode, {"b_min": 60.0}, "b_min must be <= b_max"),
    (ControllerNode, {"law": "pid"}, "'pid' is not one of"),
    (EsoNode, {"omega0": -1.0}, "omega0"),
    (PlantNode, {"mode": "fast"}, "'fast' is not one of lockstep, realtime"),
    (PlantNode, {"noise_std": math.nan}, "noise_std"),
    (TrajectoryNode, {"profile": "ramp"}, "'ramp' is not one of quintic, step, sine"),
])
def test_refused_start_up_values_fail_with_the_reason(ros, cls, values, match):
    with pytest.raises((ParameterError, InvalidParameterValueException), match=match):
        ros.node(cls, **values)


def test_start_up_only_parameters_are_read_only_at_run_time(ros):
    ros.node(PlantNode, min_subscribers=1)
    for name in ("h", "seed", "mode", "duration", "L", "modes"):
        result = ros.set_param("plant", name, ros.get_param("plant", name))
        assert not result.successful and "read-only" in result.reason, name
    ros.node(TrajectoryNode)
    assert ros.set_param("trajectory", "q1", 1.0).successful
    assert "q1" in {s.name for s in TRAJECTORY_PARAMS}
    assert {s.name for s in ESO_PARAMS} == {"omega0", "b0", "h", "observer_modes", "pull_gain"}


def test_the_parameter_tables_in_docs_nodes_md_are_current():
    path = Path(__file__).resolve().parents[2] / "tools" / "param_table.py"
    spec = importlib.util.spec_from_file_location("param_table", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(["--check"]) == 0, "run .venv/bin/python tools/param_table.py"


def test_an_unknown_start_up_parameter_is_ignored_with_a_warning_naming_it(ros):
    rosout = ros.rosout()
    ros.node(ControllerNode, lam=20.0, bogus=1)  # the ROS name is lambda
    default = next(s.default for s in LAW_PARAMS["robust_adrc"] if s.name == "lam")
    assert ros.get_param("controller", "lambda") == default  # ignored, as ROS 2 nodes do
    line = ros.wait_for(lambda: [m.msg for m in rosout.snapshot() if "ignored start-up" in m.msg],
                        what="the warning")[0]
    assert "parameter(s) bogus, lam: controller has no such parameter" in line

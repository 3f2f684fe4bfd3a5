"""Graph files and executable lookup of `flexlink launch` / `flexlink run` (no processes started here)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from flexlink.errors import ParameterError
from flexlink.ros.tools.launcher import (
    Graph,
    Launch,
    LaunchError,
    graph_parameters,
    installed_graphs,
    load_graph,
    resolve_executable,
    resolve_graph,
)

SHIPPED = ("sim_robust_adrc", "sim_ladrc", "sim_computed_torque")


def write(tmp_path: Path, data: object) -> str:
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(data) if not isinstance(data, str) else data)
    return str(path)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_graphs_are_installed_and_name_real_executables(name):
    assert name in installed_graphs()
    graph = load_graph(name)
    assert graph.plant == "plant"
    assert {n.name for n in graph.nodes} == {"plant", "eso", "controller", "trajectory"}
    assert graph.parameters["controller"]["ros__parameters"]["law"] == name.removeprefix("sim_")
    assert resolve_graph(name).parent.name == "graphs"


def test_ament_index_resolves_executables_as_ros2_run_does():
    # ros2 run: get_package_prefix(pkg) / lib / pkg / exe, executable
    from ament_index_python.packages import get_package_prefix

    for pkg, exe in (
        ("flexlink_sim", "plant"),
        ("flexlink_control", "eso"),
        ("flexlink_control", "controller"),
        ("flexlink_control", "trajectory"),
    ):
        path = resolve_executable(pkg, exe)
        assert path == Path(get_package_prefix(pkg)) / "lib" / pkg / exe
        assert os.access(path, os.X_OK)


def test_unknown_package_and_executable_are_reported():
    with pytest.raises(LaunchError, match="package 'nope' not found"):
        resolve_executable("nope", "plant")
    with pytest.raises(LaunchError, match="no executable 'nope' in package 'flexlink_sim'.*plant"):
        resolve_executable("flexlink_sim", "nope")


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ("nodes: [", "not valid YAML"),
        ({"nodes": []}, "non-empty 'nodes'"),
        ({"nodes": [{"name": "a", "package": "p"}]}, r"nodes\[0\] lacks executable"),
        ({"nodes": [{"name": "a", "package": "p", "executable": "e"}] * 2}, "unique"),
        (
            {"plant": "x", "nodes": [{"name": "a", "package": "p", "executable": "e"}]},
            "'plant: x' is not one",
        ),
        (
            {"nodes": [{"name": "a", "package": "p", "executable": "e"}], "parameters": {"a": {"Ks": 1}}},
            "params-file format",
        ),
        ({"nodes": [{"name": "a", "package": "p", "executable": "e", "container": ""}]}, "non-empty name"),
        (
            {"nodes": [{"name": "a", "package": "p", "executable": "e", "container": "c"}],
             "containers": {"d": {"thread_priority": 10}}},
            r"'containers' maps container names \(c\)",
        ),
        (
            {"nodes": [{"name": "a", "package": "p", "executable": "e", "container": "c"}],
             "containers": {"c": {"thread_priority": 100}}},
            "containers.c: thread_priority: must be <= 99",
        ),
        ({"nodes": [{"name": "a", "package": "p", "executable": "e", "container": "a"}]}, "differ from node"),
        (
            {"nodes": [{"name": "a", "package": "p", "executable": "e", "container": "c", "args": ["x"]}]},
            "cannot have 'args'",
        ),
    ],
)
def test_malformed_graphs_are_refused_with_the_reason(tmp_path, data, match):
    with pytest.raises(LaunchError, match=match):
        load_graph(write(tmp_path, data))


def test_missing_graph_lists_the_installed_ones():
    with pytest.raises(LaunchError, match="no graph named 'nope'.*sim_robust_adrc"):
        load_graph("nope")
    with pytest.raises(LaunchError, match="does not exist"):
        load_graph("/no/such/graph.yaml")


def test_timing_goes_to_the_plant_and_sim_time_to_the_others():
    graph = load_graph("sim_robust_adrc")
    lock = graph_parameters(graph, "lockstep", 3.0)
    assert lock["plant"]["ros__parameters"] == {"mode": "lockstep", "duration": 3.0, "min_subscribers": 3,
                                                "thread_priority": 50, "lock_memory": True}
    watched = graph_parameters(graph, "lockstep", 3.0, observers=1)
    assert watched["plant"]["ros__parameters"]["min_subscribers"] == 4
    # the plant waits on /clock for the observers that record it (the shipped nodes go by stamps) ...
    assert graph_parameters(graph, "lockstep", 3.0, observers=2, clock_observers=1)[
        "plant"]["ros__parameters"]["min_clock_subscribers"] == 1
    # stamp-driven nodes: the shipped graphs say use_sim_time false, which the launcher keeps ...
    assert not any(lock[n]["ros__parameters"]["use_sim_time"] for n in ("eso", "controller", "trajectory"))
    # ... and a node the graph says nothing about follows the plant's /clock in lockstep
    bare = Graph(graph.source, graph.nodes, "plant", {}, graph.modes)
    bare_lock = graph_parameters(bare, "lockstep", 1.0)
    assert all(bare_lock[n]["ros__parameters"]["use_sim_time"] for n in ("eso", "controller", "trajectory"))
    # ... and the plant waits for their /clock subscriptions too
    assert bare_lock["plant"]["ros__parameters"]["min_clock_subscribers"] == 3
    assert lock["controller"]["ros__parameters"]["law"] == "robust_adrc"
    real = graph_parameters(graph, "realtime", None)
    assert "duration" not in real["plant"]["ros__parameters"]
    assert not real["eso"]["ros__parameters"]["use_sim_time"]
    with pytest.raises(ParameterError, match="mode"):
        graph_parameters(graph, "fast", None)
    with pytest.raises(ParameterError, match="duration"):
        graph_parameters(graph, "lockstep", -1.0)


def test_containers_group_nodes_into_processes_and_layout_processes_splits_them():
    graph = load_graph("sim_robust_adrc")
    assert {n.container for n in graph.nodes} == {"sim"}
    composed = Launch(graph, "lockstep", 1.0)
    assert {name: [n.name for n in specs] for name, specs in composed.groups().items()} == {
        "sim": ["plant", "eso", "controller", "trajectory"]}
    split = Launch(graph, "lockstep", 1.0, layout="processes")
    assert list(split.groups()) == ["plant", "eso", "controller", "trajectory"]
    virtual = Launch(load_graph("virtual_robust_adrc"), "realtime", 1.0)
    assert {name: [n.name for n in specs] for name, specs in virtual.groups().items()} == {
        "rig": ["hardware_bridge", "eso", "controller", "trajectory"]}
    two_hosts = Launch(load_graph("virtual_robust_adrc"), "realtime", 1.0, only=["hardware_bridge"])
    assert {name: [n.name for n in specs] for name, specs in two_hosts.groups().items()} == {
        "rig": ["hardware_bridge"]}
    with pytest.raises(ParameterError, match="layout: 'nodes' is not one of graph, processes"):
        Launch(graph, "lockstep", 1.0, layout="nodes")


def test_every_shipped_node_is_a_component():
    from flexlink.ros.container import ComponentError, component_class

    for graph in (*SHIPPED, "virtual_robust_adrc"):
        for node in load_graph(graph).nodes:
            assert component_class(node.package, node.executable).__name__.endswith("Node")
    with pytest.raises(ComponentError, match="registers no component 'nope'.*controller, eso, trajectory"):
        component_class("flexlink_control", "nope")


def test_container_settings_reach_the_container_command_line(tmp_path):
    graph = load_graph(write(tmp_path, {
        "nodes": [{"name": "eso", "package": "flexlink_control", "executable": "eso", "container": "c"},
                  {"name": "trajectory", "package": "flexlink_control", "executable": "trajectory",
                   "container": "c"}],
        "containers": {"c": {"thread_priority": 40, "cpu_affinity": "0", "lock_memory": True}}}))
    assert graph.containers["c"].as_args() == ["--thread-priority=40", "--cpu-affinity=0", "--lock-memory"]


def test_params_files_lay_over_the_graphs_parameters_in_order_and_refuse_unknown_nodes(tmp_path):
    from flexlink.ros.tools.launcher import GraphError, with_params_files

    graph = load_graph("virtual_robust_adrc")
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    shipped = graph.parameters["controller"]["ros__parameters"]["kf"]
    first.write_text("controller:\n  ros__parameters: {kf: 20.0, Ks: 0.2}\n")
    second.write_text("controller:\n  ros__parameters: {kf: 40.0}\ntrajectory:\n  ros__parameters: {}\n")
    laid = with_params_files(graph, [first, second])
    controller = laid.parameters["controller"]["ros__parameters"]
    assert (controller["kf"], controller["Ks"]) == (40.0, 0.2)  # the later file wins, the rest is kept
    assert controller["law"] == graph.parameters["controller"]["ros__parameters"]["law"]
    assert shipped not in (20.0, 40.0) and graph.parameters["controller"]["ros__parameters"]["kf"] == shipped
    typo = tmp_path / "typo.yaml"
    typo.write_text("contoller:\n  ros__parameters: {kf: 20.0}\n")
    with pytest.raises(GraphError, match="contoller not in the graph"):
        with_params_files(graph, [typo])
    flat = tmp_path / "flat.yaml"
    flat.write_text("kf: 20.0\n")
    with pytest.raises(GraphError, match="params-file format"):
        with_params_files(graph, [flat])

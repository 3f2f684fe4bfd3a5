"""The commands against a running graph: `param`, `bridge`, `topic`, `node` (the ros2cli counterparts)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from flexlink.cli.args import gt0, positive_int
from flexlink.errors import ParameterError


def cmd_param(args: argparse.Namespace) -> int:
    from flexlink.ros.tools import param_client

    if args.action in ("get", "set", "describe") and args.name is None:
        raise ParameterError(f"param {args.action}: needs a parameter NAME")
    if args.action == "load" and args.name is None:
        raise ParameterError("param load: needs a parameter FILE (YAML, as param dump writes)")
    if args.action == "set" and args.value is None:
        raise ParameterError("param set: needs a VALUE")
    return param_client.run(args.action, args.node, args.name, args.value, args.timeout, sys.stdout)


def cmd_topic(args: argparse.Namespace) -> int:
    from flexlink.ros.tools import introspect as ti

    out, spin = sys.stdout, args.spin_time
    if args.action == "list":
        return ti.topic_list(out, args.show_types, spin)
    if args.action == "info":
        return ti.topic_info(out, args.topic, args.verbose, spin)
    if args.action == "echo":
        return ti.topic_echo(out, args.topic, args.type, args.once, args.times, args.field,
                             args.qos_reliability, args.timeout, spin)
    if args.action in ("hz", "bw"):
        ti.topic_rate(out, args.topic, args.action, args.window, args.duration, args.type,
                      args.qos_reliability, spin)
        return 0
    return ti.topic_pub(out, args.topic, args.type, args.values, args.rate, args.once, args.times,
                        args.qos_reliability, spin)


def cmd_node(args: argparse.Namespace) -> int:
    from flexlink.ros.tools import introspect as ti

    if args.action == "list":
        return ti.node_list(sys.stdout, args.spin_time)
    return ti.node_info(sys.stdout, args.node, args.spin_time)


def cmd_bridge(args: argparse.Namespace) -> int:
    from flexlink.ros.tools import bridge_client

    return bridge_client.call(args.action, args.bridge, args.timeout, sys.stdout)


def add_topic(sub: Any) -> None:
    p = sub.add_parser("topic", help="the running graph's topics, as ros2 topic (list info echo hz bw pub)")
    actions = p.add_subparsers(dest="action", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--spin-time", type=gt0, default=5.0, help="s to wait for discovery (default 5)")
    qos = argparse.ArgumentParser(add_help=False)
    qos.add_argument("--qos-reliability", choices=("reliable", "best_effort"), default="reliable")
    a = actions.add_parser("list", parents=[common], help="the topics and (-t) their types")
    a.add_argument("-t", "--show-types", action="store_true")
    a = actions.add_parser("info", parents=[common], help="type, publishers and subscriptions of a topic")
    a.add_argument("topic")
    a.add_argument("-v", "--verbose", action="store_true", help="each endpoint: node, QoS")
    a = actions.add_parser("echo", parents=[common, qos], help="print the messages as YAML")
    a.add_argument("topic")
    a.add_argument("type", nargs="?", help="pkg/msg/Name (default: the type the publishers offer)")
    a.add_argument("--once", action="store_true", help="one message, then exit")
    a.add_argument("--times", type=positive_int, default=0, help="this many messages, then exit")
    a.add_argument("--field", help="print only this field, e.g. position or header.stamp")
    a.add_argument("--timeout", type=gt0, help="with --once/--times: give up after this many s (exit 2)")
    for action, text in (("hz", "receive rate"), ("bw", "bandwidth")):
        a = actions.add_parser(action, parents=[common, qos], help=f"{text} over a window, each second")
        a.add_argument("topic")
        a.add_argument("type", nargs="?", help="pkg/msg/Name (default: the type the publishers offer)")
        a.add_argument("-w", "--window", type=positive_int, default=10000, help="messages (default 10000)")
        a.add_argument("--duration", type=gt0, help="stop after this many s and print the last figures")
    a = actions.add_parser("pub", parents=[common, qos], help="publish a message from YAML")
    a.add_argument("topic")
    a.add_argument("type", help="pkg/msg/Name, e.g. std_msgs/msg/Float64")
    a.add_argument("values", nargs="?", default="", help="YAML, e.g. '{data: 0.5}'")
    a.add_argument("-r", "--rate", type=gt0, default=1.0, help="Hz (default 1)")
    a.add_argument("-1", "--once", action="store_true", help="one message, then exit")
    a.add_argument("-t", "--times", type=positive_int, default=0, help="this many messages, then exit")
    p.set_defaults(func=cmd_topic)


def add_node(sub: Any) -> None:
    p = sub.add_parser("node", help="nodes of the running graph, as ros2 node (list, info)")
    actions = p.add_subparsers(dest="action", required=True)
    for action, text in (("list", "the nodes"), ("info", "a node's publishers, subscribers and services")):
        a = actions.add_parser(action, help=text)
        a.add_argument("--spin-time", type=gt0, default=5.0, help="s to wait for discovery (default 5)")
        if action == "info":
            a.add_argument("node", help="node name, e.g. /controller")
    p.set_defaults(func=cmd_node)


def add_param(sub: Any) -> None:
    p = sub.add_parser("param", help="list, get, set, describe, dump, load parameters, as ros2 param")
    p.add_argument("action", choices=("list", "get", "set", "describe", "dump", "load"))
    p.add_argument("node", help="node name, e.g. /controller")
    p.add_argument("name", nargs="?", help="the parameter (get, set, describe) or the file (load)")
    p.add_argument("value", nargs="?", help="parsed as YAML, as ros2 param set does (1 int, 1.0 double)")
    p.add_argument("--timeout", type=gt0, default=5.0, help="seconds to wait for the node (default 5)")
    p.set_defaults(func=cmd_param)


def add_bridge(sub: Any) -> None:
    p = sub.add_parser("bridge", help="arm, disarm or reset the hardware bridge (its services)")
    p.add_argument("action", choices=("arm", "disarm", "reset"))
    p.add_argument("--bridge", default="hardware_bridge", help="node name, e.g. /arm1/hardware_bridge")
    p.add_argument("--timeout", type=gt0, default=5.0, help="seconds to wait for the bridge (default 5)")
    p.set_defaults(func=cmd_bridge)

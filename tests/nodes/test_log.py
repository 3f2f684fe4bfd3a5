"""flexlink.ros.log.NodeLog: the rclpy 7.1 logging calls it relies on, pinned (the record reaches /rosout
and the console with the node's name, severity and caller, as the node's rclpy logger's would) and its
throttle (a throttled call hands nothing to rcutils)."""

from __future__ import annotations

import inspect

from rcl_interfaces.msg import Log
from rclpy.node import Node

from flexlink.ros.log import NodeLog


def test_a_record_reaches_rosout_with_the_nodes_name_severity_and_call_site(ros, capfd):
    node = ros.add(Node("logging_node", namespace="/rig", context=ros.context))
    rosout = ros.rosout()
    log = NodeLog(node)
    assert log.name == node.get_logger().name == "rig.logging_node"
    ros.wait_for(lambda: node.count_subscribers("/rosout") >= 1, what="the helper's /rosout subscription")

    line = inspect.currentframe().f_lineno + 1  # the warning's line
    assert log.warning("the loop is late")
    assert log.error("0 V")
    assert log.info("armed")

    def ours() -> list[Log]:
        return [m for m in rosout.snapshot() if m.name == "rig.logging_node"]

    ros.wait_for(lambda: len(ours()) == 3, what="the three records on /rosout")
    warn, err, info = ours()
    assert (warn.level, err.level, info.level) == (Log.WARN, Log.ERROR, Log.INFO)
    assert (warn.msg, err.msg, info.msg) == ("the loop is late", "0 V", "armed")
    assert warn.function == "test_a_record_reaches_rosout_with_the_nodes_name_severity_and_call_site"
    assert warn.file.endswith("test_log.py")
    assert (warn.line, err.line, info.line) == (line, line + 1, line + 2)
    assert "[WARN]" in capfd.readouterr().err  # and on the console, through rcutils' output handler


def test_a_throttled_call_site_speaks_once_per_period_and_a_disabled_severity_not_at_all(ros):
    node = ros.add(Node("throttled_node", context=ros.context))
    log = NodeLog(node)
    said = [log.warning(f"late {k}", throttle=3600.0) for k in range(5)]
    assert said == [True, False, False, False, False] and log.calls == 1
    assert log.warning("another call site", throttle=3600.0) and log.calls == 2  # its own period
    assert not log.debug("not enabled at INFO") and log.calls == 2

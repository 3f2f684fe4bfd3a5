"""Player: republishes a bag's serialized messages with their recorded spacing (what `ros2 bag play` does).

Messages go out as the CDR bytes that were recorded (no deserialization), on publishers with each topic's
recorded QoS where the bag has one (reliable, volatile otherwise). Pacing follows the bag's receive
timestamps divided by ``rate`` on a steady clock, or with ``stamps`` on the samples' own time: the header
stamps of the states (sensor_msgs/JointState), every other message going out with the newest state before
it (a lockstep run recorded at 3x real time replays its 10 s of simulated time in 10 s, not 3.6);
``--clock`` publishes the bag time on /clock before each message so nodes with use_sim_time follow the
replay.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from flexlink.bag import open_reader
from flexlink.errors import ParameterError
from flexlink.progress import StatusLine, eta_text
from flexlink.ros.convert import raw_stamp_ns
from flexlink.ros.qos import CLOCK_QOS, reliable
from flexlink.ros.tools.recorder import message_class

if TYPE_CHECKING:
    from flexlink.ros.tools.view import LiveView

PLAY_QOS = reliable(1000)
STATE_TYPE = "sensor_msgs/msg/JointState"  # the samples whose stamps --stamps paces on
STATUS_EVERY = 500  # messages between redraws of the terminal's status line
MATCH_TIMEOUT = 5.0  # s to wait for subscribers before the first message (a recorder starting up)


def play(
    bag: str | Path,
    rate: float = 1.0,
    topics: list[str] | None = None,
    start: float = 0.0,
    loop: bool = False,
    clock: bool = False,
    view: LiveView | None = None,
    stamps: bool = False,
) -> int:
    """Play ``bag``; returns an exit code (0 done, 130 interrupted). ``view`` (a LiveView that does not
    subscribe) is handed every message as it goes out; ``stamps`` paces on the states' stamps."""
    if not rate > 0:
        raise ParameterError(f"--rate must be > 0, got {rate!r}")
    if not start >= 0:
        raise ParameterError(f"--start must be >= 0 s, got {start!r}")
    reader = open_reader(bag)
    rclpy.init()
    node = Node("flexlink_player")
    status = StatusLine("bag play")
    try:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        missing = sorted(set(topics or ()) - {c.topic for c in connections})
        if missing:
            raise ParameterError(
                f"{bag}: no topic(s) {', '.join(missing)} in the bag "
                f"(has {', '.join(sorted(c.topic for c in reader.connections))})"
            )
        states = {c.id for c in connections if c.msgtype == STATE_TYPE}
        if stamps and not states:
            raise ParameterError(f"{bag}: --stamps paces on the states' stamps, and no {STATE_TYPE} topic is "
                                 "played")
        publishers = {
            c.id: node.create_publisher(message_class(c.msgtype), c.topic, PLAY_QOS) for c in connections
        }
        clock_pub = node.create_publisher(Clock, "/clock", CLOCK_QOS) if clock else None
        _wait_for_subscribers(node, publishers.values())
        first = reader.start_time + int(start * 1e9)
        span = (reader.end_time - first) * 1e-9
        total = sum(c.msgcount for c in connections)
        print(f"playing {bag}: {total} messages on {len(connections)} topics, {span:.1f} s of the bag at "
              f"{rate:g}x" + (", looping (Ctrl-C stops)" if loop else ""), file=sys.stderr, flush=True)
        sent, began = 0, time.monotonic()
        while True:
            origin = None
            messages = reader.messages(connections=connections, start=first)
            for conn, stamp, data, offset in schedule(messages, states if stamps else None):
                if origin is None:
                    origin = time.monotonic()
                elif status.active and sent % STATUS_EVERY == 0:
                    status.show(f"bag time {eta_text((stamp - first) * 1e-9, span, rate)}")
                sent += 1
                delay = origin + offset * 1e-9 / rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)  # pacing to the recorded spacing, not synchronisation
                if clock_pub is not None:
                    clock_pub.publish(Clock(clock=_time(stamp)))
                publishers[conn.id].publish(data)
                if view is not None:
                    view.feed(conn.topic, data)
            if not loop:
                break
        for pub in publishers.values():
            pub.wait_for_all_acked()
        status.clear()
        print(f"played {sent} messages in {time.monotonic() - began:.1f} s", file=sys.stderr)
        return 0
    except KeyboardInterrupt:
        status.clear()
        return 130
    finally:
        reader.close()
        node.destroy_node()
        rclpy.try_shutdown()


def schedule(messages: Iterable[tuple], states: set[int] | None) -> Iterator[tuple]:
    """(connection, log stamp, data, when [ns from the first]) of each of a reader's ``messages``: when by
    the log stamps, or, with ``states`` (the ids of the connections whose stamps pace), by the newest state's
    header stamp (a message before the first state goes at once)."""
    origin = None
    paced = None
    for conn, stamp, data in messages:
        if states is None:
            at = stamp
        else:
            if conn.id in states:
                paced = raw_stamp_ns(data)
            at = paced
        if origin is None and at is not None:
            origin = at
        yield conn, stamp, data, 0 if at is None or origin is None else at - origin


def _wait_for_subscribers(node: Node, publishers: object) -> None:
    end = time.monotonic() + MATCH_TIMEOUT
    while time.monotonic() < end and not all(p.get_subscription_count() > 0 for p in publishers):  # type: ignore[attr-defined]
        time.sleep(0.05)  # discovery has no event to wait on; playing to nobody is allowed after the timeout


def _time(ns: int) -> object:
    from builtin_interfaces.msg import Time

    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

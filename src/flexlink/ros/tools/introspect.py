"""`flexlink topic list|info|echo|hz|bw|pub` and `flexlink node list|info`: the ros2cli counterparts.

ros2cli is not installable here (issue 12); these work over the real graph with any message type the
environment has, flexlink's own included. One short-lived node on a context of its own (as `flexlink param`)
and the lean executor. Discovery has no "done" event: a command polls the graph until the names it needs
appear or ``spin_time`` passes (ros2cli's ``--spin-time`` has the same role without a daemon). A command
that lists the whole graph (``topic list``, ``node list``) first listens for one DDS announcement period
(``ANNOUNCE_PERIOD``): a participant whose first exchange with ours was missed announces itself again within
it. Here (Fast DDS) a new participant's first exchange is often not answered: in 40 fresh processes, quiet and
with a busy core, about half found the sim container's nodes only from its periodic announcement, up to 3.1 s
after they started listening.

- ``echo`` prints each message as YAML followed by ``---``, as `ros2 topic echo` (``--field a.b`` one field,
  ``--once``, ``--times N``); arrays as lists, bytes as integers.
- ``hz`` and ``bw`` time the receive times of raw (undecoded) messages, so the tool keeps up with 1 kHz:
  `ros2 topic hz`'s statistics (average rate, min, max, std dev of the intervals over the last ``window``
  messages), printed once a second, and at the end when ``duration`` is given.
- ``pub`` fills a message from YAML (``'{data: 0.5}'``) and publishes it ``--once``, ``--times N`` or at
  ``--rate`` until stopped.

Errors (exit 2): an unknown topic (with the topics that exist), a type that cannot be imported, a topic
published with several types (name them, and ask for one), a field that the message does not have.
"""

from __future__ import annotations

import array
import importlib
import math
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TextIO

import numpy as np
import rclpy
import yaml
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from flexlink.errors import InputError
from flexlink.ros.convert import MessageError, raw_stamp_ns
from flexlink.ros.executor import LeanExecutor

SPIN_TIME = 5.0  # s: how long discovery may take before a name is declared unknown (2 s missed a busy graph)
# s: every participant re-announces itself to all it knows and to the multicast port this often (Fast DDS's
# leaseDuration_announcementperiod default; the rmw here), and a margin for a loaded machine to handle it and
# the node names that follow it (0.5 s missed 1 in 20 lists with a busy core)
ANNOUNCE_PERIOD, ANNOUNCE_MARGIN = 3.0, 1.0
NODES_QUIET = 0.5  # s without a change before a list heard for an announcement period is complete
ENDPOINTS_QUIET = 2.0  # s without a change before a found node's endpoints are complete


class IntrospectError(InputError):
    """Bad input to a topic or node command; the message says what and why (exit 2)."""


def message_type(name: str) -> type:
    """The message class of 'pkg/msg/Name' (or 'pkg/Name')."""
    parts = name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise IntrospectError(f"message type {name!r}: expected pkg/msg/Name, e.g. std_msgs/msg/Float64")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        raise IntrospectError(f"message type {name!r} is not installed in this environment") from None


def to_plain(msg: Any) -> Any:
    """A message as plain Python (dicts in field order, lists), what YAML and JSON print."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: to_plain(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (np.ndarray, array.array)):  # rclpy: numpy arrays (fixed) and array.array (sequences)
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [to_plain(x) for x in msg]
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if isinstance(msg, np.generic):
        return msg.item()
    return msg


def to_yaml(msg: Any, field: str | None = None) -> str:
    value = to_plain(msg)
    if field:
        for part in field.split("."):
            if not isinstance(value, dict) or part not in value:
                known = ", ".join(value) if isinstance(value, dict) else "(not a message)"
                raise IntrospectError(
                    f"--field {field}: {type(msg).__name__} has no field {part!r}; fields: {known}"
                )
            value = value[part]
    text = yaml.safe_dump(value, default_flow_style=False, sort_keys=False, allow_unicode=True)
    return text[:-4] if text.endswith("\n...\n") else text  # a bare scalar's document end marker


def fill(msg: Any, values: Any, path: str = "") -> Any:
    """Set the fields of ``msg`` from a YAML mapping, as `ros2 topic pub` does; unknown fields refused."""
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise IntrospectError(f"{path or 'the message'}: expected a mapping of fields, got {values!r}")
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        if name not in fields:
            raise IntrospectError(
                f"{path + name}: {type(msg).__name__} has no field {name!r}; fields: {', '.join(fields)}"
            )
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types"):
            fill(current, value, f"{path}{name}.")
            continue
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise IntrospectError(f"{path + name}: cannot take {value!r} ({fields[name]}): {exc}") from None
    return msg


def qos(reliability: str, depth: int = 100) -> QoSProfile:
    policy = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
    return QoSProfile(depth=depth, reliability=policy[reliability])


class Interval:
    """`ros2 topic hz` / `bw` statistics over the last ``window`` receive times (and message sizes)."""

    def __init__(self, window: int) -> None:
        self.times: deque[float] = deque(maxlen=window + 1)
        self.sizes: deque[int] = deque(maxlen=window)
        self.count = 0

    def add(self, t: float, size: int = 0) -> None:
        self.times.append(t)
        self.sizes.append(size)
        self.count += 1

    def rate(self) -> dict[str, float] | None:
        if len(self.times) < 2:
            return None
        d = np.diff(np.asarray(self.times))
        return {
            "rate": 1.0 / float(d.mean()),
            "min": float(d.min()),
            "max": float(d.max()),
            "std": float(d.std()),
            "window": len(d),
        }

    def bandwidth(self) -> dict[str, float] | None:
        if len(self.times) < 2:
            return None
        span = self.times[-1] - self.times[0]
        sizes = np.asarray(self.sizes)
        return {
            "bytes_per_s": float(sizes[1:].sum()) / span if span > 0 else math.inf,
            "mean": float(sizes.mean()),
            "min": float(sizes.min()),
            "max": float(sizes.max()),
            "window": len(sizes),
        }


def rate_text(s: dict[str, float]) -> str:
    return (
        f"average rate: {s['rate']:.3f}\n\tmin: {s['min']:.3f}s max: {s['max']:.3f}s std dev: "
        f"{s['std']:.5f}s window: {s['window']}"
    )


def bandwidth_text(s: dict[str, float]) -> str:
    def unit(b: float) -> str:
        for name, size in (("MB", 1e6), ("KB", 1e3)):
            if b >= size:
                return f"{b / size:.2f} {name}"
        return f"{b:.0f} B"

    return (
        f"{unit(s['bytes_per_s'])}/s from {s['window']} messages\n\tMessage size mean: {unit(s['mean'])} "
        f"min: {unit(s['min'])} max: {unit(s['max'])}"
    )


class Graph:
    """A node on its own context for looking at the graph (see the module docstring)."""

    def __init__(self, spin_time: float = SPIN_TIME) -> None:
        self.spin_time = spin_time
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("flexlink_introspect", context=self.context, start_parameter_services=False)
        self.executor = LeanExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.listening_since = time.monotonic()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def until(self, found: Callable[[], Any], seconds: float | None = None) -> Any:
        """Poll the graph until ``found()`` is truthy or the spin time passed; its last value."""
        end = time.monotonic() + (self.spin_time if seconds is None else seconds)
        while not (value := found()) and time.monotonic() < end:
            self.spin_for(0.05)
        return value

    # --- topics ---------------------------------------------------------------------------------------
    def topics(self) -> dict[str, list[str]]:
        return {
            name: types for name, types in self.node.get_topic_names_and_types() if not name.startswith("/_")
        }

    def settled(self, look: Callable[[], Any], quiet: float = 0.5, whole_graph: bool = False) -> Any:
        """``look()`` once discovery stopped changing it (``quiet`` s unchanged) or spin_time passed; with
        ``whole_graph``, not before every live participant has announced itself once (module docstring)."""
        end, last, since = time.monotonic() + self.spin_time, None, time.monotonic()
        heard = self.listening_since + (ANNOUNCE_PERIOD + ANNOUNCE_MARGIN if whole_graph else 0.0)
        while time.monotonic() < end:
            now = look()
            if now != last:  # endpoint infos compare by value (their repr is the object's address)
                last, since = now, time.monotonic()
            elif time.monotonic() - since > quiet and time.monotonic() >= heard:
                break
            self.spin_for(0.05)
        return last

    def settled_topics(self) -> dict[str, list[str]]:
        """The topic list: once another participant's topic is seen (our own node has /rosout and
        /parameter_events), every participant was heard from, and discovery stopped adding to it."""
        own = set(self.topics())
        self.until(lambda: set(self.topics()) - own)
        return self.settled(self.topics, quiet=1.0, whole_graph=True) or {}

    def resolve(self, topic: str) -> str:
        return self.node.resolve_topic_name(topic)

    def topic_type(self, topic: str, given: str | None = None) -> type:
        """The message class of ``topic``: ``given``, or the one type its publishers offer."""
        if given:
            return message_type(given)
        name = self.resolve(topic)
        types = self.until(lambda: self.topics().get(name)) and self.settled(
            lambda: self.topics().get(name), quiet=1.0
        )  # a second publisher's type may come later
        if not types:
            known = ", ".join(sorted(self.topics())) or "none"
            raise IntrospectError(
                f"topic {name!r} not found within {self.spin_time:g} s (give its type to wait "
                f"for it); topics: {known}"
            )
        if len(types) > 1:
            raise IntrospectError(
                f"topic {name!r} has several types ({', '.join(types)}): give the one to use"
            )
        return message_type(types[0])

    # --- nodes ----------------------------------------------------------------------------------------
    def nodes(self) -> list[str]:
        out = []
        for name, ns in self.node.get_node_names_and_namespaces():
            if name == self.node.get_name() and ns == "/":
                continue
            out.append(f"{ns.rstrip('/')}/{name}")
        return sorted(out)

    def split(self, full: str) -> tuple[str, str]:
        full = full if full.startswith("/") else "/" + full
        ns, _, name = full.rpartition("/")
        return name, ns or "/"


@contextmanager
def graph(spin_time: float = SPIN_TIME) -> Iterator[Graph]:
    g = Graph(spin_time)
    try:
        yield g
    finally:
        g.close()


# --- the commands ------------------------------------------------------------------------------------------
def topic_list(out: TextIO, show_types: bool = False, spin_time: float = SPIN_TIME) -> int:
    with graph(spin_time) as g:
        for name, types in sorted(g.settled_topics().items()):
            print(f"{name} [{', '.join(types)}]" if show_types else name, file=out)
    return 0


def topic_info(out: TextIO, topic: str, verbose: bool = False, spin_time: float = SPIN_TIME) -> int:
    with graph(spin_time) as g:
        name = g.resolve(topic)
        types = g.until(lambda: g.topics().get(name))
        if not types:
            raise IntrospectError(
                f"topic {name!r} not found within {spin_time:g} s; topics: "
                f"{', '.join(sorted(g.topics())) or 'none'}"
            )
        pubs, subs = g.settled(
            lambda: (g.node.get_publishers_info_by_topic(name), g.node.get_subscriptions_info_by_topic(name))
        )
        print(f"Type: {', '.join(types)}", file=out)
        for label, infos in (("Publisher", pubs), ("Subscription", subs)):
            print(f"{label} count: {len(infos)}", file=out)
            if verbose:
                for i in infos:
                    q = i.qos_profile
                    print(
                        f"  Node name: {i.node_name}\n  Node namespace: {i.node_namespace}\n"
                        f"  Topic type: {i.topic_type}\n  Endpoint type: {i.endpoint_type.name}\n"
                        f"  QoS profile: {q.reliability.name}, {q.durability.name}, {q.history.name} "
                        f"depth {q.depth}",
                        file=out,
                    )
    return 0


def topic_echo(
    out: TextIO,
    topic: str,
    msgtype: str | None = None,
    once: bool = False,
    times: int = 0,
    field: str | None = None,
    reliability: str = "reliable",
    timeout: float | None = None,
    spin_time: float = SPIN_TIME,
) -> int:
    limit = 1 if once else times
    with graph(spin_time) as g:
        cls = g.topic_type(topic, msgtype)
        if field:
            to_yaml(cls(), field)  # a field the type lacks is refused here, not in the callback
        got: list[Any] = []

        def on(msg: Any) -> None:
            print(to_yaml(msg, field) + "---", file=out, flush=True)
            got.append(None)

        g.node.create_subscription(cls, topic, on, qos(reliability))
        end = math.inf if timeout is None else time.monotonic() + timeout
        while (not limit or len(got) < limit) and time.monotonic() < end:
            g.executor.spin_once(timeout_sec=0.05)
        if limit and len(got) < limit:
            raise IntrospectError(f"{g.resolve(topic)}: {len(got)} of {limit} messages within {timeout:g} s")
    return 0


def topic_rate(
    out: TextIO,
    topic: str,
    what: str = "hz",
    window: int = 10000,
    duration: float | None = None,
    msgtype: str | None = None,
    reliability: str = "reliable",
    spin_time: float = SPIN_TIME,
    report: Callable[[dict], None] | None = None,
) -> dict[str, float] | None:
    """`topic hz` / `topic bw`: statistics once a second until ``duration`` (None: until interrupted).
    ``report`` gets the last statistics with the message count and the header stamps of the first and
    last message (None for a type without a header)."""
    with graph(spin_time) as g:
        cls = g.topic_type(topic, msgtype)
        stats = Interval(window)
        ends: dict[str, bytes] = {}  # the first and the last message received

        def received(data: bytes) -> None:
            stats.add(time.monotonic(), len(data))
            ends.setdefault("first", data)
            ends["last"] = data

        g.node.create_subscription(cls, topic, received, qos(reliability, 1000), raw=True)
        calc = stats.rate if what == "hz" else stats.bandwidth
        text = rate_text if what == "hz" else bandwidth_text
        start = time.monotonic()
        next_print = start + 1.0
        last = None
        try:
            while duration is None or time.monotonic() - start < duration:
                g.executor.spin_once(timeout_sec=0.05)
                if time.monotonic() >= next_print:
                    next_print += 1.0
                    last = calc()
                    print(text(last) if last else "no new messages", file=out, flush=True)
        except KeyboardInterrupt:
            pass
        printed = last
        last = calc()
        if duration is not None and last != printed:  # not what the last second printed already
            print(
                text(last) if last else f"{g.resolve(topic)}: fewer than two messages in {duration:g} s",
                file=out,
                flush=True,
            )
        if report is not None and last is not None:  # with the stamps of the first and last, if stamped
            report({**last, "count": stats.count, "stamps_ns": _stamps([ends["first"], ends["last"]])})
        return last


def _stamps(messages: Sequence[bytes]) -> list[int] | None:
    try:
        return [raw_stamp_ns(m) for m in messages]
    except MessageError:
        return None


def topic_pub(
    out: TextIO,
    topic: str,
    msgtype: str,
    values: str = "",
    rate: float = 1.0,
    once: bool = False,
    times: int = 0,
    reliability: str = "reliable",
    wait: float = SPIN_TIME,
) -> int:
    cls = message_type(msgtype)
    try:
        data = yaml.safe_load(values) if values else None
    except yaml.YAMLError as exc:
        raise IntrospectError(f"values {values!r} are not YAML: {exc}") from None
    msg = fill(cls(), data)
    limit = 1 if once else times
    if rate <= 0 or not math.isfinite(rate):
        raise IntrospectError(f"--rate: must be > 0 Hz, got {rate:g}")
    with graph(wait) as g:
        pub = g.node.create_publisher(cls, topic, qos(reliability))
        g.until(lambda: pub.get_subscription_count() > 0)  # ros2 topic pub waits for matching too
        print(f"publisher: beginning loop\npublishing #1: {to_plain(msg)}", file=out, flush=True)
        sent, start = 0, time.monotonic()
        try:
            while not limit or sent < limit:
                pub.publish(msg)
                sent += 1
                if limit and sent >= limit:
                    break
                g.spin_for(max(0.0, start + sent / rate - time.monotonic()))
        except KeyboardInterrupt:
            pass
        if reliability == "reliable":
            pub.wait_for_all_acked(Duration(seconds=1.0))
    return 0


def node_list(out: TextIO, spin_time: float = SPIN_TIME) -> int:
    with graph(spin_time) as g:
        g.until(g.nodes)  # the first one, then the list settles
        for name in g.settled(g.nodes, quiet=NODES_QUIET, whole_graph=True):
            print(name, file=out)
    return 0


def node_info(out: TextIO, full: str, spin_time: float = SPIN_TIME) -> int:
    with graph(spin_time) as g:
        name, ns = g.split(full)
        if not g.until(lambda: f"{ns.rstrip('/')}/{name}" in g.nodes()):
            raise IntrospectError(
                f"node {full!r} not found within {spin_time:g} s; nodes: {', '.join(g.nodes()) or 'none'}"
            )
        sections: Sequence[tuple[str, Callable]] = (
            ("Subscribers", g.node.get_subscriber_names_and_types_by_node),
            ("Publishers", g.node.get_publisher_names_and_types_by_node),
            ("Service Servers", g.node.get_service_names_and_types_by_node),
            ("Service Clients", g.node.get_client_names_and_types_by_node),
        )

        def endpoints() -> list[list[tuple[str, list[str]]]]:
            return [sorted(query(name, ns)) for _, query in sections]

        # its endpoints arrive after it, not all in one discovery message (a CI run printed the controller's
        # subscribers and no publishers 0.3 s after the node was seen): the first, then until they settle
        g.until(lambda: any(endpoints()))
        found = g.settled(endpoints, quiet=ENDPOINTS_QUIET) or endpoints()
        print(f"{ns.rstrip('/')}/{name}", file=out)
        for (title, _), entries in zip(sections, found, strict=True):
            print(f"  {title}:", file=out)
            for topic, types in entries:
                print(f"    {topic}: {', '.join(types)}", file=out)
    return 0

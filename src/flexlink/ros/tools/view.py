"""Live view: the graph's topics and a 3D scene of the arm served over the Foxglove WebSocket protocol.

`flexlink view`, `flexlink launch ... --view` and `flexlink bag play BAG --view`. A foxglove-sdk WebSocket
server (loopback by default) advertises one channel per ROS topic, carrying the CDR bytes as received
(message encoding ``cdr``, schema the ``ros2msg`` definition from the bag typestore, as Foxglove's own ROS
bridge serves them: the app decodes them), plus :data:`flexlink.viewer.SCENE_TOPIC`, the arm drawn from
joint_states and reference (flexlink.scene, flexlink.viewer) at most ``scene_rate`` frames per second of
sample time. The loop's topics go out whole; only the scene is decimated, and joint_states is decoded only
for the frames drawn.

The arm's geometry (L, rc and the mode shapes, which depend on the payload) is the plant's: the view asks
the plant's get_parameters service once a second until it answers (a launch starts the view before the
plant), then follows /parameter_events. Until then, and for a bag, Table I.

The view is an observer (flexlink.ros.tools.observer): a node on its own context and spin thread. It
subscribes to a ROS topic only while a Foxglove client subscribes to its channel (joint_states and reference
while one watches the scene), as Foxglove's ROS bridge does: with no client it costs the graph nothing, with
one a callback and a ``log`` per forwarded message; the sockets run on foxglove-sdk's own threads. Client
(un)subscriptions arrive on those threads and are applied in the spin thread (a guard condition).

Started by `flexlink launch --view`, the view reads the loop topics (joint_states, reference) from the
launch's sample tap (flexlink.tap) instead, polled every :data:`TAP_POLL` s: a DDS reader in another
process costs the loop's process a delivery per sample (issue 12 measured the view taking 0.26 of the
deadlines that way), the tap a record written to shared memory. A tapped stream that no client watches
(and the scene does not need) is passed over unread. The other topics are subscribed as above.
"""

from __future__ import annotations

import bisect
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import foxglove
import numpy as np
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from flexlink.bag import typestore
from flexlink.errors import ParameterError
from flexlink.model.arm import ARM_PARAMS, TABLE_I, ArmParameters
from flexlink.ros.convert import MessageError, raw_stamp_ns
from flexlink.ros.tap import TAPPED_ROLES, TapReader
from flexlink.ros.tools.introspect import message_type
from flexlink.ros.tools.observer import ObserverNode
from flexlink.ros.tools.recorder import graph_role
from flexlink.scene import ArmScene
from flexlink.tap import Records
from flexlink.viewer import SCENE_RATE, SCENE_TOPIC, Throttle, scene_update
from flexlink_msgs.msg import Reference

# best effort: a viewer that falls behind drops samples, it never holds a publisher back
VIEW_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
SCENE_INPUTS = TAPPED_ROLES  # the graph roles the scene is drawn from: the loop's per-sample topics
ASK_PERIOD = 1.0  # s between asks for the plant's arm parameters until it answers
VIEW_NICE = 10  # `flexlink view` runs at this nice: behind the loop's processes when the CPU is short
# s between reads of a launch's tap: 40 samples a read, the scene 56 ms late at most with the writers'
# 16-sample batches (for eyes; a poll every 20 ms cost the view 67 ms/s instead of 50 on the 2-core VM)
TAP_POLL = 0.04
DEFAULT_PORT = 8765  # the Foxglove app's default connection (ws://localhost:8765)
ARM_NAMES = frozenset(s.name for s in ARM_PARAMS)


def ros2msg_schema(msgtype: str) -> foxglove.Schema:
    """The ``ros2msg`` schema of 'pkg/msg/Name' (its definition and its dependencies', concatenated)."""
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return foxglove.Schema(name=msgtype, encoding="ros2msg", data=text.encode())


class LiveView(ObserverNode):
    """Serves ``topics`` ({name: type}, relative names resolve in ``namespace``) and the scene until
    :meth:`close`. With ``subscribe`` False nothing is subscribed: a caller (the bag player) hands
    messages to :meth:`feed` itself. With ``tap`` (a launch's tap file, flexlink.ros.tap) the loop topics it
    carries are read from there, polled every :data:`TAP_POLL` s, and never subscribed."""

    def __init__(
        self,
        topics: Mapping[str, str],
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        magnification: float = 1.0,
        scene_rate: float = SCENE_RATE,
        namespace: str = "",
        plant: str = "plant",
        arm: ArmParameters = TABLE_I,
        subscribe: bool = True,
        tap: str | None = None,
    ) -> None:
        if not magnification > 0.0:
            raise ParameterError(f"--magnification must be > 0, got {magnification!r}")
        throttle = Throttle(scene_rate)  # checks the rate before anything starts
        context = foxglove.Context()
        self._watched: dict[str, set[int]] = {}  # channel topic -> ids of the clients subscribed to it
        try:
            server = foxglove.start_server(name="flexlink", host=host, port=port, context=context,
                                           server_listener=_Listener(self))
        except Exception as exc:  # noqa: BLE001 - foxglove raises its own error types for a busy port
            raise ParameterError(f"live view: cannot serve on {host}:{port}: {exc}") from None
        super().__init__("flexlink_view", namespace)
        self.context, self.server, self.host = context, server, host
        self.magnification = magnification
        self._throttle = throttle
        self._lock = threading.Lock()
        # before any channel exists: a client may subscribe (watch) the moment one is advertised
        self._subscribe = subscribe
        self._subscriptions: dict[str, object] = {}
        self._changed = self.node.create_guard_condition(self._reconcile)
        self._arm = arm
        self._scene = ArmScene.of(arm)
        self._reference: bytes | None = None
        self._closed = False
        self.frames = 0
        self.forwarded = 0
        self._scene_channel = foxglove.channels.SceneUpdateChannel(SCENE_TOPIC, context=self.context)
        self._channels: dict[str, foxglove.Channel] = {}
        self._roles: dict[str, str | None] = {}
        self._types: dict[str, str] = {}
        self._names: dict[str, str] = {}
        for name, msgtype in topics.items():
            resolved = self.node.resolve_topic_name(name)
            self._channels[resolved] = foxglove.Channel(
                resolved, message_encoding="cdr", schema=ros2msg_schema(msgtype), context=self.context
            )
            self._roles[resolved] = graph_role(resolved)
            self._types[resolved], self._names[resolved] = msgtype, name
        self._plant = self.node.resolve_topic_name(plant)  # the plant's full node name, as events carry it
        self._tap = TapReader(tap) if tap else None
        self._tapped: set[str] = set()
        self._references: list[tuple[int, float]] = []  # tapped (stamp, q_d) of the last poll and one before
        if self._tap is not None:
            self._tapped = self._tap.topics & set(self._channels)
            self.node.create_timer(TAP_POLL, self._poll_tap)
        if subscribe:
            self.node.create_subscription(ParameterEvent, "/parameter_events", self._on_parameters, VIEW_QOS)
            self._ask = self.node.create_client(GetParameters, f"{self._plant}/get_parameters")
            self._asking = self.node.create_timer(ASK_PERIOD, self._ask_plant)
        self.start()

    def _ask_plant(self) -> None:
        """Ask the plant for its arm once its service is up; the answer stops the asking."""
        if not self._ask.service_is_ready():
            return
        names = sorted(ARM_NAMES)
        future = self._ask.call_async(GetParameters.Request(names=names))

        def answered(f: Any) -> None:
            if f.result() is not None and self._asking is not None:
                self.node.destroy_timer(self._asking)
                self._asking = None
                self.use_arm(dict(zip(names, (parameter_value_to_python(v) for v in f.result().values),
                                      strict=True)))

        future.add_done_callback(answered)

    def watch(self, client: int, topic: str, on: bool) -> None:
        """A Foxglove client (un)subscribed to ``topic``'s channel (called on foxglove-sdk's threads)."""
        with self._lock:
            clients = self._watched.setdefault(topic, set())
            (clients.add if on else clients.discard)(client)
        if self._subscribe:
            self._changed.trigger()

    def wanted(self) -> set[str]:
        """The ROS topics the clients' subscriptions need now."""
        with self._lock:
            watched = {t for t, c in self._watched.items() if c}
        if SCENE_TOPIC in watched:
            watched |= {t for t, role in self._roles.items() if role in SCENE_INPUTS}
        return watched & set(self._channels) - self._tapped

    def _reconcile(self) -> None:
        wanted = self.wanted()
        for topic in set(self._subscriptions) - wanted:
            self.node.destroy_subscription(self._subscriptions.pop(topic))
        for topic in sorted(wanted - set(self._subscriptions)):
            forward = lambda data, t=topic: self.feed(t, data)  # noqa: E731 - one per topic
            self._subscriptions[topic] = self.node.create_subscription(
                message_type(self._types[topic]), self._names[topic], forward, VIEW_QOS, raw=True)

    @property
    def url(self) -> str:
        """Where the Foxglove app connects (Open connection > Foxglove WebSocket)."""
        return f"ws://{self.host}:{self.server.port}"

    def feed(self, topic: str, data: bytes, log_time: int | None = None) -> None:
        """Forward one message of ``topic`` (resolved name, CDR bytes); draw the scene when one is due."""
        channel = self._channels.get(topic)
        if channel is None:
            return
        now = time.time_ns() if log_time is None else log_time
        channel.log(data, log_time=now)
        self.forwarded += 1
        role = self._roles[topic]
        if role == "reference":
            self._reference = data
        elif role == "joint_states":
            self._draw(data, now)

    def _draw(self, data: bytes, log_time: int) -> None:
        try:  # the stamp straight from the CDR: the 1 kHz path decodes only the states it draws
            ns = raw_stamp_ns(data)
        except MessageError:
            return
        if not self._throttle.due(ns):
            return
        q_d = deserialize_message(self._reference, Reference).position if self._reference else None
        self._render(ns, deserialize_message(data, JointState).position, q_d, log_time)

    def _render(self, ns: int, position: Sequence[float], q_d: float | None, log_time: int) -> None:
        """One scene frame: the arm at joint positions ``position`` (q_r, q_f...) stamped ``ns``."""
        if len(position) < 1:
            return
        with self._lock:
            scene = self._scene
        q_f = list(position[1 : 1 + scene.modes])
        q_f += [0.0] * (scene.modes - len(q_f))  # a bridge measures fewer modes than the model draws
        update = scene_update(scene, ns, float(position[0]), q_f, q_d, self.magnification)
        self._scene_channel.log(update, log_time=log_time)
        self.frames += 1

    def _poll_tap(self) -> None:
        """Forward the tapped samples since the last poll to the clients watching their topics (serialized
        only then) and draw the scene frames due among them, each with the reference of its stamp; the
        streams nobody watches now are passed over unread."""
        assert self._tap is not None
        tapped = self._tap.topics & set(self._channels)
        if tapped != self._tapped:  # a writer found its messages too wide to tap: subscribe to them
            self._tapped = tapped
            self._reconcile()
        with self._lock:
            watched = {t for t, c in self._watched.items() if c}
        scene = SCENE_TOPIC in watched
        states, refs = None, None
        for topic in tapped:
            role = self._roles[topic]
            if topic not in watched and not (scene and role in SCENE_INPUTS):
                self._tap.skip(topic)
                continue
            records = self._tap.poll(topic)
            if topic in watched:
                channel, cdrs = self._channels[topic], self._tap.cdrs(topic, records)
                for wall_ns, data in zip(records.wall_ns.tolist(), cdrs, strict=True):
                    channel.log(data, log_time=wall_ns)
                self.forwarded += len(records)
            if role == "reference":
                refs = (topic, records)
            elif role == "joint_states":
                states = (topic, records)
        if scene:
            self._draw_tapped(states, refs)

    def _draw_tapped(self, states: tuple[str, Records] | None, refs: tuple[str, Records] | None) -> None:
        """The scene frames due among a poll's tapped ``states``, each with the newest reference stamped at
        or before it (from this poll, or the last one held)."""
        if refs is not None and len(refs[1]):
            topic, records = refs
            q_d = self._tap.field(topic, records, "position")
            self._references = [*self._references[-1:], *zip(records.stamp_ns.tolist(), q_d, strict=True)]
        if states is None:
            return
        topic, records = states
        due = np.array([self._throttle.due(ns) for ns in records.stamp_ns.tolist()], bool)
        if not due.any():
            return
        drawn = records.take(due)
        stamps = [ns for ns, _ in self._references]
        for ns, wall_ns, position in zip(drawn.stamp_ns.tolist(), drawn.wall_ns.tolist(),
                                         self._tap.field(topic, drawn, "position"), strict=True):
            k = bisect.bisect_right(stamps, ns) - 1
            q_d = float(self._references[max(k, 0)][1]) if self._references else None
            self._render(ns, position.tolist(), q_d, wall_ns)

    @property
    def tap_lost(self) -> int:
        """Tapped samples the view fell too far behind to read (0 without a tap)."""
        return 0 if self._tap is None else sum(self._tap.lost(t) for t in self._tapped)

    def _on_parameters(self, event: ParameterEvent) -> None:
        if event.node != self._plant:
            return
        values = {p.name: parameter_value_to_python(p.value) for p in (*event.new_parameters,
                                                                         *event.changed_parameters)}
        self.use_arm({k: v for k, v in values.items() if k in ARM_NAMES})

    def use_arm(self, values: Mapping[str, float]) -> None:
        """Draw with the plant's arm parameters ``values`` (the others unchanged); bad ones are ignored,
        with a warning, and the scene kept."""
        if not values:
            return
        try:
            arm = self._arm.replace(**values)
            scene = ArmScene.of(arm)
        except Exception as exc:  # noqa: BLE001 - a plant's odd values must not end the view
            self.node.get_logger().warning(f"plant parameters {dict(values)} not drawable, kept: {exc}")
            return
        with self._lock:
            self._arm, self._scene = arm, scene

    @property
    def arm(self) -> ArmParameters:
        with self._lock:
            return self._arm

    def close(self) -> None:
        """Stop the server and the node; idempotent."""
        if self._closed:
            return
        self._closed = True
        self.server.stop()
        self.stop()
        if self._tap is not None:
            self._tap.close()


class _Listener(foxglove.ServerListener):
    """Client subscriptions to the view's channels, handed to the view."""

    def __init__(self, view: LiveView) -> None:
        self._view = view

    def on_subscribe(self, client: object, channel: object) -> None:
        self._view.watch(client.id, channel.topic, True)  # type: ignore[attr-defined]

    def on_unsubscribe(self, client: object, channel: object) -> None:
        self._view.watch(client.id, channel.topic, False)  # type: ignore[attr-defined]

"""A Foxglove WebSocket protocol client for the live view's tests, and the decoders of what it serves.

The protocol (https://github.com/foxglove/ws-protocol, subprotocol ``foxglove.sdk.v1``): the server sends
JSON text frames ``serverInfo`` and ``advertise`` (channels: id, topic, encoding, schemaName, schema,
schemaEncoding); the client sends ``subscribe`` with its own subscription ids; message data comes as binary
frames: opcode 0x01, uint32 subscription id, uint64 log time [ns], payload (little endian). Decoding is
independent of foxglove-sdk: protobuf scenes with google.protobuf from the advertised FileDescriptorSet,
CDR with rclpy's deserializer.
"""

from __future__ import annotations

import base64
import json
import struct
import time
from collections.abc import Iterable
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


def protobuf_class(schema_name: str, descriptor_set: bytes) -> type:
    """The message class of ``schema_name`` built from a serialized FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


class Client:
    """Connected to ``url``; :attr:`channels` (topic -> advertised channel) once :meth:`wait_for` saw them."""

    def __init__(self, url: str, timeout: float = 30.0) -> None:
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout)
        self.ws = self._connection.__enter__()
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}
        self._subscribed: dict[int, str] = {}  # subscription id -> topic
        self._next = 1

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self._connection.__exit__(None, None, None)

    def _control(self, text: str) -> None:
        msg = json.loads(text)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for c in msg["channels"]:
                self.channels[c["topic"]] = c
        elif msg["op"] == "unadvertise":
            gone = set(msg["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}

    def wait_for(self, topics: Iterable[str], timeout: float = 30.0) -> None:
        """Read control messages until every topic in ``topics`` is advertised."""
        wanted = set(topics)
        end = time.monotonic() + timeout
        while not wanted <= set(self.channels):
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError(
                    f"not advertised within {timeout} s: {sorted(wanted - set(self.channels))}"
                )
            frame = self.ws.recv(timeout=left)
            if isinstance(frame, str):
                self._control(frame)

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            self._subscribed[self._next] = topic
            subs.append({"id": self._next, "channelId": self.channels[topic]["id"]})
            self._next += 1
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def unsubscribe(self, *topics: str) -> None:
        ids = [i for i, t in self._subscribed.items() if t in topics]
        for i in ids:
            del self._subscribed[i]
        self.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": ids}))

    def receive(self, until: Any, timeout: float = 60.0) -> dict[str, list[tuple[int, bytes]]]:
        """Message data per topic, (log time, payload), until ``until(received)`` is true or ``timeout`` s."""
        got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in self._subscribed.values()}
        end = time.monotonic() + timeout
        while not until(got):
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                frame = self.ws.recv(timeout=left)
            except (TimeoutError, ConnectionClosed):
                break  # what came so far: the server may end with the run
            if isinstance(frame, str):
                self._control(frame)
                continue
            op, sub, log_time = _HEADER.unpack_from(frame)
            if op == MESSAGE_DATA and sub in self._subscribed:
                got[self._subscribed[sub]].append((log_time, bytes(frame[_HEADER.size :])))
        return got

    def decoder(self, topic: str) -> type:
        """The protobuf class of a protobuf channel (the schema is base64 in the advertisement)."""
        c = self.channels[topic]
        assert c["encoding"] == "protobuf" and c["schemaEncoding"] == "protobuf", c
        return protobuf_class(c["schemaName"], base64.b64decode(c["schema"]))

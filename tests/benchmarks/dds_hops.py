"""Baseline for loop_latency_p99_vs_dds: three raw DDS hops between two rclpy processes, no control code.

The hops use the loop's own message types and QoS: A -> B JointState, B -> A EsoEstimate, A -> B Float64,
like plant -> eso -> controller -> plant (which spans three processes). A sends at 1 kHz from a wall timer,
stamping CLOCK_MONOTONIC (one clock for every process on the machine); B records now - t0 when the third hop
arrives. Run as ``python dds_hops.py echo`` in one process and ``python dds_hops.py ping N`` in another; the
ping side prints one JSON line with the latency percentiles. Both spin flexlink's LeanExecutor, as the graph
does (rclpy's SingleThreadedExecutor cannot keep up with a 1 kHz timer here: p99 over 100 ms).
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flexlink.ros.executor import LeanExecutor
from flexlink.ros.qos import CONTROL_QOS
from flexlink_msgs.msg import EsoEstimate


class Echo(Node):
    """Hop 2: JointState -> EsoEstimate carrying t0; hop 3 arrives as Float64 and is timed here."""

    def __init__(self) -> None:
        super().__init__("dds_echo")
        self.pub = self.create_publisher(EsoEstimate, "hop2", CONTROL_QOS)
        self.done = self.create_publisher(Float64, "latency", CONTROL_QOS)
        self.create_subscription(JointState, "hop1", self.on_hop1, CONTROL_QOS)
        self.create_subscription(Float64, "hop3", self.on_hop3, CONTROL_QOS)

    def on_hop1(self, msg: JointState) -> None:
        self.pub.publish(EsoEstimate(x1_hat=msg.position[0]))

    def on_hop3(self, msg: Float64) -> None:
        self.done.publish(Float64(data=time.monotonic() - msg.data))


class Ping(Node):
    """Hop 1 at 1 kHz and hop 3 on the echo's reply; collects the latencies the echo reports back."""

    def __init__(self, samples: int) -> None:
        super().__init__("dds_ping")
        self.samples = samples
        self.latencies: list[float] = []
        self.pub1 = self.create_publisher(JointState, "hop1", CONTROL_QOS)
        self.pub3 = self.create_publisher(Float64, "hop3", CONTROL_QOS)
        self.create_subscription(EsoEstimate, "hop2", self.on_hop2, CONTROL_QOS)
        self.create_subscription(Float64, "latency", self.on_latency, CONTROL_QOS)
        self.sent = 0
        self.timer = self.create_timer(1e-3, self.tick)

    def ready(self) -> bool:
        return self.pub1.get_subscription_count() > 0 and self.pub3.get_subscription_count() > 0

    def tick(self) -> None:
        if not self.ready() or self.sent >= self.samples:
            return
        self.sent += 1
        self.pub1.publish(JointState(name=["hub"], position=[time.monotonic()]))

    def on_hop2(self, msg: EsoEstimate) -> None:
        self.pub3.publish(Float64(data=msg.x1_hat))

    def on_latency(self, msg: Float64) -> None:
        self.latencies.append(msg.data)


def main(argv: list[str]) -> int:
    rclpy.init()
    try:
        executor = LeanExecutor()  # what the graph's processes spin: the baseline measures DDS, not rclpy
        if argv[0] == "echo":
            executor.add_node(Echo())
            executor.spin()
            return 0
        node = Ping(int(argv[1]))
        executor.add_node(node)
        deadline = time.monotonic() + 60.0 + node.samples * 2e-3
        while len(node.latencies) < node.samples and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        lat = np.array(node.latencies) * 1e3
        print(
            json.dumps(
                {
                    "samples": int(lat.size),
                    "sent": node.sent,
                    "p50_ms": float(np.percentile(lat, 50)),
                    "p99_ms": float(np.percentile(lat, 99)),
                    "max_ms": float(lat.max()),
                }
            )
        )
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

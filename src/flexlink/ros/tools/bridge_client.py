"""`flexlink bridge arm|disarm|reset`: the hardware bridge's arm (std_srvs/SetBool) and reset
(std_srvs/Trigger) services, as `ros2 service call /hardware_bridge/arm std_srvs/srv/SetBool "{data: true}"`
calls them on a full ROS 2 install."""

from __future__ import annotations

from typing import TextIO

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_srvs.srv import SetBool, Trigger

from flexlink.errors import FlexlinkError


class BridgeRequestError(FlexlinkError):
    """The bridge was not found, did not answer, or refused; the message says which and why."""


def call(action: str, bridge: str, timeout: float, out: TextIO) -> int:
    """Send ``action`` (arm, disarm, reset) to the bridge named ``bridge``; print its answer. Returns 0 if
    the bridge accepted, else raises BridgeRequestError with its reason."""
    context = Context()
    rclpy.init(context=context)
    node = Node("flexlink_bridge_client", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        if action == "reset":
            client, request = node.create_client(Trigger, f"{bridge}/reset"), Trigger.Request()
        else:
            client, request = (
                node.create_client(SetBool, f"{bridge}/arm"),
                SetBool.Request(data=action == "arm"),
            )
        if not client.wait_for_service(timeout_sec=timeout):
            raise BridgeRequestError(
                f"{client.srv_name} not found within {timeout:g} s: is the hardware_bridge running (name, "
                "namespace, ROS_DOMAIN_ID)?"
            )
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise BridgeRequestError(f"{client.srv_name} did not answer within {timeout:g} s")
        response = future.result()
        if not response.success:
            raise BridgeRequestError(f"{action} refused: {response.message}")
        print(response.message, file=out)
        return 0
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()

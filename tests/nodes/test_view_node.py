"""The live view (flexlink.ros.tools.view) next to an in-process plant: it draws the plant's arm, asked from
the plant's parameter service, and refuses bad options before serving anything."""

from __future__ import annotations

import pytest
from foxglove_client import Client

from flexlink.errors import ParameterError
from flexlink.model import TABLE_I
from flexlink.ros.tools.view import LiveView
from flexlink.viewer import SCENE_TOPIC
from flexlink_sim.plant_node import PlantNode


def test_the_view_draws_the_arm_the_plant_has(ros, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros.domain))  # the view's own context joins the test's domain
    view = LiveView({"joint_states": "sensor_msgs/msg/JointState"}, port=0)
    try:
        assert view.arm == TABLE_I  # until the plant answers
        ros.node(PlantNode, Mc=0.5, rc=0.02, duration=0.0)
        # (from the plant's answer, or its declarations on /parameter_events, which may come one by one)
        ros.wait_for(lambda: view.arm == TABLE_I.replace(Mc=0.5, rc=0.02), what="the plant's arm in the view")
    finally:
        view.close()


def test_a_view_outside_a_launch_subscribes_to_the_scene_inputs_only_while_the_scene_is_watched(ros,
                                                                                               monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros.domain))
    view = LiveView({"joint_states": "sensor_msgs/msg/JointState", "torque_command": "std_msgs/msg/Float64"},
                    port=0)

    def subscribed(topic: str) -> bool:
        return any(i.node_name == "flexlink_view" for i in ros.helper.get_subscriptions_info_by_topic(topic))

    try:
        assert not subscribed("/joint_states")
        with Client(view.url) as client:
            client.wait_for([SCENE_TOPIC])
            client.subscribe(SCENE_TOPIC)
            ros.wait_for(lambda: subscribed("/joint_states"), what="the view subscribed to joint_states")
            assert not subscribed("/torque_command")  # not a scene input, not watched
        ros.wait_for(lambda: not subscribed("/joint_states"), what="unsubscribed, the client gone")
    finally:
        view.close()


@pytest.mark.parametrize(("options", "message"), [
    ({"magnification": 0.0}, "--magnification must be > 0"),
    ({"scene_rate": -1.0}, "scene rate must be > 0"),
])
def test_bad_view_options_are_refused_before_serving(options, message):
    with pytest.raises((ParameterError, ValueError), match=message):
        LiveView({}, port=0, **options)


def test_a_busy_port_is_refused_saying_which(ros):
    first = LiveView({}, port=0)
    try:
        with pytest.raises(ParameterError, match=f"cannot serve on 127.0.0.1:{first.server.port}"):
            LiveView({}, port=first.server.port)
    finally:
        first.close()

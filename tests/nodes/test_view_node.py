"""The live view (flexlink.ros.view) next to an in-process plant: it draws the plant's arm, asked from the
plant's parameter service, and refuses bad options before serving anything."""

from __future__ import annotations

import pytest

from flexlink.errors import ParameterError
from flexlink.model import TABLE_I
from flexlink.ros.view import LiveView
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

"""`flexlink param`'s client (flexlink.ros.tools.param_client): an unanswered request is asked again.

A new client can see a node's parameter services before the node has discovered the client's response
reader; the node's rmw then drops the answer (CI lost a `flexlink param list` that way, 30 s without an
answer). The client resends until its timeout.
"""

from __future__ import annotations

import pytest
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    GetParameterTypes,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.node import Node

from flexlink.ros.tools.param_client import RESEND_S, ParamClient, ParamError


class DropsFirst:
    """Parameter services of a node whose list_parameters ignores the first ``drop`` requests."""

    def __init__(self, node: Node, drop: int) -> None:
        self.drop = drop
        self.requests = 0
        name = node.get_name()
        others = ((DescribeParameters, "describe_parameters"), (GetParameters, "get_parameters"),
                  (GetParameterTypes, "get_parameter_types"), (SetParameters, "set_parameters"),
                  (SetParametersAtomically, "set_parameters_atomically"))
        for srv_type, service in others:
            node.create_service(srv_type, f"/{name}/{service}", lambda _req, resp: resp)
        node.create_service(ListParameters, f"/{name}/list_parameters", self._list)

    def _list(self, _request, response):
        self.requests += 1
        if self.requests <= self.drop:
            return None  # no answer, as when the rmw drops it
        response.result.names = ["x"]
        return response


@pytest.fixture
def client_env(ros, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros.domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def test_an_unanswered_request_is_sent_again_and_the_answer_used(ros, client_env):
    node = ros.add(Node("drops_first", context=ros.context, start_parameter_services=False))
    server = DropsFirst(node, drop=2)
    with ParamClient("/drops_first", timeout=30.0) as client:
        assert client.list() == ["x"]
    assert server.requests == 3


def test_a_node_that_never_answers_times_out_naming_the_request(ros, client_env):
    node = ros.add(Node("never_answers", context=ros.context, start_parameter_services=False))
    server = DropsFirst(node, drop=10**6)
    timeout = 3 * RESEND_S + 0.5  # resends after 1 s and 3 s
    with ParamClient("/never_answers", timeout=60.0) as client:  # discovery: generous
        client.timeout = timeout
        with pytest.raises(ParamError) as err:
            client.list()
    assert f"list_parameters on '/never_answers': no answer within {timeout:g} s" in str(err.value)
    assert server.requests >= 2

"""DDS over UDP only for the bridge's process (flexlink.ros.transport): the environment it asks for under each
discovery range rcl resolves, and the Fast DDS profile it writes for LOCALHOST. That the middleware then maps
no shared memory and still meets LOCALHOST participants is pinned in tests/nodes/test_bridge_node.py."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from flexlink.ros.node_main import udp_only as classes_need_udp
from flexlink.ros.transport import (
    BUILTIN,
    LOCALHOST_ONLY,
    MAX_INITIAL_PEERS,
    PROFILES_FILE,
    RANGE,
    STATIC_PEERS,
    apply_udp_only,
    discovery_range,
    udp_only,
)

NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


@pytest.mark.parametrize(("env", "expected"), [
    ({}, "SUBNET"),  # rcl's default
    ({RANGE: ""}, "SUBNET"),
    ({RANGE: "LOCALHOST"}, "LOCALHOST"),
    ({RANGE: "SYSTEM_DEFAULT"}, "SYSTEM_DEFAULT"),
    ({RANGE: "OFF"}, "OFF"),
    ({RANGE: "localhost"}, "LOCALHOST"),  # rcl: an unknown value is taken as localhost only
    ({RANGE: "SUBNET", LOCALHOST_ONLY: "1"}, "LOCALHOST"),  # the deprecated variable still wins
    ({RANGE: "SUBNET", LOCALHOST_ONLY: "0"}, "SUBNET"),
])
def test_the_range_is_the_one_rcl_resolves(env, expected):
    assert discovery_range(env) == expected


def _profile(xml: str) -> ET.Element:
    return ET.fromstring(xml.split("?>", 1)[1])


def test_localhost_becomes_system_default_with_a_udp_only_profile_of_rmws_localhost_settings():
    plan = udp_only({RANGE: "LOCALHOST", STATIC_PEERS: "10.0.0.7; rig.local"})
    assert plan.set == {RANGE: "SYSTEM_DEFAULT"} and plan.warning is None
    root = _profile(plan.profile)
    rtps = root.find("f:participant/f:rtps", NS)
    assert root.find("f:participant", NS).get("is_default_profile") == "true"
    assert rtps.findtext("f:useBuiltinTransports", namespaces=NS) == "false"  # so no shared memory
    transports = root.findall("f:transport_descriptors/f:transport_descriptor", NS)
    assert [t.findtext("f:type", namespaces=NS) for t in transports] == ["UDPv4"]
    assert transports[0].findtext("f:maxInitialPeersRange", namespaces=NS) == str(MAX_INITIAL_PEERS)
    peers = [a.text for a in rtps.findall("f:builtin/f:initialPeersList/f:locator/f:udpv4/f:address", NS)]
    assert peers == ["127.0.0.1", "10.0.0.7", "rig.local"]  # localhost, then the user's static peers
    # rmw's LOCALHOST: a unicast metatraffic locator, hence no multicast one
    assert rtps.find("f:builtin/f:metatrafficUnicastLocatorList/f:locator/f:udpv4", NS) is not None
    assert rtps.find("f:builtin/f:metatrafficMulticastLocatorList", NS) is None


def test_the_deprecated_localhost_only_is_removed_and_its_static_peers_ignored_as_rcl_does():
    plan = udp_only({LOCALHOST_ONLY: "1", STATIC_PEERS: "10.0.0.7"})
    assert plan.unset == (LOCALHOST_ONLY,) and plan.set == {RANGE: "SYSTEM_DEFAULT"}
    peers = [a.text for a in _profile(plan.profile).iter(f"{{{NS['f']}}}address")]
    assert peers == ["127.0.0.1"]


@pytest.mark.parametrize("scope", ["SUBNET", "SYSTEM_DEFAULT", ""])
def test_other_ranges_take_fast_dds_builtin_udp_transport(scope):
    plan = udp_only({RANGE: scope})
    assert plan.set == {BUILTIN: "UDPv4"} and plan.profile is None and not plan.unset


def test_what_the_user_set_is_kept():
    assert udp_only({RANGE: "SUBNET", BUILTIN: "LARGE_DATA"}).set == {}
    assert udp_only({RANGE: "OFF"}).set == {}
    plan = udp_only({RANGE: "LOCALHOST", PROFILES_FILE: "/etc/mine.xml"})
    assert plan.set == {} and plan.profile is None
    assert PROFILES_FILE in plan.warning and "shared memory" in plan.warning


def test_apply_writes_one_profile_file_by_content_and_points_fast_dds_at_it(tmp_path, monkeypatch):
    monkeypatch.setattr("tempfile.tempdir", str(tmp_path))
    env = {RANGE: "LOCALHOST", LOCALHOST_ONLY: "0"}
    assert apply_udp_only(env) is None
    assert env[RANGE] == "SYSTEM_DEFAULT" and LOCALHOST_ONLY not in env
    path = env[PROFILES_FILE]
    assert open(path).read() == udp_only({RANGE: "LOCALHOST"}).profile
    again = {RANGE: "LOCALHOST"}
    apply_udp_only(again)
    assert again[PROFILES_FILE] == path and sorted(p.name for p in tmp_path.iterdir()) == [
        path.rsplit("/", 1)[1]]  # the same file, no temporary left behind


def test_a_process_is_udp_only_when_one_of_its_node_classes_asks():
    class Bridge:
        DDS_UDP_ONLY = True

    class Other:
        pass

    assert classes_need_udp([Other, Bridge]) and not classes_need_udp([Other])

"""DDS over UDP only, for a process whose writes must never wait for another process (the hardware bridge).

Why: Fast DDS's shared-memory transport (2.14, under the pinned rmw_fastrtps_cpp 8.4.3) locks an
interprocess mutex inside each reader process's port on every write (``SharedMemGlobal::Port::try_push``),
and the reader's listener takes the same mutex for every message it receives. A reader stopped while it
holds it (SIGSTOP, Ctrl-Z on a ``ros2 topic echo``, a debugger's breakpoint) stalls every write of the
writer's process until the reader resumes, for up to 1 s, and rclpy keeps the GIL while it waits. Over UDP
a stopped reader loses datagrams instead. Two participants use shared memory only when both offer it, so a
process that offers UDP alone decides for all its pairs.

How, by the discovery range rcl resolves (``ROS_LOCALHOST_ONLY=1`` wins over
``ROS_AUTOMATIC_DISCOVERY_RANGE``; empty means SUBNET; an unknown value means LOCALHOST):

- LOCALHOST: rmw_fastrtps adds the shared-memory transport itself (rmw_fastrtps_shared_cpp
  ``create_participant``), whatever ``FASTDDS_BUILTIN_TRANSPORTS`` or a profile says. The process asks
  for SYSTEM_DEFAULT instead, where rmw leaves the participant to Fast DDS's default profile, and gets a
  profile that is what rmw builds for LOCALHOST minus shared memory (:func:`localhost_profile`): no
  multicast, 127.0.0.1 (and ``ROS_STATIC_PEERS``) as initial peers over 32 participant ids.
- SUBNET and SYSTEM_DEFAULT: Fast DDS's builtin transports, which ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``
  selects.
- OFF: a participant alone; nothing to change.

A profile file of the user's own (``FASTRTPS_DEFAULT_PROFILES_FILE``) is left alone under LOCALHOST, with
a warning: its transports decide. The behaviour relied on is pinned by
``tests/nodes/test_bridge_node.py`` (the bridge's process maps no shared-memory port and its topics reach
a LOCALHOST subscriber).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import MutableMapping
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
LOCALHOST_ONLY = "ROS_LOCALHOST_ONLY"
STATIC_PEERS = "ROS_STATIC_PEERS"
PROFILES_FILE = "FASTRTPS_DEFAULT_PROFILES_FILE"
BUILTIN = "FASTDDS_BUILTIN_TRANSPORTS"
# rmw_fastrtps's LOCALHOST setting: how many participants (about one per process) one host can discover
MAX_INITIAL_PEERS = 32


@dataclass(frozen=True)
class Plan:
    """What to change in a process's environment before the middleware starts."""

    set: dict[str, str] = field(default_factory=dict)
    unset: tuple[str, ...] = ()
    profile: str | None = None  # the XML of the default participant profile to write, if any
    warning: str | None = None


def discovery_range(environ: MutableMapping[str, str]) -> str:
    """The range rcl resolves from the environment (rcl/src/rcl/init.c, discovery_options.c)."""
    if environ.get(LOCALHOST_ONLY, "") == "1":
        return "LOCALHOST"
    value = environ.get(RANGE, "")
    if value == "":
        return "SUBNET"
    return value if value in ("OFF", "LOCALHOST", "SUBNET", "SYSTEM_DEFAULT") else "LOCALHOST"


def localhost_profile(static_peers: str = "") -> str:
    """Fast DDS XML: rmw_fastrtps's LOCALHOST participant over UDPv4 only."""
    peers = ["127.0.0.1", *(p.strip() for p in static_peers.split(";") if p.strip())]
    locators = "".join(f"<locator><udpv4><address>{escape(p)}</address></udpv4></locator>" for p in peers)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- written by flexlink.ros.transport: rmw_fastrtps's LOCALHOST participant without shared memory -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>flexlink_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>{MAX_INITIAL_PEERS}</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="flexlink_udp_only" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>flexlink_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <metatrafficUnicastLocatorList><locator><udpv4/></locator></metatrafficUnicastLocatorList>
        <initialPeersList>{locators}</initialPeersList>
      </builtin>
    </rtps>
  </participant>
</profiles>
"""


def udp_only(environ: MutableMapping[str, str]) -> Plan:
    """The environment changes that make this process's participant use UDP only (module docstring)."""
    scope = discovery_range(environ)
    if scope == "OFF":
        return Plan()
    if scope != "LOCALHOST":
        return Plan(set={} if BUILTIN in environ else {BUILTIN: "UDPv4"})
    if environ.get(PROFILES_FILE):
        return Plan(warning=f"{PROFILES_FILE} is set: its transports decide (with shared memory, a stopped "
                            "reader process can stall this process's writes; flexlink.ros.transport)")
    # rcl ignores ROS_STATIC_PEERS when ROS_LOCALHOST_ONLY=1 says LOCALHOST
    peers = "" if environ.get(LOCALHOST_ONLY) == "1" else environ.get(STATIC_PEERS, "")
    return Plan(set={RANGE: "SYSTEM_DEFAULT"}, unset=(LOCALHOST_ONLY,), profile=localhost_profile(peers))


def apply_udp_only(environ: MutableMapping[str, str] = os.environ) -> str | None:
    """Apply :func:`udp_only` to ``environ`` (the process's own by default); return its warning, if any.

    The profile goes to a file named by its content in the temporary directory, written atomically, so
    processes that start at once share one file and none reads half of one.
    """
    plan = udp_only(environ)
    for name in plan.unset:
        environ.pop(name, None)
    environ.update(plan.set)
    if plan.profile is not None:
        digest = hashlib.sha256(plan.profile.encode()).hexdigest()[:16]
        path = Path(tempfile.gettempdir()) / f"flexlink-fastdds-udp-{digest}.xml"
        if not path.exists():
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
            with os.fdopen(fd, "w") as f:
                f.write(plan.profile)
            os.replace(tmp, path)
        environ[PROFILES_FILE] = str(path)
    return plan.warning

"""The Foxglove scene of the arm (foxglove-sdk 0.30: only this module and flexlink.ros.tools.view import it).

A ``foxglove.SceneUpdate`` on :data:`SCENE_TOPIC` with one entity, ``arm``, in frame ``world`` (z up, the
hub at the origin, the link turning in the x-y plane): the hub (a cylinder), the beam (a line strip through
flexlink.scene's bent centre line), the payload (a sphere at its centre) and the desired hub angle as a
translucent ghost link. Frames are throttled by sample stamp (:class:`Throttle`): the scene is for eyes,
30 frames a second is plenty, and the loop's topics are never decimated by it.

:func:`write_scene_mcap` writes the same scene for a recorded run, for ``flexlink analyze --report``.
"""

from __future__ import annotations

from pathlib import Path

import foxglove
import numpy as np
from foxglove.channels import SceneUpdateChannel
from foxglove.messages import (
    Color,
    CylinderPrimitive,
    LinePrimitive,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from numpy.typing import NDArray

from flexlink.scene import ArmScene

SCENE_TOPIC = "/scene"
SCENE_RATE = 30.0  # frames per second of sample time
FRAME = "world"
ENTITY = "arm"

_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_BEAM = Color(r=0.25, g=0.5, b=0.85, a=1.0)
_GHOST = Color(r=0.6, g=0.6, b=0.6, a=0.35)
_PAYLOAD = Color(r=0.95, g=0.55, b=0.15, a=1.0)
_HUB = Color(r=0.2, g=0.2, b=0.2, a=1.0)
HUB_SIZE = (0.08, 0.08, 0.05)  # m: drawn, not modelled
PAYLOAD_DIAMETER = 0.06  # m: drawn, not modelled
BEAM_THICKNESS = 0.012  # m


class Throttle:
    """Passes the first stamp at or after each tick of a 1/rate s grid of sample time, so the frame rate
    is ``rate`` on average whatever the sample period (a fixed gap after each frame would round every
    interval up to whole samples: 29.4 frames/s from 1 kHz samples at 30)."""

    def __init__(self, rate: float = SCENE_RATE) -> None:
        if not rate > 0.0:
            raise ValueError(f"scene rate must be > 0 frames/s, got {rate}")
        self.period_ns = int(round(1e9 / rate))
        self._next: int | None = None

    def due(self, ns: int) -> bool:
        # a stamp behind the last frame (time restarted: a new run, a replay looped) draws at once, and a
        # gap longer than a tick restarts the grid at the stamp
        nxt, period = self._next, self.period_ns
        if nxt is not None and nxt - period <= ns < nxt:
            return False  # within the current tick
        on_grid = nxt is not None and nxt <= ns < nxt + period
        self._next = nxt + period if on_grid else ns + period
        return True


def _points(p: NDArray[np.float64]) -> list[Point3]:
    return [Point3(x=float(a), y=float(b), z=float(c)) for a, b, c in p]


def _at(p: NDArray[np.float64]) -> Pose:
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=_IDENTITY)


def scene_update(
    scene: ArmScene,
    ns: int,
    q_r: float,
    q_f: NDArray[np.float64],
    q_d: float | None,
    magnification: float = 1.0,
) -> SceneUpdate:
    """The arm at sample stamp ``ns``; ``q_d`` None draws no ghost (no reference yet)."""
    beam = scene.beam(q_r, q_f, magnification)
    lines = [
        LinePrimitive(pose=_at(np.zeros(3)), thickness=BEAM_THICKNESS, points=_points(beam), color=_BEAM)
    ]
    if q_d is not None:
        lines.append(
            LinePrimitive(
                pose=_at(np.zeros(3)),
                thickness=BEAM_THICKNESS,
                points=_points(scene.ghost(q_d)),
                color=_GHOST,
            )
        )
    d = PAYLOAD_DIAMETER
    entity = SceneEntity(
        timestamp=Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000),
        frame_id=FRAME,
        id=ENTITY,
        lines=lines,
        cylinders=[
            CylinderPrimitive(
                pose=_at(np.zeros(3)),
                size=Vector3(x=HUB_SIZE[0], y=HUB_SIZE[1], z=HUB_SIZE[2]),
                bottom_scale=1.0,
                top_scale=1.0,
                color=_HUB,
            )
        ],
        spheres=[
            SpherePrimitive(
                pose=_at(scene.payload(q_r, q_f, magnification)), size=Vector3(x=d, y=d, z=d), color=_PAYLOAD
            )
        ],
    )
    return SceneUpdate(entities=[entity])


def write_scene_mcap(
    path: Path | str,
    scene: ArmScene,
    t_ns: NDArray[np.int64],
    q: NDArray[np.float64],
    q_d: NDArray[np.float64] | None,
    magnification: float = 1.0,
    rate: float = SCENE_RATE,
) -> int:
    """Write the scene of a recorded run (stamps ``t_ns``, states ``q`` (N, 1 + modes), references ``q_d``)
    to an MCAP file at ``path``, at most ``rate`` frames per second of sample time, log times = stamps.
    Returns the number of frames. A context of its own, so a live server in the process sees none of it."""
    context = foxglove.Context()
    throttle = Throttle(rate)
    frames = 0
    with foxglove.open_mcap(path, allow_overwrite=True, context=context):
        channel = SceneUpdateChannel(SCENE_TOPIC, context=context)
        for k, ns in enumerate(t_ns.tolist()):
            if not throttle.due(ns):
                continue
            qd = None if q_d is None or not np.isfinite(q_d[k]) else float(q_d[k])
            channel.log(scene_update(scene, ns, float(q[k, 0]), q[k, 1:], qd, magnification), log_time=ns)
            frames += 1
    return frames

"""The arm's drawn geometry (flexlink.scene) and its Foxglove scene (flexlink.viewer): shapes checked against
the beam's boundary conditions and plane geometry, the protobuf decoded independently of foxglove-sdk."""

from __future__ import annotations

import math

import numpy as np
import pytest
from foxglove.messages import SceneUpdate
from foxglove_client import protobuf_class
from mcap.reader import make_reader

from flexlink.model import TABLE_I
from flexlink.scene import BEAM_POINTS, ArmScene
from flexlink.viewer import SCENE_TOPIC, Throttle, scene_update, write_scene_mcap

SCENE = ArmScene.of(TABLE_I.replace(rc=0.05))
DECODE = protobuf_class(SceneUpdate.get_schema().name, SceneUpdate.get_schema().data)


@pytest.mark.parametrize("q_r", [0.0, 0.7, -2.5])
def test_an_undeformed_beam_is_the_straight_link_at_the_hub_angle(q_r):
    p = SCENE.beam(q_r, np.zeros(2))
    assert p.shape == (BEAM_POINTS, 3)
    r = np.linspace(0.0, TABLE_I.L, BEAM_POINTS)
    np.testing.assert_allclose(p[:, :2], np.column_stack((r * math.cos(q_r), r * math.sin(q_r))), atol=1e-15)


def test_the_tip_is_deflected_sideways_by_the_magnified_sum_of_the_modal_coordinates():
    # tip-normalised shapes (phi_i(L) = 1): the tip deflection is m * (q_f1 + q_f2), normal to the link
    q_r, q_f, m = 0.4, np.array([0.003, -0.001]), 20.0
    tip = SCENE.beam(q_r, q_f, m)[-1]
    normal = np.array([-math.sin(q_r), math.cos(q_r)])
    along = np.array([math.cos(q_r), math.sin(q_r)])
    assert tip[:2] @ normal == pytest.approx(m * q_f.sum(), rel=1e-12)
    assert tip[:2] @ along == pytest.approx(TABLE_I.L, rel=1e-12)


def test_the_beam_is_clamped_at_the_hub():
    # phi(0) = phi'(0) = 0 (eq. 4): the first segment leaves the hub along the link whatever q_f
    p = SCENE.beam(0.0, np.array([0.05, 0.02]), 10.0)
    assert p[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-15)
    # w(x) ~ x^2 near the root (zero slope): w(dx) / w(2 dx) is 1/4, where a slope would make it 1/2
    assert 0.2 < p[1, 1] / p[2, 1] < 0.3


def test_the_payload_sits_rc_beyond_the_tip_along_its_tangent():
    q_f = np.array([0.01, 0.0])
    tip = SCENE.beam(0.3, q_f, 5.0)[-1]
    c = SCENE.payload(0.3, q_f, 5.0)
    assert np.linalg.norm(c - tip) == pytest.approx(0.05)
    slope = 5.0 * float(q_f @ SCENE.dphi_L)
    heading = math.atan2(c[1] - tip[1], c[0] - tip[0])
    assert heading == pytest.approx(0.3 + math.atan(slope))


def test_the_throttle_passes_one_stamp_per_period_and_restarts_with_time():
    t = Throttle(rate=100.0)  # 10 ms
    passed = [ns for ns in range(0, 100_000_000, 1_000_000) if t.due(ns)]
    assert passed == list(range(0, 100_000_000, 10_000_000))
    assert t.due(5_000_000)  # time went back (a new run): drawn at once
    with pytest.raises(ValueError, match="scene rate must be > 0"):
        Throttle(0.0)


def test_the_scene_update_decodes_to_hub_beam_ghost_and_payload():
    q_f = np.array([0.002, 0.0])
    update = DECODE.FromString(scene_update(SCENE, 1_500_000_000, 0.5, q_f, 0.6, 20.0).encode())
    (arm,) = update.entities
    assert (arm.id, arm.frame_id, arm.timestamp.seconds, arm.timestamp.nanos) == (
        "arm",
        "world",
        1,
        500_000_000,
    )
    beam, ghost = arm.lines
    expect = SCENE.beam(0.5, q_f, 20.0)
    np.testing.assert_allclose([(p.x, p.y) for p in beam.points], expect[:, :2], rtol=1e-12)
    assert (ghost.points[1].x, ghost.points[1].y) == pytest.approx((math.cos(0.6), math.sin(0.6)))
    assert ghost.color.a < beam.color.a  # the ghost is translucent
    centre = arm.spheres[0].pose.position
    assert (centre.x, centre.y) == pytest.approx(tuple(SCENE.payload(0.5, q_f, 20.0)[:2]))
    assert len(arm.cylinders) == 1
    no_reference = DECODE.FromString(scene_update(SCENE, 0, 0.5, q_f, None).encode())
    assert len(no_reference.entities[0].lines) == 1


def test_the_report_scene_is_an_mcap_of_scene_updates_at_the_frame_rate(tmp_path):
    t_ns = np.arange(0, 2_000_000_001, 1_000_000, dtype=np.int64)  # 2 s at 1 kHz
    q = np.column_stack((np.linspace(0, 1, t_ns.size), 1e-3 * np.sin(t_ns * 1e-8), np.zeros(t_ns.size)))
    q_d = np.full(t_ns.size, np.nan)
    q_d[1000:] = 1.0  # a reference only for the second half: no ghost before it
    path = tmp_path / "scene.mcap"
    frames = write_scene_mcap(path, SCENE, t_ns, q, q_d, magnification=10.0, rate=25.0)
    assert frames == 51  # 0, 40, ..., 2000 ms
    with path.open("rb") as f:
        reader = make_reader(f)
        got = [(s, ch, m) for s, ch, m in reader.iter_messages()]
    assert {(ch.topic, ch.message_encoding, s.name, s.encoding) for s, ch, _ in got} == {
        (SCENE_TOPIC, "protobuf", "foxglove.SceneUpdate", "protobuf")
    }
    assert [m.log_time for _, _, m in got] == list(range(0, 2_000_000_001, 40_000_000))
    decoded = [DECODE.FromString(m.data).entities[0] for _, _, m in got]
    assert [len(e.lines) for e in decoded] == [1] * 25 + [2] * 26
    k = 1000  # frame 25: t = 1 s
    tip = decoded[25].lines[0].points[-1]
    assert (tip.x, tip.y) == pytest.approx(tuple(SCENE.beam(q[k, 0], q[k, 1:], 10.0)[-1, :2]))

"""camera.py against hand-built scenes: depth conversion, fog, 2D boxes from segmentation, intrinsics."""

import numpy as np
import pybullet
import pytest

from safeperc.world.camera import (
    FOG_AIRLIGHT,
    CameraSpec,
    apply_fog,
    box_from_detection,
    boxes_from_seg,
    depth_from_buffer,
    fog_extinction,
    render_buffers,
)
from safeperc.world.schema import Box3D


@pytest.fixture()
def client():
    cid = pybullet.connect(pybullet.DIRECT)
    yield cid
    pybullet.disconnect(cid)


def _box_body(cid, center, half, color=(0.8, 0.2, 0.2)):
    shape = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[*color, 1],
                                       physicsClientId=cid)
    return pybullet.createMultiBody(0, -1, shape, center, physicsClientId=cid)


def test_depth_buffer_endpoints_and_midpoint():
    n, f = 0.1, 150.0
    z = depth_from_buffer(np.array([0.0, 1.0]), n, f)
    assert z[0] == pytest.approx(n) and z[1] == pytest.approx(f)
    # invert z = f n / (f - (f - n) b) at z = 10 m
    b = (f - f * n / 10.0) / (f - n)
    assert depth_from_buffer(np.array([b]), n, f)[0] == pytest.approx(10.0, rel=1e-5)


def test_rendered_wall_depth_is_its_distance(client):
    """A wall 12 m ahead of a level camera on the bumper reads z = 12 m in every pixel it covers."""
    cam = CameraSpec(resolution=32, pitch_deg=0.0, mount_x=0.0)
    wall = _box_body(client, [12.0 + 0.5, 0.0, 1.5], [0.5, 30.0, 30.0])
    _, depth, seg = render_buffers(client, cam, 0.0, 0.0)
    assert (seg == wall).all()
    assert np.allclose(depth, 12.0, rtol=2e-3)


def test_unprojected_wall_pixels_lie_on_the_wall(client):
    """With the default pitch, every wall pixel unprojected at its depth has x = 12 m (intrinsics check)."""
    cam = CameraSpec(resolution=32)
    _box_body(client, [12.0 + 0.5, 0.0, 1.5], [0.5, 30.0, 30.0])
    _, depth, _ = render_buffers(client, cam, 0.0, 0.0)
    rows, cols = np.indices(depth.shape)
    points = cam.unproject(cols + 0.5, rows + 0.5, depth)
    assert np.allclose(points[..., 0], 12.0, atol=0.05)


def test_project_inverts_unproject():
    cam = CameraSpec()
    pts = np.array([[10.0, 1.0, 0.5], [30.0, -3.0, 2.0]])
    u, v, z = cam.project(pts)
    assert np.allclose(cam.unproject(u, v, z), pts)


def test_fog_formula_on_known_pixels():
    rgb = np.full((1, 3, 3), 100, dtype=np.uint8)
    depth = np.array([[0.0, 10.0, 1e4]], dtype=np.float32)
    out = apply_fog(rgb, depth, 40.0)
    k = fog_extinction(40.0)
    assert k == pytest.approx(0.06)
    t = np.exp(-k * 10.0)
    expected = np.rint(100 * t + np.asarray(FOG_AIRLIGHT) * (1 - t))
    assert (out[0, 0] == 100).all()  # no fog at z = 0
    assert np.array_equal(out[0, 1], expected.astype(np.uint8))
    assert np.array_equal(out[0, 2], np.asarray(FOG_AIRLIGHT, dtype=np.uint8))  # far away: all airlight


def test_fog_zero_is_identity_and_density_is_checked():
    rgb = np.random.default_rng(0).integers(0, 255, (4, 4, 3)).astype(np.uint8)
    depth = np.full((4, 4), 50.0, dtype=np.float32)
    assert np.array_equal(apply_fog(rgb, depth, 0.0), rgb)
    with pytest.raises(ValueError, match="0..100"):
        apply_fog(rgb, depth, 120.0)


def test_boxes_from_hand_built_segmentation():
    seg = np.full((10, 12), -1, dtype=np.int32)
    seg[2:5, 3:7] = 7  # rows 2-4, cols 3-6
    seg[8, 0] = 9  # one pixel: too small for a box
    seg[0:10, 11] = 4  # a background body not asked for
    boxes, visible = boxes_from_seg(seg, [7, 9, 13], min_pixels=2)
    assert visible.tolist() == [True, False, False]
    assert boxes[0].tolist() == [3.0, 7.0, 2.0, 5.0]  # [x_min, x_max, y_min, y_max], exclusive max
    assert (boxes[1:] == 0).all()


def test_rendered_box_matches_projected_corners(client):
    """The segmentation box of a lone cube equals the projection of its 3D corners (within a pixel)."""
    cam = CameraSpec(resolution=64)
    center, half = np.array([15.0, 1.0, 1.0]), np.array([1.0, 0.8, 1.0])
    body = _box_body(client, center.tolist(), half.tolist())
    _, _, seg = render_buffers(client, cam, 0.0, 0.0)
    boxes, visible = boxes_from_seg(seg, [body])
    corners = center + half * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    u, v, _ = cam.project(corners)
    assert visible[0]
    assert np.allclose(boxes[0], [u.min(), u.max(), v.min(), v.max()], atol=1.0)


def test_box_from_detection_recovers_gap_and_lane_offset(client):
    """2D box + depth of a rendered car-sized box 20 m ahead -> a Box3D with that gap and lateral offset."""
    cam = CameraSpec(resolution=96)
    body = _box_body(client, [20.0 + 2.25, -0.5, 0.75], [2.25, 0.9, 0.75])
    _, depth, seg = render_buffers(client, cam, 0.0, 0.0)
    boxes, _ = boxes_from_seg(seg, [body])
    fused = box_from_detection(boxes[0], 0, depth, speed=4.0, camera=cam)
    assert isinstance(fused, Box3D)
    assert fused.gap == pytest.approx(20.0, abs=0.5)
    assert fused.center[1] == pytest.approx(-0.5, abs=0.3)
    assert fused.speed == 4.0 and fused.cls == 0


def test_degenerate_detection_is_refused():
    with pytest.raises(ValueError, match="degenerate"):
        box_from_detection([5, 5, 1, 3], 0, 10.0, 0.0, CameraSpec())

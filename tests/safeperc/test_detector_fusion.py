"""3D fusion against a hand-built scene: a car's rear face painted into the depth image at known gaps."""

import numpy as np
import pytest

from safeperc.detector.fusion import FusionConfig, box_depth, fuse, perceived_state
from safeperc.detector.policy import Detections
from safeperc.world.actors import CLASSES
from safeperc.world.camera import CameraSpec, Frame
from safeperc.world.schema import LaneFrame

CAMERA = CameraSpec()
CAR, PED = CLASSES.index("car"), CLASSES.index("pedestrian")
LANE = LaneFrame(lane_width=3.5, ego_length=4.5)


def paint_face(depth, seg, gap, y_centre, width, height, body_id):
    """Paint the plane x = gap (a rear face) of the given extent: exact z-depth per pixel. Returns its box."""
    corners = np.array([[gap, y_centre + sy * width / 2, z] for sy in (-1, 1) for z in (0.0, height)])
    u, v, _ = CAMERA.project(corners)
    box = np.array([u.min(), u.max(), v.min(), v.max()])
    rows, cols = np.mgrid[0:CAMERA.resolution, 0:CAMERA.resolution]
    inside = (cols + 0.5 >= box[0]) & (cols + 0.5 <= box[1]) & (rows + 0.5 >= box[2]) & (rows + 0.5 <= box[3])
    rays = CAMERA.rays(cols + 0.5, rows + 0.5)
    depth[inside] = ((gap - CAMERA.position[0]) / rays[..., 0])[inside]
    seg[inside] = body_id
    return np.array([np.floor(box[0]), np.ceil(box[1]), np.floor(box[2]), np.ceil(box[3])])


def scene(objects):
    """objects: (gap, y, width, height, body_id, speed) -> Frame and the pixel boxes."""
    n = CAMERA.resolution
    depth = np.full((n, n), CAMERA.far, np.float32)
    seg = np.full((n, n), -1, np.int32)
    # paint far objects first so nearer ones occlude them
    boxes = {o[4]: paint_face(depth, seg, *o[:5]) for o in sorted(objects, key=lambda o: -o[0])}
    frame = Frame(rgb=np.zeros((n, n, 3), np.uint8), depth=depth, seg=seg, boxes=np.zeros((0, 4), np.float32),
                  classes=np.zeros(0, np.int64), d=np.zeros(0, np.float32),
                  v=np.array([o[5] for o in objects], np.float32), in_path=np.zeros(0, bool), boxes3d=(),
                  body_ids=np.array([o[4] for o in objects], np.int32), camera=CAMERA, fog=0.0)
    return frame, [boxes[o[4]] for o in objects]


@pytest.mark.parametrize("gap", [6.0, 15.0, 30.0])
def test_lead_car_gap_speed_and_schema(gap):
    frame, (box,) = scene([(gap, 0.0, 1.8, 1.5, 7, 4.0)])
    det = Detections(box[None].astype(np.float32), np.array([CAR]), np.array([0.9], np.float32),
                     np.array([0]))
    (car,) = fuse(det, frame)
    assert car.gap == pytest.approx(gap, abs=0.05 * gap + 0.2)
    assert abs(car.center[1]) < 0.3 and car.speed == 4.0 and car.cls == CAR
    assert car.score == pytest.approx(0.9)
    state = perceived_state(det, frame, LANE, max_objects=3)
    assert state["obj.valid"].tolist() == [True, False, False]
    assert state["obj.in_path"][0] and state["obj.vehicle"][0] and state["obj.v"][0] == 4.0
    assert state["obj.d"][0] == pytest.approx(car.gap)


def test_two_objects_adjacent_lane_and_low_scores():
    frame, (car_box, ped_box) = scene([(20.0, 3.5, 1.8, 1.5, 3, -8.0), (10.0, -1.0, 0.6, 1.7, 5, 0.5)])
    det = Detections(np.stack([car_box, ped_box, car_box]).astype(np.float32), np.array([CAR, PED, CAR]),
                     np.array([0.8, 0.7, 0.2], np.float32), np.arange(3) * 5)
    car, ped = fuse(det, frame)  # the 0.2-score duplicate is dropped
    assert car.gap == pytest.approx(20.0, abs=1.2) and car.center[1] == pytest.approx(3.5, abs=0.5)
    assert ped.gap == pytest.approx(10.0, abs=0.7) and ped.speed == 0.5 and car.speed == -8.0
    state = perceived_state(det, frame, LANE, max_objects=4)
    assert state["obj.in_path"].tolist()[:2] == [True, False]  # in-path pedestrian first, then the car


def test_box_on_background_reads_static_radar_and_far_depth():
    frame, _ = scene([])
    det = Detections(np.array([[40, 50, 10, 20]], np.float32), np.array([CAR]), np.array([0.9], np.float32),
                     np.array([0]))
    (ghost,) = fuse(det, frame, FusionConfig(score_threshold=0.5))
    assert ghost.speed == 0.0 and ghost.gap > 100.0


def test_depth_statistic_ignores_background_inside_the_box():
    depth = np.full((10, 10), 150.0)
    depth[4:10, 4:7] = 12.0  # a thin object fills a third of its box
    assert box_depth(depth, [2, 9, 2, 10], 25.0) == pytest.approx(12.0)

"""frames.py: sample_frames honours the Frame contract and is reproducible from its seed."""

import numpy as np

from safeperc.world import CLASSES, sample_frames
from safeperc.world.camera import CameraSpec, Frame


def test_contract_of_sampled_frames():
    frames = list(sample_frames("train", 25, seed=0))
    assert len(frames) == 25 and all(isinstance(f, Frame) for f in frames)
    for f in frames:
        n = f.camera.resolution
        assert f.rgb.shape == (n, n, 3) and f.rgb.dtype == np.uint8
        assert f.depth.shape == (n, n) and f.depth.dtype == np.float32
        assert f.seg.shape == (n, n) and f.seg.dtype == np.int32
        k = len(f.boxes)
        assert f.boxes.shape == (k, 4) and f.boxes.dtype == np.float32
        assert f.classes.dtype == np.int64 and ((f.classes >= 0) & (f.classes < len(CLASSES))).all()
        assert len(f.d) == len(f.v) == len(f.in_path) == len(f.boxes3d) == len(f.body_ids) == k
        assert (np.diff(f.d) >= 0).all()  # nearest first
        assert (f.boxes[:, 0] < f.boxes[:, 1]).all() and (f.boxes[:, 2] < f.boxes[:, 3]).all()
        assert (f.boxes >= 0).all() and (f.boxes <= n).all()
        for box, body in zip(f.boxes, f.body_ids):  # each box is tight around its body's pixels
            rows, cols = np.nonzero(f.seg == body)
            assert [cols.min(), cols.max() + 1, rows.min(), rows.max() + 1] == box.tolist()
    total = sum(len(f.boxes) for f in frames)
    assert total >= 2 * len(frames)  # several objects per frame
    assert 0 < sum(int(f.in_path.sum()) for f in frames) < total  # in-path and other objects


def test_same_seed_same_frames():
    a = list(sample_frames("eval", 4, seed=9, fog=40))
    b = list(sample_frames("eval", 4, seed=9, fog=40))
    c = list(sample_frames("eval", 4, seed=10, fog=40))
    for x, y in zip(a, b):
        assert np.array_equal(x.rgb, y.rgb) and np.array_equal(x.boxes, y.boxes)
    assert not all(np.array_equal(x.rgb, z.rgb) for x, z in zip(a, c))
    assert all(x.fog == 40.0 for x in a)


def test_resolution_and_camera():
    (f,) = sample_frames("train", 1, seed=1, resolution=48)
    assert f.rgb.shape == (48, 48, 3) and f.camera == CameraSpec(resolution=48)


def test_frames_hold_near_field_in_path_objects_that_fill_the_frame():
    """The detector's frames include in-path objects at 0-3 m, some covering most of the image."""
    near = fill = 0
    for f in sample_frames("random", 150, seed=3):
        for b, d, ip in zip(f.boxes, f.d, f.in_path):
            if ip and 0.0 <= d < 3.0:
                near += 1
                fill += (b[1] - b[0]) * (b[3] - b[2]) > 0.5 * f.rgb.shape[0] * f.rgb.shape[1]
    assert near >= 15 and fill >= 3, (near, fill)

"""dataset.py: a frame cache written atomically reads back equal, field by field, and leaves no temporary."""

import numpy as np

from safeperc.detector.dataset import FrameSet, load_frameset, save_frameset


def test_a_frameset_round_trips_through_its_cache_file(tmp_path):
    rng = np.random.default_rng(0)
    frames = FrameSet(images=rng.integers(0, 256, (3, 8, 8, 3), dtype=np.uint8),
                      boxes=rng.uniform(0, 8, (3, 2, 4)).astype(np.float32),
                      classes=np.array([[0, -1], [2, 1], [-1, -1]], np.int64), count=np.array([1, 2, 0], np.int64),
                      distance=np.array([[5.5, np.inf], [1.0, 30.0], [np.inf, np.inf]], np.float32),
                      in_path=np.array([[True, False], [False, True], [False, False]]))
    path = tmp_path / "cache" / "frames.npz"
    save_frameset(frames, path)
    back = load_frameset(path)
    for field in FrameSet.__dataclass_fields__:
        a, b = getattr(frames, field), getattr(back, field)
        assert a.dtype == b.dtype and np.array_equal(a, b), field
    assert [p.name for p in path.parent.iterdir()] == ["frames.npz"]

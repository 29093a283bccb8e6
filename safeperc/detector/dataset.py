"""Detector training and evaluation data: frames rendered by the world, packed into arrays, cached.

Data flow: `safeperc.world.sample_frames(map, n, seed, fog, resolution)` -> `Frame`s -> `FrameSet`
(images plus padded per-box arrays) -> cached as one .npz file keyed by every parameter that shapes
it -> pretraining batches and evaluation. A cache hit returns exactly what rendering would: the
frames depend only on (map, n, seed, fog, resolution).
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rulebook.atomic import atomic_path

CACHE_VERSION = 2  # bump when the packing below or the frames themselves change (2: camera behind the
# windscreen, near-field in-path objects at 0-3 m; world/frames.py)


def default_cache_dir() -> Path:
    """$SAFEPERC_CACHE, else ~/.cache/safeperc (kept out of the repository)."""
    return Path(os.environ.get("SAFEPERC_CACHE", Path.home() / ".cache" / "safeperc"))


@dataclass(frozen=True)
class FrameSet:
    """N frames as arrays; per-box arrays are padded to K boxes (nearest-first; `count` are real)."""

    images: np.ndarray
    """(N, S, S, 3) uint8 RGB."""
    boxes: np.ndarray
    """(N, K, 4) float32 `[x_min, x_max, y_min, y_max]` pixels."""
    classes: np.ndarray
    """(N, K) int64 class indices (-1 in padding)."""
    count: np.ndarray
    """(N,) int64 number of real boxes in each frame."""
    distance: np.ndarray
    """(N, K) float32 gap along the lane from the ego's front to the object (m), the frame's `d`."""
    in_path: np.ndarray
    """(N, K) bool: the object is in the ego's path."""

    def __len__(self) -> int:
        return len(self.images)

    def frame_boxes(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The real boxes and classes of frame i."""
        n = int(self.count[i])
        return self.boxes[i, :n], self.classes[i, :n]

    def subset(self, index: np.ndarray) -> FrameSet:
        return FrameSet(self.images[index], self.boxes[index], self.classes[index], self.count[index],
                        self.distance[index], self.in_path[index])


def pack_frames(frames: Iterable, n: int, on_frame: Callable[[], None] | None = None) -> FrameSet:
    """World `Frame`s -> a `FrameSet`; `on_frame` is called after each frame (progress bars)."""
    images, per_box = [], []
    for frame in frames:
        images.append(np.asarray(frame.rgb, dtype=np.uint8))
        per_box.append((np.asarray(frame.boxes, np.float32).reshape(-1, 4),
                        np.asarray(frame.classes, np.int64).reshape(-1),
                        np.asarray(frame.d, np.float32).reshape(-1),
                        np.asarray(frame.in_path, bool).reshape(-1)))
        if on_frame is not None:
            on_frame()
    if len(images) != n:
        raise RuntimeError(f"the world produced {len(images)} frames, {n} were asked for")
    k = max([1] + [len(b[0]) for b in per_box])
    boxes = np.zeros((n, k, 4), np.float32)
    classes = np.full((n, k), -1, np.int64)
    distance = np.full((n, k), np.inf, np.float32)
    in_path = np.zeros((n, k), bool)
    count = np.zeros(n, np.int64)
    for i, (b, c, d, p) in enumerate(per_box):
        m = len(b)
        boxes[i, :m], classes[i, :m], distance[i, :m], in_path[i, :m], count[i] = b, c, d, p, m
    return FrameSet(np.stack(images), boxes, classes, count, distance, in_path)


def cache_path(cache_dir: Path, map_name: str, n: int, seed: int, fog: float, resolution: int,
               source: str = "world") -> Path:
    name = f"frames-v{CACHE_VERSION}-{source}-{map_name}-n{n}-s{seed}-fog{fog:g}-r{resolution}.npz"
    return Path(cache_dir) / name


def save_frameset(frames: FrameSet, path: Path) -> None:
    """Write atomically: the cache is either absent or whole."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:  # a handle: savez would append .npz to a name
        np.savez_compressed(fh, **{f: getattr(frames, f) for f in FrameSet.__dataclass_fields__})


def load_frameset(path: Path) -> FrameSet:
    with np.load(path) as data:
        return FrameSet(**{f: data[f] for f in FrameSet.__dataclass_fields__})


def render_frames(map_name: str, n: int, seed: int, fog: float = 0.0, resolution: int = 96,
                  cache_dir: Path | None = None, progress: bool = True) -> FrameSet:
    """`n` frames of `map_name` from the world, from the cache when it holds them."""
    if n < 1:
        raise ValueError(f"the number of frames must be >= 1, got {n}")
    # The world (and PyBullet) is imported only when rendering is needed.
    from safeperc.world import sample_frames

    source = "world"
    folder = default_cache_dir() if cache_dir is None else cache_dir
    path = cache_path(folder, map_name, n, seed, fog, resolution, source)
    if path.is_file():
        try:
            return load_frameset(path)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            path.unlink()  # a cache we cannot read is rebuilt, not trusted
    frames = sample_frames(map_name, n, seed, fog=fog, resolution=resolution)
    if progress:
        from rich.progress import Progress

        with Progress(transient=True) as bar:
            task = bar.add_task(f"rendering {map_name} fog={fog:g}", total=n)
            frameset = pack_frames(frames, n, lambda: bar.advance(task))
    else:
        frameset = pack_frames(frames, n)
    save_frameset(frameset, path)
    return frameset


def synthetic_frames(n: int, seed: int, n_classes: int, resolution: int = 32, max_boxes: int = 3) -> FrameSet:
    """Flat coloured rectangles on grey, one colour per class: a stand-in world for fast tests.

    Larger rectangles are "nearer", so boxes are ordered largest-first like the world's nearest-first.
    """
    rng = np.random.default_rng(seed)
    palette = rng.uniform(0, 255, size=(n_classes, 3))
    images = np.full((n, resolution, resolution, 3), 110, np.uint8)
    boxes = np.zeros((n, max_boxes, 4), np.float32)
    classes = np.full((n, max_boxes), -1, np.int64)
    distance = np.full((n, max_boxes), np.inf, np.float32)
    count = rng.integers(0, max_boxes + 1, size=n)
    for i in range(n):
        sizes = np.sort(rng.uniform(0.15, 0.45, size=count[i]))[::-1] * resolution
        for j, size in enumerate(sizes):
            x0, y0 = rng.uniform(0, resolution - size, size=2)
            cls = int(rng.integers(n_classes))
            box = np.array([x0, x0 + size, y0, y0 + size * rng.uniform(0.6, 1.0)], np.float32)
            images[i, int(box[2]):int(np.ceil(box[3])), int(box[0]):int(np.ceil(box[1]))] = palette[cls]
            boxes[i, j], classes[i, j], distance[i, j] = box, cls, 100.0 / size
    in_path = np.zeros((n, max_boxes), bool)
    in_path[:, 0] = count > 0
    return FrameSet(images, boxes, classes, count, distance, in_path)

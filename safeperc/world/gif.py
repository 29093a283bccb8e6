"""Seeing an episode: an animated GIF of the camera view with boxes and a strip of per-rule violations.

Data flow: loop.run_episode(..., keep_frames=True) -> EpisodeResult -> `episode_gif_frames` (one RGB
picture per step: the upscaled camera image, ground-truth 2D boxes (red: in the ego's path, green:
not), perceived 3D boxes projected into the image (yellow), the ego's speed and command, and below it
one bar track per rule with the current step marked) -> imageio writes the GIF.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
from PIL import Image, ImageDraw

from safeperc.world.camera import CameraSpec, Frame
from safeperc.world.loop import EpisodeResult
from safeperc.world.schema import Box3D

TRACK_HEIGHT = 16  # pixels per rule in the violation strip
SHOWN_ABOVE = 1e-9  # rounding on the clearance bound scores ~1e-15 (docs/world.md): not drawn as a bar
_IN_PATH, _OUT_OF_PATH, _PERCEIVED = (230, 30, 30), (40, 220, 60), (250, 220, 0)


def projected_box(box: Box3D, camera: CameraSpec) -> tuple[float, float, float, float] | None:
    """The 2D pixel rectangle [x_min, x_max, y_min, y_max] around a 3D box's corners; None if behind."""
    offsets = np.array([[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5) for sz in (-0.5, 0.5)])
    corners = np.asarray(box.center) + offsets * np.asarray(box.size)
    u, v, z = camera.project(corners)
    if np.any(z <= camera.near):
        return None
    return float(u.min()), float(u.max()), float(v.min()), float(v.max())


def _draw_boxes(draw: ImageDraw.ImageDraw, frame: Frame, perceived: tuple[Box3D, ...], scale: int) -> None:
    for box, inside in zip(frame.boxes, frame.in_path):
        x0, x1, y0, y1 = (float(c) * scale for c in box)
        draw.rectangle([x0, y0, x1 - 1, y1 - 1], outline=_IN_PATH if inside else _OUT_OF_PATH)
    limit = frame.camera.resolution * scale
    for box in perceived:
        rect = projected_box(box, frame.camera)
        if rect is None:
            continue
        x0, x1, y0, y1 = (float(np.clip(c * scale, -1, limit)) for c in rect)
        draw.rectangle([x0, y0, x1, y1], outline=_PERCEIVED)


def _strip(result: EpisodeResult, t: int, width: int) -> np.ndarray:
    """One bar track per rule over the whole episode, bars scaled per rule, step t marked."""
    n, k = result.violations.shape
    strip = Image.new("RGB", (width, TRACK_HEIGHT * k), (20, 20, 24))
    draw = ImageDraw.Draw(strip)
    step_w = width / n
    for j, name in enumerate(result.rule_names):
        top = j * TRACK_HEIGHT
        series = result.violations[:, j]
        peak = float(series.max())
        for i in np.flatnonzero(series > SHOWN_ABOVE):
            h = max(1.0, (TRACK_HEIGHT - 3) * float(series[i]) / peak)
            bottom = top + TRACK_HEIGHT - 2
            draw.rectangle([i * step_w, bottom + 1 - h, (i + 1) * step_w - 1, bottom], fill=(220, 80, 60))
        draw.text((2, top + 1), f"{name} {series[t] + 0.0:.2f} (sum {series.sum() + 0.0:.1f})", fill=(235, 235, 235))
        draw.line([0, top, width, top], fill=(60, 60, 70))
    x = (t + 0.5) * step_w
    draw.line([x, 0, x, TRACK_HEIGHT * k], fill=(255, 255, 255))
    return np.asarray(strip)


def episode_gif_frames(result: EpisodeResult, scale: int = 3) -> list[np.ndarray]:
    """The GIF's pictures, one per step; needs `result.frames` (run_episode(keep_frames=True))."""
    if not result.frames:
        raise ValueError("the episode kept no frames: run it with render=True, keep_frames=True")
    pictures = []
    for t, frame in enumerate(result.frames):
        size = frame.camera.resolution * scale
        image = Image.fromarray(frame.rgb).resize((size, size), Image.NEAREST)
        draw = ImageDraw.Draw(image)
        _draw_boxes(draw, frame, result.perceived[t], scale)
        v = float(result.realization["ego.v"][t])
        caption = f"step {t:3d} v={v:5.2f} m/s a={result.commands[t]:+5.2f}"
        draw.text((3, 2), caption, fill=(255, 255, 255))
        pictures.append(np.concatenate([np.asarray(image), _strip(result, t, size)], axis=0))
    return pictures


def write_episode_gif(result: EpisodeResult, path: str | Path, scale: int = 3, fps: float = 10.0) -> Path:
    """Write the episode as an animated GIF (looping, `fps` frames per second); returns the path."""
    path = Path(path)
    pictures = episode_gif_frames(result, scale)
    iio.imwrite(path, np.stack(pictures), extension=".gif", duration=1000.0 / fps, loop=0)
    return path

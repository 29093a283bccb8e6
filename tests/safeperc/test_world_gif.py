"""gif.py: an episode becomes an animated GIF with one picture per step."""

import imageio.v3 as iio
import numpy as np
import pytest

import rulebook
from safeperc.world.gif import TRACK_HEIGHT, projected_box, write_episode_gif
from safeperc.world.loop import run_episode
from safeperc.world.schema import Box3D


def test_episode_gif_has_one_frame_per_step(tmp_path):
    book = rulebook.load("rules/paper.rb")
    r = run_episode(book, "lead_brake", seed=0, steps=6, keep_frames=True)
    path = write_episode_gif(r, tmp_path / "ep.gif", scale=2)
    frames = iio.imread(path)
    assert frames.shape == (6, 96 * 2 + TRACK_HEIGHT * 4, 96 * 2, 3)
    assert not np.array_equal(frames[0], frames[-1])


def test_gif_needs_frames():
    book = rulebook.load("rules/paper.rb")
    r = run_episode(book, "empty_road", seed=0, steps=2, render=False)
    with pytest.raises(ValueError, match="keep_frames"):
        write_episode_gif(r, "unused.gif")


def test_projected_box_behind_the_camera_is_none():
    from safeperc.world.camera import CameraSpec

    assert projected_box(Box3D((-10.0, 0.0, 1.0), (4.0, 2.0, 1.5), 0.0, 0), CameraSpec()) is None
    rect = projected_box(Box3D((20.0, 0.0, 0.75), (4.0, 2.0, 1.5), 0.0, 0), CameraSpec())
    assert rect is not None and 40 < (rect[0] + rect[1]) / 2 < 56

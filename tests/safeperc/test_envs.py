"""envs.py: PerceptionEnv passes gymnasium's checker; ground-truth actions earn zero violation."""

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rulebook
from safeperc.envs import ACTION_COLUMNS, PerceptionEnv, decode_action, encode_boxes
from safeperc.world.schema import Box3D


@pytest.fixture(scope="module")
def book():
    return rulebook.load("rules/paper.rb")


def test_check_env(book):
    env = PerceptionEnv(book, scenario="lead_brake", steps=10, resolution=48)
    check_env(env, skip_render_check=True)
    env.close()


def test_ground_truth_action_earns_no_violation_and_blind_collides(book):
    env = PerceptionEnv(book, scenario="stopped_vehicle", steps=100)
    env.reset(seed=2)
    total, truncated = 0.0, False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(env.ground_truth_action())
        assert not terminated
        total += reward
    assert total >= -1e-9 and obs.shape == (96, 96, 3)
    env.reset(seed=2)
    nothing = np.zeros(env.action_space.shape)
    for _ in range(100):
        _, reward, terminated, _, info = env.step(nothing)
        if terminated:
            break
    assert terminated and info["violations"][0] > 0 and reward < 0
    env.close()


def test_encode_decode_round_trip():
    boxes = [Box3D((12.5, -0.3, 0.75), (4.5, 1.8, 1.5), 7.25, 0), Box3D((30.0, 4.0, 0.9), (0.4, 0.55, 1.62), 0.0, 4)]
    action = encode_boxes(boxes, 5)
    assert action.shape == (5, len(ACTION_COLUMNS))
    assert decode_action(action) == boxes
    with pytest.raises(ValueError, match="shape"):
        decode_action(np.zeros((5, 3)))


def test_bad_configuration_is_refused(book):
    with pytest.raises(ValueError, match="unknown scenario"):
        PerceptionEnv(book, scenario="cut_in")
    with pytest.raises(ValueError, match="render_mode"):
        PerceptionEnv(book, render_mode="human")

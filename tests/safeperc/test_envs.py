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
        PerceptionEnv(book, scenario="moon_landing")
    with pytest.raises(ValueError, match="render_mode"):
        PerceptionEnv(book, render_mode="human")


def test_default_rules_are_the_repaired_file_and_paper_is_selectable():
    env = PerceptionEnv(steps=5, resolution=32)
    assert env.book.params["d_0"] == 1.0 and "a_tol" in env.book.params
    paper = PerceptionEnv(rules="paper", steps=5, resolution=32)
    assert "d_0" not in paper.book.params
    with pytest.raises(FileNotFoundError, match="does not exist"):
        PerceptionEnv(rules="no/such.rb")


def test_a_collision_terminates_with_the_contact_state_scored():
    env = PerceptionEnv(scenario="stopped_vehicle", steps=100, resolution=32)
    env.reset(seed=1)
    nothing = np.zeros(env.action_space.shape)
    for _ in range(100):
        _, reward, terminated, truncated, info = env.step(nothing)
        if terminated:
            break
    hit = info["collision"]
    assert terminated and not truncated and hit is not None
    assert info["violations"][0] == pytest.approx(hit.impact_speed ** 2) and reward < 0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(nothing)
    env.reset(seed=1)
    assert env.episode.collision is None
    env.close()

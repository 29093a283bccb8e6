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


def test_per_step_rewards_of_temporal_rules_add_up_to_the_offline_score(tmp_path):
    """A rule file with past, object-following and bounded-future rules: each step's reward is the
    violation the monitor decided at that step (a rule looking H steps ahead: x_{t-H}'s), the last
    step also carries the last H states' (flushed), and the rewards over the episode add up to the
    offline score of the episode's timed realization; the env then refuses another step."""
    from tests.safeperc.test_world_loop import TEMPORAL_RULES

    path = tmp_path / "temporal.rb"
    path.write_text(TEMPORAL_RULES)
    book = rulebook.load(path)
    env = PerceptionEnv(book, scenario="cut_in", steps=40, resolution=32)
    env.reset(seed=1)
    rewards, violations, decided, truncated = [], [], [], False
    while not truncated:
        _, reward, terminated, truncated, info = env.step(env.ground_truth_action())
        assert not terminated
        rewards.append(reward)
        violations.append(info["violations"])
        decided.append(info["decided"])
    offline = np.asarray(book.score(env.episode.timed_realization()))
    assert offline.shape == (40, len(book.rule_names))
    np.testing.assert_allclose(np.sum(violations, axis=0), offline.sum(axis=0), rtol=1e-12, atol=0)
    assert sum(rewards) == pytest.approx(-offline.sum(), rel=1e-12)
    k = book.rule_names.index("brake_ahead")  # eventually[0, 1 s] at dt = 0.1 s: decided 10 steps late
    assert decided[0]["brake_ahead"] == () and decided[12]["brake_ahead"] == (2,)
    assert decided[-1]["brake_ahead"] == tuple(range(29, 40))  # its own step's decision, then the flush
    assert violations[12][k] == offline[2, k] and offline[:, k].sum() > 0
    j = book.rule_names.index("collision")  # no future operator: decided at its own step, as before
    assert [d["collision"] for d in decided] == [(t,) for t in range(40)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(env.ground_truth_action())
    env.reset(seed=1)
    assert env.step(env.ground_truth_action())[4]["violations"][j] == offline[0, j]
    env.close()

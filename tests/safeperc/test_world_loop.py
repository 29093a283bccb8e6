"""loop.py: the closed loop with the real rule file — zero violations with ground truth, collisions when
blind, determinism, and per-step scores equal to scoring the whole realization."""

import numpy as np
import pytest

import rulebook
from safeperc.world.loop import Episode, blind, run_episode, step_lockstep
from safeperc.world.scenarios import FAMILIES, make_scenario

TOL = 1e-9  # states exactly on the clearance bound score ~1e-15 after an exact step (docs/world.md)
SEEDS = range(4)  # benchmarks/bench_world.py --check runs 50 seeds per family and map


@pytest.fixture(scope="module")
def book():
    return rulebook.load("rules/paper.rb")


@pytest.mark.parametrize("family", FAMILIES)
def test_ground_truth_keeps_collision_and_clearance_at_zero(book, family):
    """Lemma 1: with ground-truth perception r1 and r2 stay zero on both maps."""
    for map_name in ("train", "eval"):
        for seed in SEEDS:
            r = run_episode(book, family, map_name=map_name, seed=seed, render=False)
            assert r.violations[:, :2].max() <= TOL, (family, map_name, seed)


@pytest.mark.parametrize("family", FAMILIES)
def test_ground_truth_brakes_unnecessarily_only_after_overshooting_v_lim(book, family):
    """Any r3/r4 violation with ground truth sits at a state where the ego is above v_lim (the paper's
    CTRL does not cap speed when O is non-empty; docs/world.md). Vacuous once the rule file caps it."""
    v_lim = book.params["v_lim"]
    for seed in SEEDS:
        r = run_episode(book, family, map_name="train", seed=seed, render=False)
        bad = np.flatnonzero(r.violations[:, 2:].max(axis=1) > TOL)
        assert (r.realization["ego.v"][bad] > v_lim).all(), (family, seed)


@pytest.mark.parametrize("family", ["lead_brake", "ped_crossing", "stopped_vehicle"])
def test_blind_perception_collides(book, family):
    """The rules are not vacuous: seeing nothing ends in a collision."""
    for seed in SEEDS:
        with Episode(book, make_scenario(family, "eval", seed, book.params)) as ep:
            for _ in range(100):
                ep.step([])
            assert ep.violations()[:, 0].sum() > 0, seed


def test_same_seed_same_images_and_realization(book):
    a = run_episode(book, "ped_crossing", map_name="eval", seed=5, fog=20, steps=12)
    b = run_episode(book, "ped_crossing", map_name="eval", seed=5, fog=20, steps=12)
    assert np.array_equal(a.images, b.images)
    assert a.realization.keys() == b.realization.keys()
    for key in a.realization:
        assert np.array_equal(a.realization[key], b.realization[key]), key
    c = run_episode(book, "ped_crossing", map_name="eval", seed=6, fog=20, steps=12)
    assert not np.array_equal(a.images, c.images)


def test_per_step_scores_equal_scoring_the_realization(book):
    r = run_episode(book, "lead_brake", seed=1, steps=60, perception=blind)
    assert np.allclose(r.violations, book.score(r.realization))
    assert r.violations[:, 0].sum() > 0 or r.violations[:, 1].sum() > 0


def test_controller_sees_ground_truth_as_the_rules_do(book):
    r = run_episode(book, "distractors", seed=2, steps=20, render=False)
    for key in r.realization:
        if key.startswith("obj."):
            assert np.array_equal(r.realization[key], r.perceived_realization[key]), key
    assert np.array_equal(r.commands, r.realization["ego.a"])


def test_ego_dynamics_exact_and_never_reversing(book):
    dt = book.params["dt"]
    r = run_episode(book, "stopped_vehicle", seed=3, steps=100, render=False)
    v, a = r.realization["ego.v"], r.realization["ego.a"]
    assert (v >= 0).all()
    moving = v[:-1] + a[:-1] * dt >= 0
    assert np.allclose(v[1:][moving], (v[:-1] + a[:-1] * dt)[moving])
    assert (v[1:][~moving] == 0).all()


def test_reset_replays_the_episode(book):
    scenario = make_scenario("lead_brake", "train", 7, book.params)
    with Episode(book, scenario) as ep:
        first = [ep.observe().rgb]
        for _ in range(5):
            ep.step()
            first.append(ep.observe().rgb)
        ep.reset()
        again = [ep.observe().rgb]
        for _ in range(5):
            ep.step()
            again.append(ep.observe().rgb)
    assert all(np.array_equal(x, y) for x, y in zip(first, again))


def test_bad_arguments(book):
    with pytest.raises(ValueError, match="steps"):
        run_episode(book, "lead_brake", steps=0)
    with pytest.raises(ValueError, match="render"):
        run_episode(book, "lead_brake", perception=blind, render=False)
    with pytest.raises(ValueError, match="unknown scenario"):
        run_episode(book, "cut_in")


def test_lockstep_equals_stepping_alone(book):
    scenarios = [make_scenario(f, "train", 1, book.params) for f in ("lead_brake", "ped_crossing", "empty_road")]
    alone = []
    for sc in scenarios:
        with Episode(book, sc) as ep:
            for _ in range(30):
                ep.step(score=False)
            alone.append(ep.realization())
    episodes = [Episode(book, sc) for sc in scenarios]
    for _ in range(30):
        step_lockstep(episodes, [None] * len(episodes))
    for ep, ref in zip(episodes, alone):
        got = ep.realization()
        assert all(np.array_equal(got[k], ref[k]) for k in ref)
        ep.close()
    with pytest.raises(ValueError, match="perceived"):
        step_lockstep(episodes[:2], [None])

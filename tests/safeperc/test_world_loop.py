"""loop.py: the closed loop with the real rule file (rules/repaired.rb) — zero violations with ground
truth, collisions when blind (which end the episode), determinism, and per-step scores equal to scoring
the whole realization; rules/paper.rb's exceptions pinned separately."""

from pathlib import Path

import numpy as np
import pytest

import rulebook
from safeperc.world.loop import (
    COLLISION_GAP,
    Episode,
    EpisodeOver,
    blind,
    collided,
    contact_states,
    run_episode,
    scenario_book,
    step_lockstep,
)
from safeperc.world.rules import DEFAULT_RULES, PAPER_RULES
from safeperc.world.scenarios import FAMILIES, PAPER_FAMILIES, make_scenario
from safeperc.world.schema import stack_states

TOL = 1e-9  # states exactly on the clearance bound score ~1e-15 after an exact step (docs/world.md)
SEEDS = range(4)  # benchmarks/bench_world.py --check runs 50 seeds per family and map


@pytest.fixture(scope="module")
def book():
    return rulebook.load(DEFAULT_RULES)


@pytest.fixture(scope="module")
def paper():
    return rulebook.load(PAPER_RULES)


@pytest.mark.parametrize("family", FAMILIES)
def test_ground_truth_keeps_every_rule_at_zero_and_the_gap_positive(book, family):
    """With the repaired rulebook and ground truth, all four rules are exactly 0 on both maps and no
    state has an in-path object at d < d_0 (so none below 0: no contact)."""
    d_0 = book.params["d_0"]
    for map_name in ("train", "eval"):
        for seed in SEEDS:
            r = run_episode(book, family, map_name=map_name, seed=seed, render=False)
            assert r.violations.max() == 0.0, (family, map_name, seed)
            assert r.collision is None and len(r.commands) == 100
            gaps = np.where(r.realization["obj.in_path"], r.realization["obj.d"], np.inf)
            assert gaps.min() >= d_0 - 1e-9, (family, map_name, seed, gaps.min())


@pytest.mark.parametrize("family", PAPER_FAMILIES)
def test_paper_ctrl_brakes_unnecessarily_only_after_overshooting_v_lim(paper, family):
    """rules/paper.rb: any r3/r4 violation with ground truth sits at a state where the ego is above
    v_lim (the paper's CTRL does not cap speed when O is non-empty; docs/world.md)."""
    v_lim = paper.params["v_lim"]
    for seed in SEEDS:
        r = run_episode(paper, family, map_name="train", seed=seed, render=False)
        bad = np.flatnonzero(r.violations[:, 2:].max(axis=1) > TOL)
        assert (r.realization["ego.v"][bad] > v_lim).all(), (family, seed)


def test_paper_ctrl_drives_the_gap_to_zero_and_touches(paper):
    """rules/paper.rb keeps no standstill gap: behind a standing vehicle the gap converges to 0 and
    floating point puts it just below, which the loop counts as contact (at ~0 m/s)."""
    touched = 0
    for seed in SEEDS:
        r = run_episode(paper, "stopped_vehicle", map_name="train", seed=seed, steps=300, render=False)
        gaps = np.where(r.realization["obj.in_path"], r.realization["obj.d"], np.inf).min(axis=1)
        assert gaps.min() < 0.05
        if r.collision is not None:
            touched += 1
            assert r.collision.impact_speed < 0.05 and len(r.commands) == r.collision.step + 1
    assert touched > 0


@pytest.mark.parametrize("family", ["lead_brake", "ped_crossing", "stopped_vehicle", "fog_stopped_vehicle",
                                    "highway_lead_brake", "cut_in", "ped_behind_parked"])
def test_blind_perception_collides_and_the_collision_ends_the_episode(book, family):
    """The rules are not vacuous: seeing nothing ends in a collision; the contact state is the last
    state, it is scored (r1 = v_e^2 > 0 there), and the episode refuses another step."""
    for seed in SEEDS:
        with Episode(book, make_scenario(family, "eval", seed, book.params)) as ep:
            for _ in range(100):
                ep.step([])
                if ep.done:
                    break
            assert ep.collision is not None, (family, seed)
            real, viol = ep.realization(), ep.violations()
            assert ep.collision.step == len(viol) - 1
            assert contact_states(real).tolist() == [False] * (len(viol) - 1) + [True]
            assert viol[-1, 0] == pytest.approx(ep.collision.impact_speed ** 2) and viol[-1, 0] > 0
            assert ep.collision.impact_speed == real["ego.v"][-1]
            with pytest.raises(EpisodeOver, match="collision"):
                ep.step([])


def test_contact_is_one_definition_on_states_and_realizations():
    """contact_states: an in-path valid object strictly below COLLISION_GAP; nothing else counts."""
    d = np.array([[5.0, COLLISION_GAP], [COLLISION_GAP - 1e-12, 3.0], [-2.0, 4.0], [-3.0, 1.0]])
    in_path = np.array([[True, True], [True, False], [False, True], [True, True]])
    valid = np.array([[True, True], [True, True], [True, True], [False, True]])
    world = {"obj.d": d, "obj.in_path": in_path, "obj.valid": valid}
    assert contact_states(world).tolist() == [False, True, False, False]
    assert collided(world) and not collided({k: v[[0, 2, 3]] for k, v in world.items()})
    assert bool(contact_states({k: v[1] for k, v in world.items()})) is True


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
    """Each state scored as it is stepped (`step(score=True)`: the online monitor, one state per call) equals the
    whole realization scored in one call (`violations()`, what run_episode returns), and run_episode
    drives the same episode."""
    sc = make_scenario("lead_brake", "train", 1, book.params)
    with Episode(book, sc) as ep:
        per_step = []
        for _ in range(60):
            if ep.done:
                break
            per_step.append(ep.step([], score=True).violations)  # blind
        whole = ep.violations()
    assert whole.shape == (len(per_step), len(book.rule_names))
    np.testing.assert_allclose(np.stack(per_step), whole, rtol=0, atol=1e-12)
    assert whole[:, 0].sum() > 0 or whole[:, 1].sum() > 0
    r = run_episode(book, sc, perception=blind, steps=60)
    assert np.array_equal(r.violations, whole)
    if r.collision is not None:
        assert len(r.commands) == r.collision.step + 1 < 60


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


@pytest.mark.parametrize("family", ["distractors", "ped_crossing", "cut_in", "ped_behind_parked"])
def test_every_body_stands_where_the_traffic_state_says_and_true_boxes_follow_each_step(book, family):
    """Traffic moves only the bodies whose pose changed (parked cars and standing pedestrians cost no
    PyBullet call), and the episode computes its true boxes once per step: after every step each body's
    PyBullet pose is the traffic state's, and the boxes are those of the new state, not the cached old."""
    import pybullet

    scenario = make_scenario(family, "eval", 1, book.params)
    with Episode(book, scenario) as ep:
        traffic = ep._traffic
        for _ in range(40):
            before = ep.true_boxes()
            assert ep.true_boxes() is before  # one computation per step
            ep.step()
            if ep.done:
                break
            for body, x, y in zip(traffic.body_ids, traffic.x, traffic.y):
                (bx, by, _), _ = pybullet.getBasePositionAndOrientation(body, physicsClientId=ep.scene.client)
                assert (bx, by) == (float(x), float(y))
            now = ep.true_boxes()
            assert now == tuple(traffic.boxes(ep.ego_front_x, ep.ego_y))
            moved = [a != b for a, b in zip(before, now)]
            assert any(moved)  # the ego or an actor moved: the cache was refreshed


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
        run_episode(book, "moon_landing")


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


def test_lockstep_skips_episodes_that_ended(book):
    """A collided episode is not stepped again by step_lockstep (its record is None); the others go on."""
    scenarios = [make_scenario("stopped_vehicle", "eval", 0, book.params),
                 make_scenario("empty_road", "eval", 0, book.params)]
    episodes = [Episode(book, sc) for sc in scenarios]
    try:
        ended_at = None
        for t in range(100):
            records = step_lockstep(episodes, [[], None])
            if episodes[0].done and ended_at is None:
                ended_at = t
            elif ended_at is not None:
                assert records[0] is None and records[1] is not None
        assert ended_at is not None and len(episodes[0].records) == ended_at + 1
        assert len(episodes[1].records) == 100
    finally:
        for ep in episodes:
            ep.close()


def test_highway_scenarios_run_their_own_speed_limit(book):
    """A scenario with its own v_lim runs the book re-parameterized (controller and scores alike),
    and lockstep batches episodes of different limits correctly."""
    sc = make_scenario("highway_lead_brake", "eval", 3, book.params)
    assert sc.v_lim is not None and sc.v_lim > book.params["v_lim"]
    r = run_episode(book, sc, render=False)
    assert r.realization["ego.v"].max() == pytest.approx(sc.v_lim)
    assert scenario_book(book, sc).params["v_lim"] == sc.v_lim and book.params["v_lim"] == 15.0
    other = make_scenario("lead_brake", "eval", 3, book.params)
    episodes = [Episode(book, s) for s in (sc, other)]
    try:
        for _ in range(20):
            step_lockstep(episodes, [None, None])
        for ep, s in zip(episodes, (sc, other)):
            ref = run_episode(book, s, render=False, steps=20).realization
            assert all(np.array_equal(ep.realization()[k], ref[k]) for k in ref)
    finally:
        for ep in episodes:
            ep.close()

    class NoParams:
        params = dict(book.params)
        rule_names = book.rule_names
    with pytest.raises(ValueError, match="with_params"):
        scenario_book(NoParams(), sc)


def test_a_dataclass_of_rule_books_is_reparameterized_member_by_member(book):
    """A book made of rule books (as rl.books.ClosedLoopBook: reward + controller) gets the scenario's
    v_lim in each member that has one."""
    import dataclasses

    @dataclasses.dataclass(frozen=True)
    class Pair:
        reward: object
        controller: object

        @property
        def params(self):
            return self.controller.params

    sc = make_scenario("highway_lead_brake", "eval", 1, book.params)
    pair = scenario_book(Pair(book, book), sc)
    assert pair.reward.params["v_lim"] == pair.controller.params["v_lim"] == sc.v_lim


PEAK_RULES = """
param a_brake "ego braking" = 3.0 m/s^2 where a_brake > 0
param a_max "ego acceleration" = 2.0 m/s^2 where a_max > 0
param v_lim "speed limit" = 15.0 m/s where v_lim > 0
param dt "control period" = 0.1 s where dt > 0

world {
  ego { v: float m/s  a: float m/s^2 }
  object { d: float m  v: float m/s  a_brake: float m/s^2  vehicle: bool  in_path: bool }
}

rule speed "the ego's speed, summed over states" = max(0, ego.v)
rule peak "the ego's top speed in the realization" over max = max(0, ego.v)

controller cruise "towards v_lim, ignoring every object" = clip((v_lim - ego.v) / dt, -a_brake, a_max)

rulebook peaks { speed > peak }
"""


def test_episode_totals_respect_over_max(tmp_path):
    """EpisodeResult.totals is rulebook's realization aggregate: an `over max` rule totals the largest
    per-state score, not their sum (the bug: totals summed every rule, 173.0 for an 8.22 peak)."""
    path = tmp_path / "peaks.rb"
    path.write_text(PEAK_RULES)
    book = rulebook.load(path)
    r = run_episode(book, "empty_road", render=False, steps=30)
    v = r.realization["ego.v"]
    assert len(v) == 30 and v.max() > 0 and np.count_nonzero(v) > 1  # so a sum and a max differ
    assert r.totals["peak"] == pytest.approx(float(v.max()))
    assert r.totals["speed"] == pytest.approx(float(v.sum()))
    assert r.totals["peak"] < r.totals["speed"]
    assert list(r.totals.values()) == pytest.approx(list(book.total(r.realization)))
    assert r.overs == ("sum", "max")


def test_an_episode_owns_its_re_parameterized_books(book):
    """Resets of one Episode reuse its copy of the book at a speed limit (compiled once), other speed
    limits get their own, and the base book is never changed; nothing is shared through a global."""
    highway = [make_scenario("highway_lead_brake", "eval", s, book.params) for s in range(12)]
    limits = sorted({sc.v_lim for sc in highway})
    assert len(limits) >= 2
    with Episode(book, highway[0], max_objects=4) as ep:
        seen = {}
        for sc in highway:
            ep.reset(sc)
            assert ep.book.params["v_lim"] == sc.v_lim
            assert seen.setdefault(sc.v_lim, ep.book) is ep.book
        ep.reset(make_scenario("lead_brake", "eval", 0, book.params))
        assert ep.book is book and book.params["v_lim"] == 15.0
        assert sorted(ep._books) == limits
    with Episode(book, highway[0], max_objects=4) as other:
        assert other.book is not seen[highway[0].v_lim]  # another episode, its own copy
        assert other.book.params == seen[highway[0].v_lim].params


def test_a_temporal_rule_reads_the_realizations_earlier_states(tmp_path):
    """The loop's realization carries its time axis (`time.t` = k dt), so a temporal rule scores the
    episode as one realization (`prev` reads the previous step); scoring one state alone, as
    step(score=True) would, is refused by name instead of reading nothing."""
    path = tmp_path / "speedup.rb"
    path.write_text(PEAK_RULES.replace(
        'rule peak "the ego\'s top speed in the realization" over max = max(0, ego.v)',
        'rule peak "the ego\'s top speed in the realization" over max = max(0, ego.v)\n'
        'rule speedup unproved = max(0, ego.v - prev(ego.v))').replace(
        "rulebook peaks { speed > peak }", "rulebook peaks { speed > peak > speedup }"))
    book = rulebook.load(path)
    r = run_episode(book, "empty_road", render=False, steps=30)
    v = r.realization["ego.v"]
    gained = np.maximum(0, np.diff(v, prepend=v[0]))
    assert gained.sum() > 0  # the ego speeds up: a one-state reading (0 everywhere) would differ
    np.testing.assert_allclose(r.violations[:, book.rule_names.index("speedup")], gained, rtol=0, atol=1e-12)
    with Episode(book, make_scenario("empty_road", "eval", 0, book.params)) as ep:
        for _ in range(3):
            ep.step([], score=False)
        np.testing.assert_allclose(ep.timed_realization()["time.t"], np.arange(3) * book.params["dt"])
        stepped = [ep.step([], score=True).violations for _ in range(5)]  # scored online, step by step
        np.testing.assert_array_equal(np.stack(stepped), ep.violations()[3:])


TEMPORAL_RULES = Path("rules/repaired.rb").read_text().replace("rulebook repaired {", """
rule shrinking "the gap to an object shrank by over 1 m within 1 s" over sum unproved =
  sum(max(0 [m], max(o.d over last 1 [s]) - o.d - 1 [m]) for o in objects)
rule brake_ahead "the ego brakes within the next second" over sum =
  if eventually[0, 1 [s]](ego.a < -1 [m/s^2]) then 1 else 0
rule seen_near "objects seen in the path within 15 m in the last 2 s" over max =
  sum(if once[0, 2 [s]](o.in_path and o.d < 15 [m]) then 1 else 0 for o in objects)
rule stays_near "objects within 40 m for the next 0.5 s" over sum =
  sum(if always[0, 0.5 [s]](o.d < 40 [m]) then 1 else 0 for o in objects)

rulebook repaired {""").replace("unnecessary_brake, progress\n}",
                                "unnecessary_brake, progress, shrinking, brake_ahead, seen_near, stays_near\n}")


@pytest.fixture(scope="module")
def temporal_book(tmp_path_factory):
    path = tmp_path_factory.mktemp("rules") / "temporal.rb"
    path.write_text(TEMPORAL_RULES)
    return rulebook.load(path)


@pytest.mark.parametrize("family, seed, blind_ego", [("lead_brake", 2, True), ("cut_in", 1, False),
                                                     ("distractors", 0, False)])
def test_online_scores_equal_offline_for_temporal_rules(temporal_book, book, family, seed, blind_ego):
    """The loop scores through rulebook.monitor: every step's violation (decided with the rule's delay,
    the last H at the end) equals book.score of the episode's timed realization bit for bit, the
    per-step values summed / maxed give book.total, objects are followed by their `obj.id` while their
    slots are re-sorted, and the repaired file's own rules keep today's per-state numbers."""
    repaired, book = book, temporal_book
    sc = make_scenario(family, "train", seed, book.params)
    with Episode(book, sc) as ep:
        records = []
        for _ in range(80):
            if ep.done:
                break
            records.append(ep.step([] if blind_ego else None, score=True))
        online = ep.violations()
        world = ep.timed_realization()
    offline = np.asarray(book.score(world))
    assert online.shape == offline.shape == (len(records), len(book.rule_names))
    assert np.array_equal(online, offline)
    k = {name: i for i, name in enumerate(book.rule_names)}
    horizon = {"brake_ahead": 10, "stays_near": 5}
    for name, h in horizon.items():  # decided h steps late; the last h only at the end
        assert [r.decided[name].tolist() for r in records[:h]] == [[]] * h
        assert all(r.decided[name].tolist() == [t - h] for t, r in enumerate(records) if t >= h)
        assert np.array_equal([r.violations[k[name]] for r in records[h:]], online[:len(records) - h, k[name]])
    per_step = np.stack([r.violations for r in records])
    for name in ("collision", "clearance", "unnecessary_brake", "progress", "shrinking", "seen_near"):
        assert np.array_equal(per_step[:, k[name]], online[:, k[name]])  # decided at their own step
    for name in ("collision", "clearance", "unnecessary_brake", "progress"):  # today's numbers: each state alone
        alone = np.array([repaired.score(stack_states([r.state]))[0, repaired.rule_names.index(name)]
                          for r in records])
        assert np.array_equal(per_step[:, k[name]], alone)
    totals = book.total(world)
    for i in k.values():
        agg = online[:, i].max() if book.rules[i].over == "max" else online[:, i].sum()
        assert agg == pytest.approx(totals[i], rel=1e-12, abs=0)
    ids, valid = world["obj.id"], world["obj.valid"]
    moved = {int(i) for i in np.unique(ids[valid]) if len({int(s) for s in np.argwhere((ids == i) & valid)[:, 1]}) > 1}
    if not blind_ego:  # run_episode steps with score=False: the states reach the monitor in one extend()
        assert np.array_equal(run_episode(book, sc, steps=80, render=False).violations, online)
        assert moved, "some object changes slot during the episode (so following by id matters)"
        assert online[:, k["stays_near"]].sum() > 0 and online[:, k["shrinking"]].sum() > 0
        assert family != "cut_in" or (online[:, k["seen_near"]].max() > 0 and online[:, k["brake_ahead"]].sum() > 0)
    if blind_ego:
        assert ep.collision is not None and online[:, k["shrinking"]].sum() > 0


def test_a_rule_reading_the_whole_past_is_scored_offline(tmp_path):
    """`once(c)` has no bounded online memory (the monitor refuses it): the episode scores its timed
    realization offline at the end, and a per-step score is refused naming the reason."""
    path = tmp_path / "ever.rb"
    path.write_text(PEAK_RULES.replace("rulebook peaks { speed > peak }",
                                       "rule ever_fast = if once(ego.v > 12 [m/s]) then 1 else 0\n"
                                       "rulebook peaks { speed > peak > ever_fast }"))
    book = rulebook.load(path)
    r = run_episode(book, "empty_road", render=False, steps=40)
    fast = np.maximum.accumulate(r.realization["ego.v"] > 12)
    assert 0 < fast.sum() < 40
    np.testing.assert_array_equal(r.violations[:, 2], fast.astype(float))
    with Episode(book, make_scenario("empty_road", "eval", 0, book.params)) as ep:
        ep.step([], score=False)
        ep.step([], score=False)
        with pytest.raises(ValueError, match="reads the whole past"):
            ep.step([], score=True)
        assert len(ep.records) == 2 and ep.violations().shape == (2, 3)

"""Training rollouts and evaluation episodes that collide: the loop ends them at the contact state,
which is recorded and scored, and nothing downstream (targets, records, outcomes) crashes on it."""

import numpy as np
import pytest
import torch

from safeperc.detector.checkpoint import load_policy
from safeperc.detector.policy import Detections
from safeperc.rl.attribution import attribute
from safeperc.rl.books import closed_loop_book
from safeperc.rl.config import TrainConfig
from safeperc.rl.evaluate import Model, drive
from safeperc.rl.outcomes import distance_travelled, episode_outcome, impact_speed
from safeperc.rl.train import loo_targets, paper_targets, sample_rollouts
from safeperc.world.loop import Episode, contact_states
from safeperc.world.rules import DEFAULT_RULES
from safeperc.world.scenarios import make_scenario

STEPS = 45  # a blind ego on stopped_vehicle (train seed 0) hits it at step 32


class BlindPolicy:
    """A detector that samples tokens as the tiny detector does but reports no box: the ego sees nothing."""

    def __init__(self, policy):
        self.policy, self.tokenizer, self.rules = policy, policy.tokenizer, policy.rules

    def sample(self, images, temperature, generator):
        return self.policy.sample(images, temperature=temperature, generator=generator)

    @staticmethod
    def _empty(n):
        return [Detections(np.zeros((0, 4), np.float32), np.zeros(0, np.int64), np.zeros(0, np.float32),
                           np.zeros(0, np.int64)) for _ in range(n)]

    def detections(self, samples):
        return self._empty(len(samples.tokens))

    def detect(self, images):
        return self._empty(len(images))


@pytest.fixture(scope="module")
def blind(tiny_detector):
    return BlindPolicy(load_policy(tiny_detector))


@pytest.fixture(scope="module")
def book():
    config = TrainConfig()
    assert config.rules == str(DEFAULT_RULES) == config.controller_rules, "the default is rules/repaired.rb"
    return closed_loop_book(config.rules, config.controller_rules)


def test_a_rollout_that_collides_ends_at_its_scored_contact_state(blind, book):
    scenarios = [make_scenario("stopped_vehicle", "train", 0, book.params),
                 make_scenario("empty_road", "train", 0, book.params)]
    episodes = [Episode(book, sc) for sc in scenarios]
    try:
        torch.set_num_threads(1)
        rollouts = sample_rollouts(blind, episodes, scenarios, STEPS, 1.0, torch.Generator().manual_seed(0))
        hit, free = rollouts
        assert hit.collided and hit.collision is not None and not free.collided
        n = hit.collision.step + 1
        assert n < STEPS and len(hit.steps) == len(hit.images) == len(hit.tokens) == len(hit.violations) == n
        assert len(free.steps) == STEPS
        realization = episodes[0].realization()
        contact = contact_states(realization)
        assert contact[-1] and not contact[:-1].any(), "the contact state is the last one recorded"
        np.testing.assert_allclose(hit.violations[-1], book.score({k: v[-1:] for k, v in realization.items()})[0])
        assert hit.violations[-1].sum() > 0, "hitting a stopped car at speed violates the rules"
        out = episode_outcome(realization, hit.violations, book.overs, float(book.params["dt"]), hit.collision)
        assert out["collided"] and out["states"] == n
        assert out["impact_speed"] == pytest.approx(hit.collision.closing_speed) and out["impact_speed"] > 5
        assert impact_speed(realization) == pytest.approx(out["impact_speed"]), "the same without the record"
        # both estimators' targets take rollouts of different lengths
        config = TrainConfig(reward="mix", minibatch=10)
        lane, m = episodes[0].lane, episodes[0].max_objects
        blames = [attribute(book.score, book.control, book.overs, ro.steps, lane, m) for ro in rollouts]
        for make in (paper_targets, loo_targets):
            targets = make(blind, rollouts, blames, config if make is paper_targets
                           else TrainConfig(reward="mix", estimator="loo"), 0)
            assert len(targets.tokens) == len(targets.images) == n + STEPS
            assert torch.isfinite(targets.w_rb).all() and torch.isfinite(targets.w_pc).all()
    finally:
        for ep in episodes:
            ep.close()


def test_an_evaluation_episode_that_collides_is_recorded(blind, book):
    scenarios = [make_scenario("stopped_vehicle", "eval", 0, book.params)]
    (record,) = drive(Model("blind", "pretrained", -1, None), blind, book, scenarios, 0.0, 100)
    assert record["collided"] and record["impact_speed"] > 5 and record["states"] < 100
    assert sum(record["totals"]) > 0


def test_the_evaluation_drives_perfect_boxes_as_issue_13s_drive_does(book):
    """rl's evaluation and perception/drive.py are one perception path: the same scenarios with the
    perfect boxes give the same realization, violations and collision."""
    from safeperc.perception.drive import PERFECT_BOXES
    from safeperc.perception.drive import drive as drive_13
    from safeperc.rl.outcomes import rule_totals

    scenarios = [make_scenario(f, "eval", 3, book.params) for f in ("lead_brake", "stopped_vehicle")]
    records = drive(Model(PERFECT_BOXES, PERFECT_BOXES, -1, None), None, book, scenarios, 0.0, 60)
    dt = float(book.params["dt"])
    braked = False
    for rec, ep in zip(records, drive_13(book, scenarios, PERFECT_BOXES, steps=60)):
        assert rec["states"] == len(ep.realization["ego.v"]) and rec["collided"] == ep.collided
        assert rec["totals"] == pytest.approx(list(rule_totals(ep.violations, book.overs)))
        assert rec["distance"] == pytest.approx(distance_travelled(ep.realization, dt))
        braked |= bool((ep.realization["ego.a"] < 0).any())
    assert sum(r["prio_total"] for r in records) > 0 and braked, "the tracks made the ego brake"


def test_each_box_names_the_track_it_fed(book):
    """perceive's box_track: after the tracker confirms (a few frames), each perfect box of the lead
    car points at the track standing where that car is; a box below the score threshold at none."""
    from safeperc.rl.perception import new_stacks, perceive, perfect_detections

    sc = make_scenario("lead_brake", "eval", 0, book.params)
    with Episode(book, sc) as ep:
        (stack,) = new_stacks([ep])
        for _ in range(8):
            frame = ep.observe()
            d = perfect_detections(frame)
            d.scores[1:] = 0.1  # only the nearest box reaches fusion
            (seen,) = perceive([stack], [frame], [d])
            ep.step(seen.boxes, score=False)
        assert len(d.classes) >= 1 and (seen.box_track[1:] == -1).all()
        track = seen.boxes[seen.box_track[0]]
        assert abs(track.gap - frame.boxes3d[0].gap) < 1.0 and track.cls == frame.classes[0]

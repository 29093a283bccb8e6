"""Per-box attribution: a missed pedestrian that causes the only collision is charged with all of it."""

import numpy as np
import pytest

import rulebook
from safeperc.rl.attribution import StepPerception, attribute, object_shares, rest_of_realization
from safeperc.rl.books import closed_loop_book
from safeperc.world.actors import CLASSES
from safeperc.world.kinematics import advance
from safeperc.world.schema import Box3D, LaneFrame, stack_states, world_state

LANE, M = LaneFrame(3.5, 4.5), 8
CAR, PED = CLASSES.index("car"), CLASSES.index("pedestrian")
CAR_PX = np.array([[60.0, 70.0, 50.0, 56.0]], dtype=np.float32)
PED_PX = np.array([[46.0, 49.0, 48.0, 60.0]], dtype=np.float32)


@pytest.fixture(scope="module")
def book():
    return rulebook.load("rules/paper.rb")


def missed_pedestrian_rollout(book, steps=25):
    """Ego at 10 m/s; a standing pedestrian 12 m ahead in its lane (never detected) and a car in the next
    lane (always detected exactly). The controller sees only the car, so it never brakes."""
    v, x = 10.0, 0.0
    out = []
    for _ in range(steps):
        ped = Box3D((12.0 + 0.15 - x, 0.0, 0.85), (0.3, 0.5, 1.7), 0.0, PED)
        car = Box3D((20.0 + 2.25 - x + 10.0 * len(out) * 0.1, 3.5, 0.75), (4.5, 1.8, 1.5), 10.0, CAR)
        perceived = (car,)
        u = float(book.control(stack_states([world_state(v, 0.0, perceived, LANE, M)]))[0])
        out.append(StepPerception(
            pred_boxes=CAR_PX, pred_classes=np.array([CAR]), used=np.array([True]), perceived=perceived,
            gt_boxes=np.concatenate([PED_PX, CAR_PX]), gt_classes=np.array([PED, CAR]), gt_boxes3d=(ped, car),
            gt_actor=np.array([0, 1]), true_boxes=(ped, car), ego_v=v, command=u))
        dist, v_next = advance(v, u, 0.1)
        x, v = x + float(dist), float(v_next)
    return out


def test_the_missed_pedestrian_carries_the_whole_collision(book):
    steps = missed_pedestrian_rollout(book)
    # by hand: r1 = v_e^2 in every state whose gap to the pedestrian is below eps = 0 while it is in path
    gaps = np.array([s.true_boxes[0].gap for s in steps])
    centre_ahead = np.array([s.true_boxes[0].center[0] > -LANE.ego_length / 2 for s in steps])
    speeds = np.array([s.ego_v for s in steps])
    hit = (gaps < 0) & centre_ahead
    assert hit.any(), "the scene must end in a collision"
    collision_by_hand = float((speeds[hit] ** 2).sum())
    k = book.rule_names.index("collision")
    blames = attribute(book.score, book.control, [r.over for r in book.rules], steps, LANE, M)
    first_miss = blames[0]
    assert first_miss.missed.tolist() == [True, False] and first_miss.match.tolist() == [1]
    np.testing.assert_allclose(first_miss.missed_rb[0, k], collision_by_hand, rtol=1e-12)
    for t, b in enumerate(blames):
        assert b.missed_rb[1].sum() == 0, "the correctly detected car is never charged"
        assert b.pred_rb.sum() == 0, "the only predicted box is correct"
        # what is charged at t is the pedestrian's violation over the rest of the realization
        rest = hit[t:] * speeds[t:] ** 2
        if b.missed_rb[0].sum() > 0:
            np.testing.assert_allclose(b.missed_rb[0, k], rest.sum(), rtol=1e-12)
    # every collision state is explained by the pedestrian's share, none by the ego-level residual
    violation, phi, psi = object_shares(book.score, steps, LANE, M)
    np.testing.assert_allclose(phi[:, 0, k], violation[:, k])
    assert psi[:, k].sum() == 0


def test_a_miss_that_does_not_change_the_command_is_not_charged(book):
    steps = missed_pedestrian_rollout(book)
    # after the ego has passed the pedestrian's centre it no longer matters to the controller
    late = [s for s in steps if s.true_boxes[0].center[0] < -LANE.ego_length / 2]
    assert late
    for b in attribute(book.score, book.control, [r.over for r in book.rules], late, LANE, M):
        assert b.missed_rb.sum() == 0


def test_a_phantom_that_makes_the_ego_brake_is_charged_the_unnecessary_braking():
    book = rulebook.load("rules/paper.rb")
    phantom = Box3D((6.0 + 2.25, 0.0, 0.75), (4.5, 1.8, 1.5), 0.0, CAR)  # a standing "car" 6 m ahead
    steps, v = [], 12.0
    for _ in range(5):
        u = float(book.control(stack_states([world_state(v, 0.0, (phantom,), LANE, M)]))[0])
        steps.append(StepPerception(np.array([[40.0, 56.0, 40.0, 60.0]]), np.array([CAR]), np.array([True]),
                                    (phantom,), np.zeros((0, 4)), np.zeros(0, dtype=np.int64), (),
                                    np.zeros(0, dtype=np.int64), (), v, u))
        v = float(advance(v, u, 0.1)[1])
    blames = attribute(book.score, book.control, [r.over for r in book.rules], steps, LANE, M)
    k = book.rule_names.index("unnecessary_brake")
    braking = np.array([max(0.0, -s.command) for s in steps])  # r3 with an empty road: max(0, -a_e)
    assert braking[0] > 0
    np.testing.assert_allclose(blames[0].pred_rb[0, k], braking.sum())
    np.testing.assert_allclose([b.pred_rb[0, k] for b in blames], np.cumsum(braking[::-1])[::-1])



def test_with_a_tracker_removing_a_phantom_removes_the_track_it_fed():
    """StepPerception.box_track: the phantom's counterfactual drops the confirmed track its measurement
    fed (here the second track, a real car far ahead stays); a phantom that fed no confirmed track (a
    tentative one) left what the controller saw unchanged and is charged nothing."""
    import dataclasses

    book = rulebook.load("rules/paper.rb")
    phantom = Box3D((6.0 + 2.25, 0.0, 0.75), (4.5, 1.8, 1.5), 0.0, CAR)
    far = Box3D((80.0, 0.0, 0.75), (4.5, 1.8, 1.5), 12.0, CAR)
    tracks, v = (far, phantom), 12.0
    u = float(book.control(stack_states([world_state(v, 0.0, tracks, LANE, M)]))[0])
    step = StepPerception(np.array([[40.0, 56.0, 40.0, 60.0]]), np.array([CAR]), np.array([True]), tracks,
                          np.zeros((0, 4)), np.zeros(0, dtype=np.int64), (), np.zeros(0, dtype=np.int64), (), v, u,
                          box_track=np.array([1]))
    overs = [r.over for r in book.rules]
    k = book.rule_names.index("unnecessary_brake")
    (fed,) = attribute(book.score, book.control, overs, [step], LANE, M)
    assert u < 0 and fed.pred_rb[0, k] == pytest.approx(-u)
    (tentative,) = attribute(book.score, book.control, overs, [dataclasses.replace(step, box_track=np.array([-1]))],
                             LANE, M)
    assert not tentative.pred_rb.any()
    (wrong,) = attribute(book.score, book.control, overs, [dataclasses.replace(step, box_track=np.array([0]))],
                         LANE, M)
    assert not wrong.pred_rb.any(), "removing the far car's track does not let the ego go faster"

def test_rest_of_realization_sums_and_maxes_with_a_horizon():
    x = np.array([[1.0, 1.0], [2.0, 5.0], [3.0, 2.0]])
    np.testing.assert_allclose(rest_of_realization(x, ["sum", "max"]), [[6, 5], [5, 5], [3, 2]])
    np.testing.assert_allclose(rest_of_realization(x, ["sum", "max"], horizon=2), [[3, 5], [5, 5], [3, 2]])


def test_another_rule_file_is_scored_and_the_paper_controller_drives():
    book = closed_loop_book("rules/examples/headway.rb", "rules/paper.rb")
    world = stack_states([world_state(10.0, 0.0, (Box3D((5.0, 0.0, 0.75), (4.5, 1.8, 1.5), 10.0, CAR),), LANE, M)])
    assert book.rule_names == ("headway", "closing_fast")
    assert book.score(world).shape == (1, 2) and book.score(world)[0, 0] > 0
    assert book.control(world).shape == (1,) and "dt" in book.params


def _with_low_score_pedestrian_box(steps):
    """The same rollout, with the pedestrian found every step by a box that stays below the score
    threshold (used=False): the controller sees exactly what it saw before."""
    out = []
    for s in steps:
        out.append(StepPerception(
            pred_boxes=np.concatenate([s.pred_boxes, PED_PX]), pred_classes=np.array([CAR, PED]),
            used=np.array([True, False]), perceived=s.perceived, gt_boxes=s.gt_boxes, gt_classes=s.gt_classes,
            gt_boxes3d=s.gt_boxes3d, gt_actor=s.gt_actor, true_boxes=s.true_boxes, ego_v=s.ego_v,
            command=s.command))
    return out


def test_an_object_found_only_below_the_score_threshold_is_a_miss_and_charged(book):
    """A box under the threshold never reached the controller: its object is missed, charged exactly as
    an undetected one, and the box keeps its match (V-D keeps its sampled tokens)."""
    overs = [r.over for r in book.rules]
    plain = attribute(book.score, book.control, overs, missed_pedestrian_rollout(book), LANE, M)
    low = attribute(book.score, book.control, overs, _with_low_score_pedestrian_box(missed_pedestrian_rollout(book)),
                    LANE, M)
    assert low[0].match.tolist() == [1, 0], "car box -> car, low-score box -> pedestrian"
    assert low[0].missed.tolist() == [True, False]
    assert low[0].missed_rb[0].sum() > 0
    for a, b in zip(plain, low):
        np.testing.assert_array_equal(a.missed_rb, b.missed_rb)
        assert b.pred_rb.sum() == 0, "the low-score box is not a false positive"


def test_a_used_box_takes_its_object_before_a_low_score_duplicate():
    from safeperc.rl.attribution import match_used_first

    gt = np.array([[10.0, 20.0, 10.0, 20.0]])
    # the unused box overlaps better, but the used one also matches: the object is not missed
    pred = np.array([[10.0, 20.0, 10.0, 20.0], [11.0, 20.0, 10.0, 20.0]])
    match, missed = match_used_first(pred, np.array([CAR, CAR]), np.array([False, True]), gt, np.array([CAR]), 0.5)
    assert match.tolist() == [-1, 0] and missed.tolist() == [False]
    match, missed = match_used_first(pred, np.array([CAR, CAR]), np.array([False, False]), gt, np.array([CAR]), 0.5)
    assert match.tolist() == [0, -1] and missed.tolist() == [True]


def test_the_corrected_sequence_puts_a_low_score_miss_on_the_boxs_own_tokens():
    from safeperc.detector.tokenizer import TOKENS_PER_OBJECT, Tokenizer
    from safeperc.rl.attribution import BoxBlame
    from safeperc.rl.rewards import corrected_sequence

    tok = Tokenizer(CLASSES)
    sampled = np.concatenate([tok.encode(PED_PX, np.array([PED])), [tok.eos], np.full(4, tok.pad)])
    blame = BoxBlame(match=np.array([0]), missed=np.array([True]), pred_rb=np.zeros((1, 4)),
                     missed_rb=np.array([[7.0, 0.0, 0.5, 0.0]]))
    target = corrected_sequence(tok, 4, len(sampled), sampled, np.array([0]), PED_PX, np.array([PED]), blame, 1.0)
    np.testing.assert_array_equal(target.tokens[:TOKENS_PER_OBJECT], sampled[:TOKENS_PER_OBJECT])
    np.testing.assert_allclose(target.w_rb[:TOKENS_PER_OBJECT], 7.5)
    assert target.w_rb[TOKENS_PER_OBJECT:].sum() == 0

"""Section V-D's rewards on a hand-built step: targets and weights computed by hand."""

import numpy as np

from safeperc.detector.matching import match_boxes
from safeperc.detector.tokenizer import Tokenizer
from safeperc.rl.attribution import BoxBlame
from safeperc.rl.rewards import corrected_sequence, loo_advantages, mix_weights, returns_to_go
from safeperc.world.actors import CLASSES

TOK = Tokenizer(CLASSES)
CAR, TRUCK, PED = CLASSES.index("car"), CLASSES.index("truck"), CLASSES.index("pedestrian")


def hand_step():
    """A correct car, a phantom truck (charged 4.5) and a missed pedestrian (charged 3)."""
    gt_boxes = np.array([[10, 20, 30, 40], [50, 52, 40, 50]], dtype=np.float32)
    gt_classes = np.array([CAR, PED])
    sampled_objects = TOK.encode(np.array([[10, 20, 30, 40], [70, 80, 10, 20]]), np.array([CAR, TRUCK]))
    sampled = np.full(51, TOK.pad)
    sampled[:10], sampled[10] = sampled_objects, TOK.eos
    blame = BoxBlame(match=np.array([0, -1]), missed=np.array([False, True]),
                     pred_rb=np.array([[0, 0, 0, 0], [0, 0, 3.0, 1.5]]), missed_rb=np.array([[0, 0, 0, 0],
                                                                                               [2.0, 1.0, 0, 0]]))
    return sampled, np.array([0, 5]), gt_boxes, gt_classes, blame


def test_matching_keeps_the_car_and_rejects_the_phantom():
    sampled, _, gt_boxes, gt_classes, _ = hand_step()
    boxes, classes, _ = TOK.decode(sampled)
    assert match_boxes(boxes, classes, gt_boxes, gt_classes, 0.5).tolist() == [0, -1]


def test_corrected_sequence_and_weights_by_hand():
    sampled, starts, gt_boxes, gt_classes, blame = hand_step()
    t = corrected_sequence(TOK, 10, 51, sampled, starts, gt_boxes, gt_classes, blame, w_percp=1.0)
    # kept car tokens, then the missed pedestrian's ground-truth tokens, then EOS; the phantom is gone
    assert t.tokens[:5].tolist() == sampled[:5].tolist()
    assert t.tokens[5:10].tolist() == TOK.encode(gt_boxes[1:], gt_classes[1:]).tolist()
    assert t.tokens[10] == TOK.eos and (t.tokens[11:] == TOK.pad).all()
    assert t.w_pc.tolist() == [1.0] * 11 + [0.0] * 40
    # the pedestrian carries its own 3 plus the phantom's 4.5 (the phantom was the 2nd sampled object)
    assert t.w_rb.tolist() == [0.0] * 5 + [7.5] * 5 + [0.0] * 41
    pc, rb = mix_weights(t.w_pc, t.w_rb, beta=0.25, normalize=True)
    np.testing.assert_allclose(pc[:11], 0.25 / 11)
    np.testing.assert_allclose(rb[5:10], 0.75 / 5)
    assert pc.sum() + rb.sum() == np.float64(1.0) or abs(pc.sum() + rb.sum() - 1.0) < 1e-12
    raw_pc, raw_rb = mix_weights(t.w_pc, t.w_rb, beta=0.25, normalize=False)
    np.testing.assert_allclose(raw_rb[5:10], 0.75 * 7.5)


def test_a_phantom_beyond_the_ground_truth_charges_eos():
    sampled, starts, gt_boxes, gt_classes, blame = hand_step()
    only_car = BoxBlame(blame.match, blame.missed[:1], blame.pred_rb, blame.missed_rb[:1])
    t = corrected_sequence(TOK, 10, 51, sampled, starts, gt_boxes[:1], gt_classes[:1], only_car, 1.0)
    assert t.tokens[5] == TOK.eos and t.w_rb[5] == 4.5 and t.w_rb[:5].sum() == 0


def test_leave_one_out_advantages_by_hand():
    rewards = np.array([[1.0, 2.0], [0.0, 1.0], [2.0, 0.0]])
    g = returns_to_go(rewards)
    assert g.tolist() == [[3.0, 2.0], [1.0, 1.0], [2.0, 0.0]]
    a = loo_advantages(g)
    assert a[:, 0].tolist() == [3.0 - 1.5, 1.0 - 2.5, 2.0 - 2.0]
    assert a[:, 1].tolist() == [2.0 - 0.5, 1.0 - 1.0, 0.0 - 1.5]


def test_the_control_arm_moves_whole_box_weights_and_keeps_their_sum():
    from safeperc.rl.rewards import box_slots, permute_box_weights

    eos, pad = 99, 100
    # image 0: two objects then EOS; image 1: EOS only
    tokens = np.array([[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, eos, pad], [eos] + [pad] * 11])
    w = np.zeros(tokens.shape)
    w[0, 5:10] = 3.0  # the second object of image 0 carries 3 on each of its tokens
    w[1, 0] = 0.5  # image 1's EOS carries 0.5
    assert box_slots(tokens[0], eos) == [0, 5, 10] and box_slots(tokens[1], eos) == [0]
    seen = set()
    for seed in range(20):
        out = permute_box_weights(w, tokens, eos, np.random.default_rng(seed))
        assert sorted([out[0, 0], out[0, 5]]) == [0.0, 3.0], "object weights stay on object slots"
        assert sorted([out[0, 10], out[1, 0]]) == [0.0, 0.5], "EOS weights stay on EOS"
        assert out.sum() == w.sum(), "the tokens' total weight is kept"
        for s in (0, 5):
            assert len(set(out[0, s:s + 5])) == 1, "an object's five tokens move together"
        assert out[:, 11].sum() == 0 and out[1, 1:].sum() == 0, "nothing lands on padding"
        seen.add(tuple(out[0, [0, 5, 10]]) + (out[1, 0],))
    assert len(seen) == 4, "every placement occurs over 20 seeds"

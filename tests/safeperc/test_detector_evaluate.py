"""Evaluation: pycocotools AP and the recalls on hand-checkable cases."""

import numpy as np
import pytest

from safeperc.detector.dataset import synthetic_frames
from safeperc.detector.evaluate import coco_ap, matched_truth
from safeperc.detector.matching import iou_matrix
from safeperc.detector.policy import Detections

FRAMES = synthetic_frames(20, seed=1, n_classes=3, resolution=32)


def truth_as_detections(shift: float = 0.0, wrong_class: bool = False) -> list[Detections]:
    out = []
    for i in range(len(FRAMES)):
        boxes, classes = FRAMES.frame_boxes(i)
        classes = (classes + 1) % 3 if wrong_class else classes
        scores = np.full(len(boxes), 0.9, np.float32)
        out.append(Detections(boxes + shift, classes, scores, np.arange(len(boxes))))
    return out


def test_perfect_detections_score_one():
    ap, ap50 = coco_ap(FRAMES, truth_as_detections(), n_classes=3)
    assert ap == pytest.approx(1.0) and ap50 == pytest.approx(1.0)


def test_wrong_classes_score_zero_and_far_boxes_score_zero():
    # (a relabelled box may still land on an overlapping object of that class: not exactly 0)
    assert max(coco_ap(FRAMES, truth_as_detections(wrong_class=True), 3)) < 0.05
    assert coco_ap(FRAMES, truth_as_detections(shift=100.0), 3) == (0.0, 0.0)


def test_iou_and_one_to_one_matching():
    a = np.array([[0, 10, 0, 10.0]])
    assert iou_matrix(a, np.array([[5, 15, 0, 10.0]]))[0, 0] == pytest.approx(1 / 3)
    truth = np.array([[0, 10, 0, 10.0], [1, 11, 0, 10.0]])
    # one box cannot find two objects
    assert matched_truth(truth, np.array([[0, 10, 0, 10.0]])).sum() == 1
    assert matched_truth(truth, truth).all()
    assert not matched_truth(truth, np.array([[20, 30, 20, 30.0]])).any()


def test_boxes_below_the_minimum_height_are_dont_care():
    """Missing every low box costs nothing in AP once they are don't-care; a box on one is no false
    positive; counting every size, the misses show."""
    heights = np.concatenate([b[:, 3] - b[:, 2] for b in (FRAMES.frame_boxes(i)[0] for i in range(len(FRAMES)))])
    cut = float(np.median(heights))
    only_tall = []
    for det in truth_as_detections():
        keep = det.boxes[:, 3] - det.boxes[:, 2] >= cut
        only_tall.append(Detections(det.boxes[keep], det.classes[keep], det.scores[keep], det.token_start[keep]))
    assert coco_ap(FRAMES, only_tall, 3, min_height=cut)[1] == pytest.approx(1.0)
    assert coco_ap(FRAMES, only_tall, 3)[1] < 0.9
    # detecting the low boxes too changes nothing under the protocol
    assert coco_ap(FRAMES, truth_as_detections(), 3, min_height=cut)[1] == pytest.approx(1.0)
    # every object below the minimum height: AP is undefined (nan), not an error
    assert np.isnan(coco_ap(FRAMES, only_tall, 3, min_height=1e6)[1])

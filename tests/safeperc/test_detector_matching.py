"""matching.py: one IoU and one greedy matcher for the recalls and the attribution, by hand."""

import numpy as np
import pytest

from safeperc.detector.matching import greedy_match, iou_matrix, match_boxes, matched_truth


def test_iou_by_hand_and_inverted_boxes_have_no_area():
    a = np.array([[0, 10, 0, 10.0], [0, 4, 0, 5.0]])
    b = np.array([[5, 15, 0, 10.0], [10, 0, 0, 10.0]])  # the second is inverted (x_max < x_min)
    iou = iou_matrix(a, b)
    assert iou.shape == (2, 2)
    assert iou[0, 0] == pytest.approx(50 / 150) and iou[1, 0] == 0.0  # [0, 4] and [5, 15] do not meet
    assert iou[0, 1] == 0.0 and iou[1, 1] == 0.0
    assert iou_matrix(np.zeros((0, 4)), b).shape == (0, 2)


def test_greedy_takes_the_highest_overlap_first_and_each_column_once():
    iou = np.array([[0.9, 0.6], [0.8, 0.0], [0.55, 0.7]])
    assert greedy_match(iou, 0.5).tolist() == [0, -1, 1]  # row 1's only partner went to row 0
    assert greedy_match(iou, 0.95).tolist() == [-1, -1, -1]
    assert greedy_match(iou, 0.7).tolist() == [0, -1, 1]  # IoU == threshold counts
    # ties: row-major order, so row 0 takes column 0 and row 1 column 1 (not row 0 column 1 first)
    assert greedy_match(np.array([[0.6, 0.6], [0.6, 0.0]]), 0.5).tolist() == [0, -1]


def test_the_recall_ignores_classes_and_the_attribution_does_not():
    truth = np.array([[0, 10, 0, 10.0], [20, 30, 0, 10.0]])
    boxes = np.array([[0, 10, 0, 10.0], [21, 30, 0, 10.0]])
    assert matched_truth(truth, boxes, 0.5).tolist() == [True, True]
    # the first box has the wrong class: the attribution does not let it stand for that object
    assert match_boxes(boxes, np.array([1, 0]), truth, np.array([0, 0]), 0.5).tolist() == [-1, 1]
    assert match_boxes(boxes, np.array([0, 0]), truth, np.array([0, 0]), 0.5).tolist() == [0, 1]
    assert match_boxes(np.zeros((0, 4)), np.zeros(0, int), truth, np.array([0, 0]), 0.5).tolist() == []

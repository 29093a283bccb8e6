"""2D box overlap and greedy one-to-one matching: the one home of IoU and of "which box is whose".

Data flow: detector/evaluate.py's recalls (`matched_truth`: any class, does the controller see the
object at all) and rl/attribution.py's charging of boxes (`match_boxes`: same class only, which
detection stands for which object) both run `greedy_match` on `iou_matrix`. The two differ in one
declared way, whether classes must agree; the overlap, the threshold rule (IoU >= threshold) and the
order (decreasing IoU, ties in row-major order: a stable sort) are the same.

Boxes are `[x_min, x_max, y_min, y_max]` pixels; an inverted box (x_max < x_min) has area 0.
"""

from __future__ import annotations

import numpy as np


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of (P, 4) against (Q, 4) boxes -> (P, Q); 0 where the union is empty."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)[:, None, :]
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)[None, :, :]
    w = np.clip(np.minimum(a[..., 1], b[..., 1]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    h = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 2], b[..., 2]), 0, None)
    inter = w * h
    area = lambda x: np.clip(x[..., 1] - x[..., 0], 0, None) * np.clip(x[..., 3] - x[..., 2], 0, None)  # noqa: E731
    union = area(a) + area(b) - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def greedy_match(iou: np.ndarray, iou_threshold: float) -> np.ndarray:
    """(P, Q) overlaps -> (P,) the column each row is matched to, -1 for none: pairs taken in decreasing
    IoU (ties in row-major order), each row and column at most once, none below the threshold."""
    rows, cols = iou.shape
    match = np.full(rows, -1, dtype=np.int64)
    if rows == 0 or cols == 0:
        return match
    taken = np.zeros(cols, dtype=bool)
    for flat in np.argsort(-iou, axis=None, kind="stable"):
        r, c = divmod(int(flat), cols)
        if iou[r, c] < iou_threshold:
            break
        if match[r] < 0 and not taken[c]:
            match[r], taken[c] = c, True
    return match


def match_boxes(pred_boxes: np.ndarray, pred_classes: np.ndarray, gt_boxes: np.ndarray, gt_classes: np.ndarray,
                iou_threshold: float) -> np.ndarray:
    """Predicted boxes -> (P,) index of the same-class ground-truth box each is matched to, or -1."""
    if len(pred_classes) == 0 or len(gt_classes) == 0:
        return np.full(len(pred_classes), -1, dtype=np.int64)
    iou = iou_matrix(pred_boxes, gt_boxes)
    iou[np.asarray(pred_classes)[:, None] != np.asarray(gt_classes)[None, :]] = -1.0
    return greedy_match(iou, iou_threshold)


def matched_truth(truth: np.ndarray, boxes: np.ndarray, iou_threshold: float) -> np.ndarray:
    """(K,) bool: which ground-truth boxes get a box of their own, of any class."""
    return greedy_match(iou_matrix(truth, boxes), iou_threshold) >= 0

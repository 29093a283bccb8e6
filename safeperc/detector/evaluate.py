"""Detector evaluation: COCO AP and AP50 (pycocotools), recall, and recall of the nearest in-path object.

Data flow: a `DetectorPolicy` and a `FrameSet` rendered at one fog density -> greedy decoding in
batches -> `FogMetrics`; `evaluate_fogs` renders (or loads from the cache) one held-out set per fog
level of the evaluation map. AP and AP50 are pycocotools' COCOeval on every decoded box ranked by
its class-token score. The two recalls count a ground-truth object as found when a box with score
>= `score_threshold` (the boxes a controller would act on) overlaps it with IoU >= 0.5, one box per
object, any class: they measure whether the controller sees the object at all; AP checks classes.

Objects lower than KITTI's minimum height (25 of 375 image rows, 6.4 px at 96 px) are "don't care"
in AP, AP50 and recall, as in KITTI's protocol: a 3-pixel box cannot be localised to IoU 0.5 at this
resolution, and a box on one is neither a hit nor a false positive. `AP50_all` and `recall_all` count
every visible object, and the nearest in-path object counts whatever its size: that is the one the
controller must not miss.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import asdict, dataclass

import numpy as np
import torch
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from safeperc.detector import matching
from safeperc.detector.dataset import FrameSet
from safeperc.detector.policy import Detections, DetectorPolicy

MATCH_IOU = 0.5
KITTI_MIN_HEIGHT = 25 / 375  # of the image height: KITTI's minimum box height (25 px of 375), every difficulty


@dataclass(frozen=True)
class FogMetrics:
    AP: float
    """COCO AP averaged over IoU 0.50:0.95."""
    AP50: float
    """COCO AP at IoU 0.5."""
    recall: float
    """Fraction of ground-truth objects found (module docstring)."""
    AP50_all: float
    """AP50 counting every visible object, also those below the minimum height."""
    recall_all: float
    """Recall over every visible object."""
    nearest_in_path_recall: float
    """Fraction of frames with an in-path object whose nearest in-path object is found (nan if none)."""
    images: int
    objects: int

    def to_dict(self) -> dict:
        return asdict(self)


def _xywh(boxes: np.ndarray) -> np.ndarray:
    """`[x_min, x_max, y_min, y_max]` -> COCO's `[x, y, width, height]`."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return np.stack([boxes[:, 0], boxes[:, 2], boxes[:, 1] - boxes[:, 0], boxes[:, 3] - boxes[:, 2]], axis=1)


def coco_ap(frames: FrameSet, detections: list[Detections], n_classes: int,
            min_height: float = 0.0) -> tuple[float, float]:
    """(AP, AP50) from pycocotools; 0 when nothing was detected.

    Ground-truth boxes lower than `min_height` pixels are COCO "crowd" regions: pycocotools then
    ignores them and the detections that fall on them (KITTI's "don't care")."""
    images, annotations, results = [], [], []
    for i, det in enumerate(detections):
        images.append({"id": i, "width": frames.images.shape[2], "height": frames.images.shape[1]})
        boxes, classes = frames.frame_boxes(i)
        for box, cls in zip(_xywh(boxes), classes):
            annotations.append({"id": len(annotations) + 1, "image_id": i, "category_id": int(cls),
                                "bbox": box.tolist(), "area": float(box[2] * box[3]),
                                "iscrowd": int(box[3] < min_height)})
        for box, cls, score in zip(_xywh(det.boxes), det.classes, det.scores):
            results.append({"image_id": i, "category_id": int(cls), "bbox": box.tolist(),
                            "score": float(score)})
    if not annotations:
        raise ValueError("the evaluation frames hold no objects: AP is undefined")
    if not any(a["iscrowd"] == 0 for a in annotations):
        return float("nan"), float("nan")  # every object is below the minimum height
    if not results:
        return 0.0, 0.0
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        truth = COCO()
        truth.dataset = {"images": images, "annotations": annotations,
                         "categories": [{"id": c} for c in range(n_classes)]}
        truth.createIndex()
        evaluator = COCOeval(truth, truth.loadRes(results), iouType="bbox")
        evaluator.evaluate()
        evaluator.accumulate()
        evaluator.summarize()
    return float(evaluator.stats[0]), float(evaluator.stats[1])


def matched_truth(truth: np.ndarray, boxes: np.ndarray, iou_threshold: float = MATCH_IOU) -> np.ndarray:
    """(K,) bool: which ground-truth boxes get a box of their own, any class (detector/matching.py)."""
    return matching.matched_truth(truth, boxes, iou_threshold)


def evaluate(policy: DetectorPolicy, frames: FrameSet, batch_size: int = 32,
             score_threshold: float = 0.5, min_height_fraction: float = KITTI_MIN_HEIGHT) -> FogMetrics:
    """Greedy detections on `frames` -> AP, AP50, recalls (module docstring for what counts)."""
    detections: list[Detections] = []
    with torch.no_grad():
        for start in range(0, len(frames), batch_size):
            detections.extend(policy.detect(frames.images[start:start + batch_size]))
    min_height = min_height_fraction * frames.images.shape[1]
    ap, ap50 = coco_ap(frames, detections, policy.tokenizer.n_classes, min_height)
    _, ap50_all = coco_ap(frames, detections, policy.tokenizer.n_classes)
    found_tall, tall, found_all, objects, nearest_found, nearest_frames = 0, 0, 0, 0, 0, 0
    for i, det in enumerate(detections):
        truth, _ = frames.frame_boxes(i)
        found = matched_truth(truth, det.boxes[det.scores >= score_threshold])
        counted = truth[:, 3] - truth[:, 2] >= min_height
        found_all, objects = found_all + int(found.sum()), objects + len(truth)
        found_tall, tall = found_tall + int(found[counted].sum()), tall + int(counted.sum())
        in_path = np.flatnonzero(frames.in_path[i, :len(truth)])
        if len(in_path):
            nearest = in_path[np.argmin(frames.distance[i, in_path])]
            nearest_found, nearest_frames = nearest_found + int(found[nearest]), nearest_frames + 1
    nearest_recall = nearest_found / nearest_frames if nearest_frames else float("nan")
    return FogMetrics(AP=ap, AP50=ap50, recall=found_tall / max(1, tall), AP50_all=ap50_all,
                      recall_all=found_all / max(1, objects), nearest_in_path_recall=nearest_recall,
                      images=len(frames), objects=objects)


def evaluate_fogs(policy: DetectorPolicy, map_name: str, fogs: list[float], n_images: int, seed: int,
                  progress: bool = True) -> dict[float, FogMetrics]:
    """One held-out frame set per fog level (same scenes, fog added) -> metrics per fog level."""
    from safeperc.detector.dataset import render_frames

    resolution = policy.tokenizer.image_size
    return {fog: evaluate(policy, render_frames(map_name, n_images, seed, fog=fog, resolution=resolution,
                                                progress=progress))
            for fog in fogs}

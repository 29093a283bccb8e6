"""Per-box attribution of violations: which wrong box of which step is charged for which rule.

Data flow: a finished rollout (train.py: per step the detector's boxes, the tracked 3D boxes the
controller saw and which track each box fed, the ground truth and the command) -> `attribute` ->
per step a `BoxBlame`: for each predicted box and each missed ground-truth object, the per-rule
violation it is charged with -> rewards.py turns blames into the rulebook reward r_rb of section V-D.

The paper (V-D): "if [a box] is a wrong detection result and triggers the violation with rule r_i,
then r_rb_i = rb_i(x) [...] the realization at time step t is x = [x_t, ..., x_T]". We make
"wrong", "triggers" and "the violation" precise, for any rule file (nothing here knows r1-r4):

1. *Wrong.* Predicted boxes are matched to the frame's visible ground-truth boxes greedily by IoU
   (>= `iou_threshold`, same class, each ground-truth box used once): first the boxes that passed
   the fusion score threshold (`used`), then the others on the objects still unmatched. An unmatched
   predicted box is a *false positive*; an object that no *used* box matched is *missed* — also when a
   box below the score threshold found it: the controller never saw it (that box keeps its match, so
   V-D's corrected sequence keeps its tokens and rewards.py puts the miss's charge on them). A
   mislocalised or misclassified detection is both (a false positive and a miss).
2. *Triggers* (a one-step counterfactual on the controller): a missed object triggers if adding its
   true box to what the controller saw lowers the command u_t by more than `control_tol`; a false
   positive triggers if removing it raises u_t. With the tracked perception (rl/perception.py)
   "removing it" removes the confirmed track its measurement fed this step (`box_track`); a box
   that fed no confirmed track (a tentative one, or dropped by fusion) did not change what the
   controller saw at this step and cannot trigger. A false positive below the fusion score threshold
   never reached the controller and cannot trigger. Errors that did not change the decision are
   charged nothing, however bad the outcome.
3. *The violation it is charged with* splits each state's violation of rule i into
   - object shares phi_i(j, s) = max(0, rb_i(x_s) - rb_i(x_s without object j)) (leave-one-out on the
     ground truth: exactly object j's term of a sum rule such as r1 and r2), and
   - the ego-level residual psi_i(s) = max(0, rb_i(x_s) - sum_j phi_i(j, s)): what no single object
     explains, such as braking with nothing near (r3) or not making progress (r4).
   A triggering missed object j at step t is charged phi_i(j, .) aggregated over the rest of the
   realization s = t..T (sum, or max for rules declared `over max`); a triggering false positive at
   step t is charged psi_i(.) over s = t..T (it made the ego brake or not accelerate: the residual
   is the cost of doing so). `horizon` caps the rest of the realization at that many steps.
Correct boxes are charged nothing, so V-D keeps them ("if r_rb = 0 the original result is kept").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from safeperc.detector.matching import match_boxes
from safeperc.world.schema import Box3D, LaneFrame, slot_order, stack_states, world_state


@dataclass(frozen=True)
class StepPerception:
    """What one closed-loop step saw and did, as attribution needs it (P boxes, G visible objects)."""

    pred_boxes: np.ndarray  # (P, 4) pixel boxes [x_min, x_max, y_min, y_max] decoded from the tokens
    pred_classes: np.ndarray  # (P,) class indices
    used: np.ndarray  # (P,) bool: the box passed fusion (score threshold) and reached the controller
    perceived: tuple[Box3D, ...]  # what the controller saw: with `box_track`, the confirmed tracks;
    # without it, one fused 3D box per used box in the order of `used` (a stateless perception)
    gt_boxes: np.ndarray  # (G, 4) pixel boxes of the visible objects (Frame.boxes)
    gt_classes: np.ndarray  # (G,)
    gt_boxes3d: tuple[Box3D, ...]  # (G) their true 3D boxes
    gt_actor: np.ndarray  # (G,) index of each visible object in `true_boxes`
    true_boxes: tuple[Box3D, ...]  # (A) every actor's true box (occluded ones too), in spawn order
    ego_v: float  # v_e at x_t
    command: float  # u_t, the command taken on `perceived`
    box_track: np.ndarray | None = None  # (P,) index into `perceived` of the track each box fed, -1 none


@dataclass(frozen=True)
class BoxBlame:
    """One step's attribution (K rules)."""

    match: np.ndarray  # (P,) index of the matched ground-truth box, -1 for a false positive
    missed: np.ndarray  # (G,) bool: no used predicted box (score >= threshold) matched this visible object
    pred_rb: np.ndarray  # (P, K) violation charged to each predicted box (0 unless a triggering false positive)
    missed_rb: np.ndarray  # (G, K) violation charged to each visible object (0 unless missed and triggering)


def match_used_first(pred_boxes: np.ndarray, pred_classes: np.ndarray, used: np.ndarray, gt_boxes: np.ndarray,
                     gt_classes: np.ndarray, iou_threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """(match (P,), missed (G,)): the used boxes matched first, then the unused ones on the objects left
    (module docstring, 1); `missed` marks the objects no used box matched."""
    used = np.asarray(used, dtype=bool)
    pred_boxes = np.asarray(pred_boxes).reshape(-1, 4)
    pred_classes = np.asarray(pred_classes)
    match = np.full(len(pred_classes), -1, dtype=np.int64)
    first = np.flatnonzero(used)
    match[first] = match_boxes(pred_boxes[first], pred_classes[first], gt_boxes, gt_classes, iou_threshold)
    missed = np.ones(len(gt_classes), dtype=bool)
    missed[match[match >= 0]] = False
    rest, left = np.flatnonzero(~used), np.flatnonzero(missed)
    if len(rest) and len(left):
        sub = match_boxes(pred_boxes[rest], pred_classes[rest], np.asarray(gt_boxes).reshape(-1, 4)[left],
                          np.asarray(gt_classes)[left], iou_threshold)
        match[rest] = np.where(sub >= 0, left[np.maximum(sub, 0)], -1)
    return match, missed


def rest_of_realization(per_state: np.ndarray, overs: Sequence[str], horizon: int | None = None) -> np.ndarray:
    """Aggregate (N, ..., K) per-state values over s = t..min(T, t + horizon - 1) for every t, per rule:
    the sum for `over sum` rules, the max for `over max` rules. Returns the same shape."""
    n = per_state.shape[0]
    out = np.empty_like(per_state, dtype=np.float64)
    h = n if horizon is None else max(1, int(horizon))
    for k, over in enumerate(overs):
        v = per_state[..., k].astype(np.float64)
        if over == "max":
            for t in range(n):
                out[t, ..., k] = v[t:t + h].max(axis=0)
        else:
            c = np.concatenate([np.zeros((1, *v.shape[1:])), np.cumsum(v, axis=0)])
            ends = np.minimum(np.arange(n) + h, n)
            out[..., k] = c[ends] - c[np.arange(n)]
    return out


def object_shares(score: Callable[[Mapping[str, Any]], np.ndarray], steps: Sequence[StepPerception],
                  lane: LaneFrame, max_objects: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leave-one-out decomposition of the ground-truth realization's violations (module docstring, 3).

    Returns (violation (N, K), phi (N, A, K) per actor, psi (N, K) residual), A = actors.
    """
    n = len(steps)
    n_actors = max((len(s.true_boxes) for s in steps), default=0)
    states, orders = [], []
    for s in steps:
        states.append(world_state(s.ego_v, s.command, s.true_boxes, lane, max_objects))
        orders.append(slot_order(s.true_boxes, lane, max_objects))
    base = stack_states(states)  # ego.* (N,), obj.* (N, M)
    M = base["obj.valid"].shape[1]
    # one batched score call: the N states, then for each slot k the N states without slot k
    loo = {key: np.concatenate([arr] * (M + 1), axis=0) for key, arr in base.items()}
    for k in range(M):
        rows = slice((k + 1) * n, (k + 2) * n)
        loo["obj.valid"][rows, k] = False
        loo["obj.in_path"][rows, k] = False
    scores = np.asarray(score(loo), dtype=np.float64)
    K = scores.shape[1]
    violation = scores[:n]
    drop = np.clip(violation[None] - scores[n:].reshape(M, n, K), 0.0, None)  # (M, N, K)
    phi = np.zeros((n, n_actors, K))
    for t, order in enumerate(orders):
        for slot, actor in enumerate(order):
            phi[t, actor] = drop[slot, t]
    psi = np.clip(violation - phi.sum(axis=1), 0.0, None)
    return violation, phi, psi


def counterfactual_commands(control: Callable[[Mapping[str, Any]], np.ndarray], steps: Sequence[StepPerception],
                            lane: LaneFrame, max_objects: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per step: the command without each used predicted box (P,) (NaN where unused) and with each
    visible ground-truth object added to what the controller saw (G,). One batched control call."""
    states: list[dict] = []
    index: list[tuple[int, str, int]] = []
    for t, s in enumerate(steps):
        used = np.flatnonzero(s.used)
        for pos, p in enumerate(used):
            drop = pos if s.box_track is None else int(s.box_track[p])
            if drop < 0:  # the box fed no confirmed track: without it the controller saw the same
                continue
            rest = s.perceived[:drop] + s.perceived[drop + 1:]
            states.append(world_state(s.ego_v, 0.0, rest, lane, max_objects))
            index.append((t, "minus", int(p)))
        for g, box in enumerate(s.gt_boxes3d):
            states.append(world_state(s.ego_v, 0.0, (*s.perceived, box), lane, max_objects))
            index.append((t, "plus", g))
    minus = [np.full(len(s.pred_classes), np.nan) for s in steps]
    plus = [np.full(len(s.gt_classes), np.nan) for s in steps]
    if states:
        commands = np.asarray(control(stack_states(states)), dtype=np.float64)
        for (t, kind, i), u in zip(index, commands):
            (minus if kind == "minus" else plus)[t][i] = u
    return minus, plus


def attribute(score: Callable[[Mapping[str, Any]], np.ndarray], control: Callable[[Mapping[str, Any]], np.ndarray],
              overs: Sequence[str], steps: Sequence[StepPerception], lane: LaneFrame, max_objects: int,
              iou_threshold: float = 0.5, control_tol: float = 1e-6,
              horizon: int | None = None) -> list[BoxBlame]:
    """The per-box attribution of one rollout (module docstring). `score`/`control` are the rule
    book's (N, K) scorer and (N,) controller; `overs` each rule's aggregation ("sum" | "max")."""
    if not steps:
        return []
    _, phi, psi = object_shares(score, steps, lane, max_objects)
    phi_rest = rest_of_realization(phi, overs, horizon)  # (N, A, K)
    psi_rest = rest_of_realization(psi, overs, horizon)  # (N, K)
    minus, plus = counterfactual_commands(control, steps, lane, max_objects)
    K = len(overs)
    blames = []
    for t, s in enumerate(steps):
        match, missed = match_used_first(s.pred_boxes, s.pred_classes, s.used, s.gt_boxes, s.gt_classes,
                                         iou_threshold)
        pred_rb = np.zeros((len(s.pred_classes), K))
        missed_rb = np.zeros((len(s.gt_classes), K))
        for p in np.flatnonzero((match < 0) & np.asarray(s.used, dtype=bool)):
            if minus[t][p] > s.command + control_tol:  # removing the phantom would have let the ego go faster
                pred_rb[p] = psi_rest[t]
        for g in np.flatnonzero(missed):
            if plus[t][g] < s.command - control_tol:  # seeing the object would have made the ego slow down
                missed_rb[g] = phi_rest[t, int(s.gt_actor[g])]
        blames.append(BoxBlame(match, missed, pred_rb, missed_rb))
    return blames

"""Driving the held-out episodes: one evaluation *cell* per (model, fog level), cached by content.

Data flow: a model (a baseline or a run folder's detector.pt) + the rule book + the held-out
scenarios of the evaluation map (`eval_scenarios`: another map than training, every family, seeds
from EVAL_SEED, the same for every model and fog level) -> `drive` (all episodes in lockstep,
greedy decoding, perception through perception.perceive: fusion with radar and the Kalman tracker,
one stack per episode; an episode ends at a collision) -> one record per episode -> a cell
(`make_cell`: the records plus what the model is) written to cells/NAME/fog{F}.json with the hash
of everything it depends on (`cell_key`) -> stats.py (seed-level tables) and report.py (reports).

Models (the names are `rulebook eval --baselines` values and JSON keys):
* ground-truth: the loop fed every actor's true 3D box (nothing rendered);
* perfect-boxes: the frame's exact 2D boxes from the segmentation buffer (score 1) through the same
  tracked perception as the detector (perception.perceive);
* pretrained: the starting checkpoint (the shipped detector unless the runs started elsewhere);
* a run folder: its detector.pt, keyed by the folder's name, arm = its config's reward.

An episode record (docs/results.md repeats the definitions): outcomes.episode_outcome's raw
per-rule totals (no state cap: every rule of rules/repaired.rb is bounded per state), collision
(the loop's contact state), impact speed, distance, mean speed; counts for recall and precision
on prioritized objects (visible objects in the ego's lane ahead: obj.in_path, the set the paper's
rules judge) and non-prioritized ones (every other visible object):
* recall = objects matched (IoU >= 0.5, same class) by a box that reached the controller (score >=
  the fusion threshold) / visible objects; Table III's "accuracy" is this recall;
* precision = boxes that reached the controller (score >= the threshold) and match an object / those
  boxes, a box counting as prioritized when its object is in path or, for a box that matches
  nothing, when the confirmed track it fed is in path (one that fed none counts as not prioritized).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from safeperc.detector.policy import DetectorPolicy
from safeperc.perception.fusion import FusionSpec
from safeperc.perception.radar import RadarSpec
from safeperc.perception.tracker import TrackerSpec
from safeperc.rl.attribution import match_used_first
from safeperc.rl.books import ClosedLoopBook
from safeperc.rl.outcomes import episode_outcome
from safeperc.rl.perception import SCORE_THRESHOLD, Perceived, new_stacks, perceive, perfect_detections
from safeperc.rl.runs import sha256_file, source_hash, write_json_atomic
from safeperc.world.loop import COLLISION_GAP, Episode, step_lockstep
from safeperc.world.scenarios import FAMILIES, Scenario, make_scenario
from safeperc.world.schema import in_path

EVAL_SEED = 70_001  # training scenarios draw seeds below 2**30 on map "train"; these are on map "eval"
GROUND_TRUTH, PERFECT_BOXES, PRETRAINED = "ground-truth", "perfect-boxes", "pretrained"
BASELINES = (GROUND_TRUTH, PERFECT_BOXES, PRETRAINED)
CELL_FORMAT = "safeperc-eval-cell/1"
COUNT_KEYS = ("prio_hit", "prio_total", "prio_pred_hit", "prio_pred", "other_hit", "other_total",
              "other_pred_hit", "other_pred")


@dataclass(frozen=True)
class Model:
    """One thing that drives the held-out episodes."""

    name: str  # JSON key and cell folder: a baseline's name or the run folder's name
    arm: str  # "ground-truth" | "perfect-boxes" | "pretrained" | a TrainConfig.reward
    seed: int  # the run's training seed; -1 for one-model arms
    detector: Path | None  # the detector file; None for ground-truth and perfect-boxes


def eval_scenarios(book: ClosedLoopBook, episodes: int, map_name: str = "eval",
                   seed: int = EVAL_SEED) -> list[Scenario]:
    """`episodes` held-out scenarios cycling through every family (the same at every fog level)."""
    return [make_scenario(FAMILIES[i % len(FAMILIES)], map_name, seed + i, book.params) for i in range(episodes)]


# =====================================================================================================
# Driving
# =====================================================================================================
def _counts(detections, frame, perceived: Perceived, lane) -> np.ndarray:
    """The eight recall/precision counts of one step (module docstring), in COUNT_KEYS order."""
    used = detections.scores >= SCORE_THRESHOLD
    match, missed = match_used_first(detections.boxes, detections.classes, used, frame.boxes, frame.classes, 0.5)
    prio = np.asarray(frame.in_path, dtype=bool)
    # a box that matches no object is prioritized when the track it fed is in path
    track_in_path = np.array([t >= 0 and in_path(perceived.boxes[t], lane) for t in perceived.box_track[used]],
                             dtype=bool)
    m_used = match[used]
    box_prio = np.where(m_used >= 0, prio[np.maximum(m_used, 0)] if len(prio) else False, track_in_path)
    hit = ~missed
    return np.array([(hit & prio).sum(), prio.sum(), ((m_used >= 0) & box_prio).sum(), box_prio.sum(),
                     (hit & ~prio).sum(), (~prio).sum(), ((m_used >= 0) & ~box_prio).sum(), (~box_prio).sum()],
                    dtype=np.int64)


def drive(model: Model, policy: DetectorPolicy | None, book: ClosedLoopBook, scenarios: Sequence[Scenario],
          fog: float, steps: int, batch: int = 50, on_step: Callable[[], None] | None = None) -> list[dict]:
    """Drive every scenario once with `model` (greedy detections); one record per episode (module docstring).

    An episode that reaches a contact state ends there (world/loop.py); its record covers the states
    up to and including the contact state."""
    dt = float(book.params["dt"])
    records: list[dict] = []
    for lo in range(0, len(scenarios), batch):
        group = list(scenarios[lo:lo + batch])
        episodes = [Episode(book, sc, fog=fog) for sc in group]
        stacks = new_stacks(episodes)
        counts = np.zeros((len(group), len(COUNT_KEYS)), dtype=np.int64)
        try:
            for _ in range(steps):
                live = [i for i, ep in enumerate(episodes) if not ep.done]
                if not live:
                    break
                perceived: list = [None] * len(episodes)  # None: ground truth (and ignored for ended ones)
                if model.arm != GROUND_TRUTH:
                    frames = [episodes[i].observe() for i in live]
                    if policy is None:
                        detections = [perfect_detections(f) for f in frames]
                    else:
                        detections = policy.detect(np.stack([f.rgb for f in frames]))
                    seen = perceive([stacks[i] for i in live], frames, detections)
                    for j, i in enumerate(live):
                        perceived[i] = seen[j].boxes
                        counts[i] += _counts(detections[j], frames[j], seen[j], episodes[i].lane)
                step_lockstep(episodes, perceived)
                if on_step is not None:
                    on_step()
            for i, (ep, sc) in enumerate(zip(episodes, group)):
                record = {"episode": lo + i, "family": sc.family, "scenario_seed": sc.seed,
                          **episode_outcome(ep.realization(), ep.violations(), book.overs, dt, ep.collision),
                          **{k: int(c) for k, c in zip(COUNT_KEYS, counts[i])}}
                records.append(record)
        finally:
            for ep in episodes:
                ep.close()
    return records


# =====================================================================================================
# Cells
# =====================================================================================================
@lru_cache(maxsize=1)
def _code_version() -> str:
    return source_hash()


def cell_key(model: Model, rule_files: Sequence[str], fog: float, scenarios: Sequence[Scenario], steps: int) -> str:
    """sha256 of everything a cell's numbers depend on: the detector's bytes (or the baseline's name),
    the text of the reward and controller rule files, fog, steps, the scenarios themselves (their
    frozen dataclasses' repr: every spawn, speed and seed), the code version (source_hash: every .py
    and .lark file of rulebook/ and safeperc/), the perception's settings (fusion, radar, tracker)
    and the loop's COLLISION_GAP."""
    h = hashlib.sha256()
    h.update((sha256_file(model.detector) if model.detector is not None else model.arm).encode())
    for path in rule_files:
        h.update(Path(path).read_bytes())
    h.update(f"fog={fog:g};steps={steps};gap={COLLISION_GAP!r};{FusionSpec()!r};{RadarSpec()!r};"
             f"{TrackerSpec()!r}".encode())
    h.update(repr(tuple(scenarios)).encode())
    h.update(_code_version().encode())
    return h.hexdigest()


def cell_path(root: Path, name: str, fog: float) -> Path:
    return Path(root) / "cells" / name / f"fog{fog:g}.json"


def _compact(value):
    """Floats to 9 significant digits (the cells are committed: about half the bytes, no number changes
    beyond 1e-9 relative)."""
    if isinstance(value, float):
        return float(f"{value:.9g}")
    if isinstance(value, list):
        return [_compact(v) for v in value]
    if isinstance(value, dict):
        return {k: _compact(v) for k, v in value.items()}
    return value


def make_cell(model: Model, fog: float, key: str, book: ClosedLoopBook, records: list[dict]) -> dict:
    records = [_compact(r) for r in records]
    return {"format": CELL_FORMAT, "key": key, "name": model.name, "arm": model.arm, "seed": model.seed,
            "fog": float(fog), "detector_sha256": sha256_file(model.detector) if model.detector else None,
            "rule_names": list(book.rule_names), "overs": list(book.overs), "episodes": records}


def read_cell(path: Path) -> dict:
    cell = json.loads(Path(path).read_text())
    if not isinstance(cell, dict) or cell.get("format") != CELL_FORMAT:
        raise ValueError(f"{path} is not an evaluation cell (expected format {CELL_FORMAT!r})")
    return cell


def cached_or_driven(root: Path, model: Model, policy_of: Callable[[], DetectorPolicy | None], book: ClosedLoopBook,
                     rule_files: Sequence[str], scenarios: Sequence[Scenario], fog: float, steps: int,
                     on_step: Callable[[], None] | None = None) -> tuple[dict, bool]:
    """The cell of (model, fog): read back when its file holds the same key, else driven and written
    atomically. Returns (cell, whether it was driven)."""
    key = cell_key(model, rule_files, fog, scenarios, steps)
    path = cell_path(root, model.name, fog)
    if path.is_file():
        try:
            cell = read_cell(path)
        except (ValueError, json.JSONDecodeError):
            cell = None
        if cell is not None and cell["key"] == key:
            return cell, False
    records = drive(model, policy_of(), book, scenarios, fog, steps, on_step=on_step)
    cell = make_cell(model, fog, key, book, records)
    write_json_atomic(path, cell)
    return cell, True


def read_cells(root: Path) -> list[dict]:
    """Every cell under root/cells (sorted by path); a ValueError names a folder without any."""
    paths = sorted((Path(root) / "cells").glob("*/fog*.json"))
    if not paths:
        raise ValueError(f"{root} holds no evaluation cells (expected {root}/cells/NAME/fogF.json)")
    return [read_cell(p) for p in paths]


# =====================================================================================================
# The per-model summary of `rulebook eval --json` (issue 13's contract)
# =====================================================================================================
def baseline_json(cells: Sequence[dict]) -> dict:
    """{"fog": {F: {name: {"collision_rate", "totals": {rule: mean}, "by_family": {family: {"collision_rate"}}}}}}:
    means over the cell's episodes (raw totals)."""
    out: dict = {"fog": {}}
    for cell in cells:
        recs = cell["episodes"]
        totals = np.array([r["totals"] for r in recs], dtype=np.float64).reshape(len(recs), -1)
        families: dict[str, list[bool]] = {}
        for r in recs:
            families.setdefault(r["family"], []).append(bool(r["collided"]))
        out["fog"].setdefault(f"{cell['fog']:g}", {})[cell["name"]] = {
            "collision_rate": float(np.mean([r["collided"] for r in recs])),
            "totals": {name: float(totals[:, k].mean()) for k, name in enumerate(cell["rule_names"])},
            "by_family": {f: {"collision_rate": float(np.mean(v))} for f, v in families.items()},
        }
    return out

"""`rulebook eval`: the paper's Tables I-III for fine-tuned detectors, with bootstrap confidence intervals.

Data flow: run folders (config.json + detector.pt) -> their rule file and starting checkpoint ->
held-out scenarios of the evaluation map (`eval_scenarios`: another map than training, every family,
seeds from EVAL_SEED) -> for each fog level, each model drives the same episodes in lockstep with
greedy decoding (`drive`) -> per-episode outcomes (per-rule totals, collision, prioritized /
non-prioritized accuracy) -> the same episodes driven with ground-truth perception give the regret ->
`summarize`: means with 95% bootstrap CIs over episodes (seeds of one setting pooled), medians,
paired differences against pc -> report/results.json, report/tables.md (and figures.py's PNGs).

Definitions (docs/results.md repeats them):
* per-rule violation of an episode: the rule's total over the realization (book.total: sum, or max
  for `over max` rules), 100 steps of dt;
* collision: some state has an in-path object with obj.d < -1 cm (world-level, whatever the rule file;
  the centimetre ignores floating-point contact of an ego creeping up to a standing obstacle);
* prioritized objects: visible objects in the ego's lane ahead (obj.in_path: the set O the paper's
  rules look at); non-prioritized: every other visible object; accuracy: the fraction of them that a
  box reaching the controller (score >= 0.5) matches with IoU >= 0.5 and the right class;
* regret: an episode's total violation (sum over rules) minus that of the same scenario driven with
  ground-truth boxes; `worse_than_gt`: the rulebook's priority order ranks the episode below it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rulebook import Comparison
from safeperc.detector.fusion import FusionConfig, fuse
from safeperc.detector.policy import DetectorPolicy
from safeperc.rl.attribution import match_boxes
from safeperc.rl.books import ClosedLoopBook
from safeperc.rl.train import collided
from safeperc.world.loop import Episode, run_episode, step_lockstep
from safeperc.world.scenarios import FAMILIES, Scenario, make_scenario

STATE_CAP = 1000.0  # as TrainConfig.state_cap: the paper's r4 can score ~1e13 in one state (docs/results.md)
EVAL_SEED = 70_001  # training scenarios draw seeds below 2**30 on map "train"; these are on map "eval"
GROUND_TRUTH, PRETRAINED = "ground truth", "pretrained"


@dataclass(frozen=True)
class EpisodeOutcome:
    """One model's result on one evaluation episode at one fog level."""

    setting: str  # "pc" | "rb" | "mix" | "pretrained" | "ground truth"
    model: str  # the run folder, or the checkpoint for "pretrained"
    seed: int  # the run's training seed (-1 for pretrained and ground truth)
    fog: float
    episode: int
    family: str
    totals: tuple[float, ...]  # (K) per-rule violation over the realization
    collided: bool
    prio_hit: int
    prio_total: int
    other_hit: int
    other_total: int
    regret: float = 0.0  # total violation minus the ground-truth episode's
    worse_than_gt: bool = False
    capped_total: float = 0.0  # total violation with each state's rule value capped at STATE_CAP

    @property
    def total(self) -> float:
        return float(sum(self.totals))


def eval_scenarios(book: ClosedLoopBook, episodes: int, map_name: str = "eval",
                   seed: int = EVAL_SEED) -> list[Scenario]:
    """`episodes` held-out scenarios cycling through every family (the same at every fog level)."""
    return [make_scenario(FAMILIES[i % len(FAMILIES)], map_name, seed + i, book.params) for i in range(episodes)]


def drive(policy: DetectorPolicy | None, book: ClosedLoopBook, scenarios: Sequence[Scenario], fog: float,
          steps: int, batch: int = 50, on_step=None) -> list[dict]:
    """Drive every scenario with greedy detections (None: ground-truth boxes, nothing rendered).

    Returns per episode: totals (K,), collided, and the accuracy counts (module docstring).
    """
    if policy is None:
        out = []
        for sc in scenarios:
            res = run_episode(book, sc, "ground_truth", steps=steps, render=False)
            out.append({"totals": _totals(book, res.violations), "capped": _capped(res.violations),
                        "collided": collided(res.realization),
                        "prio_hit": 0, "prio_total": 0, "other_hit": 0, "other_total": 0,
                        "realization": res.realization})
        return out
    fusion = FusionConfig()
    out = []
    for lo in range(0, len(scenarios), batch):
        group = scenarios[lo:lo + batch]
        episodes = [Episode(book, sc, fog=fog) for sc in group]
        counts = np.zeros((len(group), 4), dtype=np.int64)  # prio hit, prio total, other hit, other total
        try:
            for _ in range(steps):
                frames = [ep.observe() for ep in episodes]
                detections = policy.detect(np.stack([f.rgb for f in frames]))
                perceived = [fuse(d, f, fusion) for d, f in zip(detections, frames)]
                for i, (d, f) in enumerate(zip(detections, frames)):
                    used = d.scores >= fusion.score_threshold
                    match = match_boxes(d.boxes[used], d.classes[used], f.boxes, f.classes, 0.5)
                    hit = np.zeros(len(f.classes), dtype=bool)
                    hit[match[match >= 0]] = True
                    counts[i] += [int((hit & f.in_path).sum()), int(f.in_path.sum()),
                                  int((hit & ~f.in_path).sum()), int((~f.in_path).sum())]
                step_lockstep(episodes, perceived)
                if on_step is not None:
                    on_step()
            for ep, c in zip(episodes, counts):
                real = ep.realization()
                violations = ep.violations()
                out.append({"totals": _totals(book, violations), "capped": _capped(violations),
                            "collided": collided(real),
                            "prio_hit": int(c[0]), "prio_total": int(c[1]), "other_hit": int(c[2]),
                            "other_total": int(c[3]), "realization": real})
        finally:
            for ep in episodes:
                ep.close()
    return out


def _capped(violations: np.ndarray) -> float:
    return float(np.minimum(violations, STATE_CAP).sum())


def _totals(book: ClosedLoopBook, violations: np.ndarray) -> tuple[float, ...]:
    return tuple(float(violations[:, k].max() if over == "max" and len(violations) else violations[:, k].sum())
                 for k, over in enumerate(book.overs))


def outcomes(setting: str, model: str, seed: int, fog: float, scenarios: Sequence[Scenario], results: list[dict],
             gt_results: list[dict], book: ClosedLoopBook) -> list[EpisodeOutcome]:
    """Per-episode outcomes with regret against the ground-truth episodes."""
    rows = []
    for i, (sc, r, g) in enumerate(zip(scenarios, results, gt_results)):
        comparison = book.compare(np.asarray(r["totals"]), np.asarray(g["totals"]))
        rows.append(EpisodeOutcome(setting, model, seed, float(fog), i, sc.family, tuple(r["totals"]),
                                   bool(r["collided"]), r["prio_hit"], r["prio_total"], r["other_hit"],
                                   r["other_total"], float(sum(r["totals"]) - sum(g["totals"])),
                                   comparison == Comparison.WORSE, float(r["capped"])))
    return rows


# =====================================================================================================
# Statistics
# =====================================================================================================
def bootstrap_ci(values: np.ndarray, stat=np.mean, n_boot: int = 2000, seed: int = 0,
                 level: float = 0.95) -> tuple[float, float, float]:
    """(estimate, low, high): percentile bootstrap over the first axis of `values`."""
    values = np.asarray(values, dtype=np.float64)
    if len(values) == 0:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), size=(n_boot, len(values)))
    boots = np.array([stat(values[i]) for i in idx])
    alpha = (1 - level) / 2
    if np.isnan(boots).all():  # e.g. an accuracy over a set that is empty in every resample
        return float(stat(values)), float("nan"), float("nan")
    return float(stat(values)), float(np.nanquantile(boots, alpha)), float(np.nanquantile(boots, 1 - alpha))


def _ratio(pairs: np.ndarray) -> float:
    den = pairs[:, 1].sum()
    return float(pairs[:, 0].sum() / den) if den > 0 else float("nan")


SETTING_ORDER = (PRETRAINED, "pc", "rb", "mix", GROUND_TRUTH)


def summarize(rows: Sequence[EpisodeOutcome], rule_names: Sequence[str], n_boot: int = 2000) -> dict:
    """Tables I-III and the paired differences, as nested dicts {fog: {setting: {metric: [est, lo, hi]}}}."""
    fogs = sorted({r.fog for r in rows})
    settings = [s for s in SETTING_ORDER if any(r.setting == s for r in rows)]
    table: dict = {}
    paired: dict = {}
    for fog in fogs:
        table[f"{fog:g}"] = {}
        per_episode: dict[str, dict[int, list[float]]] = {}
        for s in settings:
            sel = [r for r in rows if r.fog == fog and r.setting == s]
            totals = np.array([r.totals for r in sel])
            entry = {name: bootstrap_ci(totals[:, k], n_boot=n_boot) for k, name in enumerate(rule_names)}
            entry["total"] = bootstrap_ci(totals.sum(axis=1), n_boot=n_boot)
            entry["median_total"] = float(np.median(totals.sum(axis=1)))
            entry["capped_total"] = bootstrap_ci(np.array([r.capped_total for r in sel]), n_boot=n_boot)
            entry["collision_rate"] = bootstrap_ci(np.array([r.collided for r in sel], dtype=float), n_boot=n_boot)
            entry["regret"] = bootstrap_ci(np.array([r.regret for r in sel]), n_boot=n_boot)
            entry["worse_than_gt"] = float(np.mean([r.worse_than_gt for r in sel]))
            entry["prioritized_acc"] = bootstrap_ci(np.array([[r.prio_hit, r.prio_total] for r in sel]), _ratio,
                                                    n_boot=n_boot)
            entry["non_prioritized_acc"] = bootstrap_ci(np.array([[r.other_hit, r.other_total] for r in sel]),
                                                        _ratio, n_boot=n_boot)
            entry["episodes"] = len(sel)
            seeds = sorted({r.seed for r in sel})
            entry["per_seed_total"] = {str(sd): float(np.mean([r.total for r in sel if r.seed == sd])) for sd in seeds}
            table[f"{fog:g}"][s] = entry
            by_ep: dict[int, list[float]] = {}
            by_ep_capped: dict[int, list[float]] = {}
            for r in sel:
                by_ep.setdefault(r.episode, []).append(r.total)
                by_ep_capped.setdefault(r.episode, []).append(r.capped_total)
            per_episode[s] = by_ep
            per_episode[s + " (states capped)"] = by_ep_capped
        paired[f"{fog:g}"] = {}
        if "pc" in per_episode:
            for s, base in (("rb", "pc"), ("mix", "pc"), ("rb (states capped)", "pc (states capped)"),
                            ("mix (states capped)", "pc (states capped)")):
                if s not in per_episode:
                    continue
                common = sorted(set(per_episode[s]) & set(per_episode[base]))
                diff = np.array([np.mean(per_episode[s][e]) - np.mean(per_episode[base][e]) for e in common])
                paired[f"{fog:g}"][f"{s} - {base}"] = bootstrap_ci(diff, n_boot=n_boot)
    return {"rules": list(rule_names), "settings": settings, "table": table, "paired_total_difference": paired}


def _ci(x: Sequence[float], digits: int = 2) -> str:
    est, lo, hi = x
    if np.isnan(est):
        return "–"
    return f"{est:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def markdown_tables(summary: dict) -> str:
    """Tables I/II (per-rule violations per fog level), III (accuracy) and the paired differences."""
    rules, lines = summary["rules"], []
    for fog, per in summary["table"].items():
        lines += [f"### Violations at fog {fog} (mean per episode, 95% bootstrap CI)", "",
                  "| setting | " + " | ".join(rules) + " | total | median | total, states capped | collision rate | "
                  "regret vs GT | n |", "|---" * (len(rules) + 7) + "|"]
        for s, e in per.items():
            cells = [_ci(e[r]) for r in rules] + [_ci(e["total"]), f"{e['median_total']:.2f}", _ci(e["capped_total"]),
                                                  _ci(e["collision_rate"]), _ci(e["regret"]), str(e["episodes"])]
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("")
    settings = [s for s in summary["settings"] if s != GROUND_TRUTH]
    lines += ["### Accuracy on prioritized vs non-prioritized objects (95% bootstrap CI)", "",
              "| fog | " + " | ".join(f"P acc {s}" for s in settings) + " | "
              + " | ".join(f"NP acc {s}" for s in settings) + " |", "|---" * (1 + 2 * len(settings)) + "|"]
    for fog, per in summary["table"].items():
        cells = [_ci(per[s]["prioritized_acc"]) for s in settings] + [_ci(per[s]["non_prioritized_acc"])
                                                                        for s in settings]
        lines.append(f"| {fog} | " + " | ".join(cells) + " |")
    lines += ["", "### Paired difference of total violation against pc (same episodes; < 0: better than pc)", "",
              "| fog | comparison | mean difference [95% CI] |", "|---|---|---|"]
    for fog, per in summary["paired_total_difference"].items():
        for name, ci in per.items():
            lines.append(f"| {fog} | {name} | {_ci(ci)} |")
    return "\n".join(lines) + "\n"


def write_report(rows: Sequence[EpisodeOutcome], summary: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    payload = {"summary": summary, "episodes": [asdict(r) for r in rows]}
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(payload, indent=1))
    tmp.replace(out / "results.json")
    (out / "tables.md").write_text(markdown_tables(summary))

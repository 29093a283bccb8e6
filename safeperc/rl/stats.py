"""Seed-level statistics of the RL study: two-level bootstrap and t-intervals over seed means.

Data flow: evaluation cells (evaluate.py: per arm, training seed and fog level, one record per
held-out episode) -> `arm_matrix` (one (S, E) matrix per arm and metric: seeds x episodes, the same
episodes for every arm) -> `summarize_cells` -> per fog level, per arm and per pair of arms:
estimates with intervals -> report.py / study.py (tables.json, tables.md, the `--from-cells` JSON).

Why seed-level: a trained arm is a random variable over training seeds. Pooling the seeds' episodes
into one bootstrap treats the S trained models as fixed and makes the interval far too narrow when S
is small (issue 14). Here every interval resamples both levels:
* two-level bootstrap (`bootstrap_draws`, `resampled_means`): per replicate, each arm draws S_a of
  its seeds with replacement; seed slot j draws E episodes with replacement, and the same episode
  draw is used for slot j of every arm (paired by episode within a seed). A metric is a ratio of
  sums (numerator / denominator matrices; denominator 1 for a mean) so recalls and precisions pool
  their counts. Percentile intervals; an arm with one model (pretrained, a baseline) is fixed and
  only its episodes are resampled.
* t-interval over seed means (`t_interval`, `welch_interval`): the S per-seed means of an arm, n - 1
  degrees of freedom; a difference of two trained arms is Welch's; against a one-model arm the
  per-seed differences to its mean. Needs S >= 2 (else NaN, printed as "–").
With 3-5 seeds the bootstrap's seed level has few distinct resamples and is the narrower of the two:
docs/results.md calls a difference "excluding 0" only when both intervals exclude it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

LEVEL = 0.95
N_BOOT = 4000


# =====================================================================================================
# Intervals
# =====================================================================================================
def t_cdf(x: float, df: float) -> float:
    """Student's t CDF by Simpson's rule on the density over [0, |x|] (no scipy dependency; tested
    against tabulated quantiles to 1e-4 for df 1-30)."""
    if x == 0:
        return 0.5
    log_c = math.lgamma((df + 1) / 2) - math.lgamma(df / 2) - 0.5 * math.log(df * math.pi)
    grid = np.linspace(0.0, abs(x), 4_001)
    dens = np.exp(log_c - (df + 1) / 2 * np.log1p(grid**2 / df))
    h = grid[1] - grid[0]
    area = h / 3 * (dens[0] + dens[-1] + 4 * dens[1:-1:2].sum() + 2 * dens[2:-1:2].sum())
    return 0.5 + math.copysign(area, x)


@lru_cache(maxsize=4096)
def t_quantile(p: float, df: float) -> float:
    """The p-quantile of Student's t with df degrees of freedom (bisection on `t_cdf`), 0.5 < p < 1."""
    if not 0.5 < p < 1:
        raise ValueError(f"t_quantile takes 0.5 < p < 1, got {p}")
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        lo, hi = hi, hi * 2
    for _ in range(48):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if t_cdf(mid, df) < p else (lo, mid)
    return (lo + hi) / 2


def t_interval(values: Sequence[float], level: float = LEVEL) -> tuple[float, float, float]:
    """(mean, low, high) of Student's t-interval; low = high = NaN for fewer than 2 values."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return float("nan"), float("nan"), float("nan")
    mean = float(x.mean())
    if len(x) < 2:
        return mean, float("nan"), float("nan")
    half = float(t_quantile(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    return mean, mean - half, mean + half


def welch_interval(a: Sequence[float], b: Sequence[float], level: float = LEVEL) -> tuple[float, float, float]:
    """(mean(a) - mean(b), low, high): Welch's t-interval for two independent samples (seed means).

    With one value in b (a one-model arm) b is a constant: the one-sample t-interval of a - b."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(b) == 1:
        return t_interval(a - b[0], level)
    if len(a) == 1:
        est, lo, hi = t_interval(a[0] - b, level)
        return est, lo, hi
    if len(a) < 2 or len(b) < 2:
        return float("nan"), float("nan"), float("nan")
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    diff = float(a.mean() - b.mean())
    if va + vb == 0:
        return diff, diff, diff
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = float(t_quantile(0.5 + level / 2, df) * np.sqrt(va + vb))
    return diff, diff - half, diff + half


@dataclass(frozen=True)
class Draws:
    """One two-level bootstrap: per arm (B, S_a) seed indices; (B, S_max, E) episode indices shared by arms."""

    seeds: dict[str, np.ndarray]
    episodes: np.ndarray


def bootstrap_draws(n_seeds: Mapping[str, int], n_episodes: int, n_boot: int = N_BOOT, seed: int = 0) -> Draws:
    """Draw the resamples once for all metrics and arms of a fog level (module docstring)."""
    rng = np.random.default_rng(seed)
    s_max = max(n_seeds.values())
    episodes = rng.integers(0, n_episodes, size=(n_boot, s_max, n_episodes))
    seeds = {arm: rng.integers(0, s, size=(n_boot, s)) for arm, s in sorted(n_seeds.items())}
    return Draws(seeds, episodes)


def resampled_means(num: np.ndarray, den: np.ndarray, seed_idx: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """(B,) sum(num) / sum(den) over each replicate's (seed, episode) draws; num, den (S, E)."""
    S = num.shape[0]
    rows = seed_idx[:, :, None]  # (B, S, 1)
    cols = episodes[:, :S, :]  # (B, S, E): seed slot j uses the shared episode draw of slot j
    n, d = num[rows, cols].sum(axis=(1, 2)), den[rows, cols].sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d > 0, n / np.where(d > 0, d, 1.0), np.nan)


def percentile(boots: np.ndarray, level: float = LEVEL) -> tuple[float, float]:
    finite = boots[np.isfinite(boots)]
    if len(finite) == 0:
        return float("nan"), float("nan")
    alpha = (1 - level) / 2
    return float(np.quantile(finite, alpha)), float(np.quantile(finite, 1 - alpha))


def ratio_of_sums(num: np.ndarray, den: np.ndarray) -> float:
    d = float(np.sum(den))
    return float(np.sum(num)) / d if d > 0 else float("nan")


def seed_means(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """(S,) each seed's ratio of sums over its episodes (NaN where a seed's denominator is 0)."""
    d = den.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(d > 0, num.sum(axis=1) / np.where(d > 0, d, 1.0), np.nan)


# =====================================================================================================
# From cells to tables
# =====================================================================================================
ARM_ORDER = ("ground-truth", "perfect-boxes", "pretrained", "pc", "rb", "mix", "control")
# metric -> (numerator, denominator) of an episode record; "1" = one per episode
METRICS: dict[str, tuple[str, str]] = {
    "total": ("total", "1"),
    "collision_rate": ("collided", "1"),
    "impact_speed": ("impact_if_collided", "collided"),  # mean over colliding episodes
    "distance": ("distance", "1"),
    "mean_speed": ("mean_speed", "1"),
    "prioritized_recall": ("prio_hit", "prio_total"),
    "prioritized_precision": ("prio_pred_hit", "prio_pred"),
    "non_prioritized_recall": ("other_hit", "other_total"),
    "non_prioritized_precision": ("other_pred_hit", "other_pred"),
}


def episode_value(record: Mapping, key: str) -> float:
    if key == "1":
        return 1.0
    if key == "total":
        return float(sum(record["totals"]))
    if key == "impact_if_collided":
        return float(record["impact_speed"]) if record["collided"] else 0.0
    if key.startswith("rule:"):
        return float(record["totals"][int(key[5:])])
    return float(record[key])


def arm_matrix(cells: Sequence[Mapping], key: str) -> np.ndarray:
    """(S, E) matrix of one quantity: one row per cell (a seed), one column per episode index."""
    return np.array([[episode_value(r, key) for r in sorted(c["episodes"], key=lambda r: r["episode"])]
                     for c in cells], dtype=np.float64)


def _rounded(*values: float) -> tuple[float | None, ...]:
    """JSON-ready numbers: 9 significant digits, None for NaN (an interval that does not exist)."""
    return tuple(None if not np.isfinite(v) else float(f"{float(v):.9g}") for v in values)


def summarize_cells(cells: Sequence[Mapping], n_boot: int = N_BOOT, seed: int = 0) -> dict:
    """Per fog level: per arm every metric (estimate, bootstrap CI, t-interval over seed means, seeds,
    per-seed values) and per ordered pair of arms "a-b" the difference and ratio of every metric with
    their intervals. Cells of one fog level must cover the same episodes (refused otherwise)."""
    if not cells:
        raise ValueError("no evaluation cells to summarize")
    rule_names = list(cells[0]["rule_names"])
    metrics = dict(METRICS)
    for k, name in enumerate(rule_names):
        metrics[name] = (f"rule:{k}", "1")
    out: dict = {"rules": rule_names, "level": LEVEL, "n_boot": n_boot, "fog": {}}
    for fog in sorted({float(c["fog"]) for c in cells}):
        at = [c for c in cells if float(c["fog"]) == fog]
        arms = sorted({c["arm"] for c in at}, key=lambda a: (ARM_ORDER.index(a) if a in ARM_ORDER else 99, a))
        by_arm = {a: sorted((c for c in at if c["arm"] == a), key=lambda c: c["seed"]) for a in arms}
        episodes = {tuple(sorted(r["episode"] for r in c["episodes"])) for c in at}
        if len(episodes) != 1:
            raise ValueError(f"fog {fog:g}: the cells do not cover the same episodes; evaluate every arm on "
                             "the same held-out episodes")
        n_episodes = len(next(iter(episodes)))
        draws = bootstrap_draws({a: len(by_arm[a]) for a in arms}, n_episodes, n_boot, seed)
        mats = {a: {m: (arm_matrix(by_arm[a], nk), arm_matrix(by_arm[a], dk)) for m, (nk, dk) in metrics.items()}
                for a in arms}
        boots = {a: {m: resampled_means(*mats[a][m], draws.seeds[a], draws.episodes) for m in metrics}
                 for a in arms}
        fog_out: dict = {"episodes": n_episodes, "arms": {}, "pairs": {}}
        for a in arms:
            entry: dict = {"seeds": len(by_arm[a]), "seed_ids": [c["seed"] for c in by_arm[a]],
                           "families": _families(by_arm[a][0])}
            for m in metrics:
                num, den = mats[a][m]
                per_seed = seed_means(num, den)
                _, tlo, thi = t_interval(per_seed[np.isfinite(per_seed)])
                est, blo, bhi = _rounded(ratio_of_sums(num, den), *percentile(boots[a][m]))
                entry[m] = {"est": est, "ci": [blo, bhi], "t_ci": list(_rounded(tlo, thi)),
                            "per_seed": list(_rounded(*per_seed))}
            fog_out["arms"][a] = entry
        for a in arms:
            for b in arms:
                if a == b:
                    continue
                pair: dict = {}
                for m in metrics:
                    ea, eb = ratio_of_sums(*mats[a][m]), ratio_of_sums(*mats[b][m])
                    sa, sb = seed_means(*mats[a][m]), seed_means(*mats[b][m])
                    _, tlo, thi = welch_interval(sa[np.isfinite(sa)], sb[np.isfinite(sb)])
                    ba, bb = boots[a][m], boots[b][m]
                    with np.errstate(invalid="ignore", divide="ignore"):
                        ratio_boot = np.where(bb != 0, ba / np.where(bb != 0, bb, 1.0), np.nan)
                    ratio = ea / eb if eb != 0 else float("nan")
                    (diff,), (ratio,) = _rounded(ea - eb), _rounded(ratio)
                    pair[m] = {"diff": diff, "diff_ci": list(_rounded(*percentile(ba - bb))),
                               "diff_t_ci": list(_rounded(tlo, thi)), "ratio": ratio,
                               "ratio_ci": list(_rounded(*percentile(ratio_boot)))}
                fog_out["pairs"][f"{a}-{b}"] = pair
        out["fog"][f"{fog:g}"] = fog_out
    return out


def _families(cell: Mapping) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in cell["episodes"]:
        counts[r["family"]] = counts.get(r["family"], 0) + 1
    return counts


CONTRACT_ARMS = ("pretrained", "pc", "rb", "mix", "control")


def contract_json(summary: Mapping) -> dict:
    """The `rulebook eval --from-cells DIR --json` object (issue 14's contract): per fog level, per arm
    total, total_ci (two-level bootstrap), seeds and collision_rate; per pair "a-b" of those arms the
    ratio of totals and its bootstrap interval. Nothing else, so outside checks read exact keys."""
    out: dict = {"fog": {}}
    for fog, per in summary["fog"].items():
        arms = [a for a in CONTRACT_ARMS if a in per["arms"]]
        out["fog"][fog] = {
            "arms": {a: {"total": per["arms"][a]["total"]["est"], "total_ci": per["arms"][a]["total"]["ci"],
                         "seeds": per["arms"][a]["seeds"],
                         "collision_rate": per["arms"][a]["collision_rate"]["est"]} for a in arms},
            "pairs": {f"{a}-{b}": {"ratio": per["pairs"][f"{a}-{b}"]["total"]["ratio"],
                                   "ratio_ci": per["pairs"][f"{a}-{b}"]["total"]["ratio_ci"]}
                      for a in arms for b in arms if a != b},
        }
    return out

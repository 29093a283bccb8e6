"""The closed-loop table of docs/world.md: ground truth, perfect 2D boxes through radar + tracker, and
the shipped detector, on every scenario family, with rules/repaired.rb.

    nice .venv/bin/python benchmarks/closed_loop_table.py --section gt --episodes 50
    nice .venv/bin/python benchmarks/closed_loop_table.py --section perfect --episodes 20
    nice .venv/bin/python benchmarks/closed_loop_table.py --section detector --episodes 6 --fog 0,20,40,60

Sections (definitions of the tracking metrics: safeperc/perception/metrics.py):
* gt: ground-truth perception (nothing rendered) on both maps: per-rule totals, collisions, states with
  an in-path object below d = 0 and below d_0, the smallest gap, and every state with r3/r4 > 0 with
  its reason (an object entered O in that state / v_e > v_lim / a_target <= a_tol / other);
* perfect: the frames' exact 2D boxes -> radar + fusion + tracker (perception/stack.py) on map eval at
  fog 0: collision rate, median |fused gap - true gap| per range bin of the true gap, the largest
  tracked-gap jump between consecutive steps, steps the critical object (<= 40 m) was not tracked;
* detector: the shipped checkpoint greedily, same stack, map eval, per family x fog: collision rate
  with a 95% bootstrap CI over episodes (2000 resamples, seed 0), mean impact speed, and the timing of
  the collisions: the first confirmed track of the critical object vs the first state in which the
  controller would have braked on the ground truth (metrics.detection_timing).
Episodes use seeds 70_001 + i (the evaluation's held-out range). `--json PATH` writes everything.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rulebook  # noqa: E402
from safeperc.perception.drive import GROUND_TRUTH, PERFECT_BOXES, drive  # noqa: E402
from safeperc.perception.metrics import (  # noqa: E402
    detection_timing,
    gap_errors,
    gap_jumps,
    lost_steps,
    nearest_in_path,
)
from safeperc.world.rules import rule_file  # noqa: E402
from safeperc.world.scenarios import FAMILIES, make_scenario  # noqa: E402

SEED = 70_001
BINS = (0.0, 5.0, 10.0, 20.0, 30.0, 40.0)
TOL = 1e-12


def bootstrap_ci(x: np.ndarray, n_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """(mean, 2.5 %, 97.5 %) of the mean over episodes."""
    x = np.asarray(x, dtype=np.float64)
    if len(x) == 0:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = x[rng.integers(len(x), size=(n_boot, len(x)))].mean(axis=1)
    return float(x.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def reasons(book, r) -> dict[str, int]:
    """Why each state with r3 or r4 > 0 has it (module docstring)."""
    names = list(book.rule_names)
    k3, k4 = names.index("unnecessary_brake"), names.index("progress")
    bad = np.flatnonzero((r.violations[:, k3] > TOL) | (r.violations[:, k4] > TOL))
    out: dict[str, int] = {}
    n_in = (r.realization["obj.in_path"] & r.realization["obj.valid"]).sum(axis=1)
    v_lim = r.book.params["v_lim"]
    for t in bad:
        if t > 0 and n_in[t] > n_in[t - 1]:
            why = "an object entered O"
        elif r.realization["ego.v"][t] > v_lim:
            why = "v_e > v_lim"
        else:
            why = "other"
        out[why] = out.get(why, 0) + 1
    return out


def section_gt(book, families, episodes: int) -> list[dict]:
    rows = []
    for family in families:
        for map_name in ("train", "eval"):
            scs = [make_scenario(family, map_name, SEED + i, book.params) for i in range(episodes)]
            res = drive(book, scs, GROUND_TRUTH)
            totals = np.sum([r.violations.sum(axis=0) for r in res], axis=0)
            gaps = np.concatenate([nearest_in_path(r.realization) for r in res])
            why: dict[str, int] = {}
            for r in res:
                for k, v in reasons(book, r).items():
                    why[k] = why.get(k, 0) + v
            rows.append({"family": family, "map": map_name, "episodes": episodes,
                         "totals": dict(zip(book.rule_names, totals.tolist())),
                         "collisions": sum(r.collided for r in res),
                         "states_below_0": int((gaps < 0).sum()),
                         "states_below_d0": int((gaps < book.params["d_0"] - 1e-9).sum()),
                         "min_gap": float(gaps.min()) if np.isfinite(gaps).any() else None,
                         "r3_r4_reasons": why})
    return rows


def section_perfect(book, families, episodes: int) -> list[dict]:
    rows = []
    for family in families:
        scs = [make_scenario(family, "eval", SEED + i, book.params) for i in range(episodes)]
        res = drive(book, scs, PERFECT_BOXES, fog=0.0)
        g = np.concatenate([gap_errors(r.realization, r.perceived_realization)[0] for r in res] + [np.zeros(0)])
        e = np.concatenate([gap_errors(r.realization, r.perceived_realization)[1] for r in res] + [np.zeros(0)])
        jumps = np.concatenate([gap_jumps(r.realization, r.perceived_realization) for r in res] + [np.zeros(0)])
        bins = {}
        for lo, hi in zip(BINS[:-1], BINS[1:]):
            sel = (g >= lo) & (g < hi)
            bins[f"{lo:g}-{hi:g}"] = {"median_abs_error": float(np.median(e[sel])) if sel.any() else None,
                                      "p95": float(np.percentile(e[sel], 95)) if sel.any() else None,
                                      "steps": int(sel.sum())}
        totals = np.sum([r.violations.sum(axis=0) for r in res], axis=0)
        rows.append({"family": family, "episodes": episodes,
                     "collision_rate": bootstrap_ci(np.array([r.collided for r in res], float)),
                     "collisions": sum(r.collided for r in res),
                     "gap_error_by_bin": bins,
                     "max_jump": float(jumps.max()) if len(jumps) else None,
                     "jumps_over_1m": int((jumps > 1.0).sum()),
                     "lost_steps_40m": int(sum(lost_steps(r.realization, r.perceived_realization) for r in res)),
                     "totals": dict(zip(book.rule_names, totals.tolist()))})
    return rows


def section_detector(book, families, episodes: int, fogs: list[float], batch: int) -> list[dict]:
    import torch

    from safeperc.detector.checkpoint import load_policy

    torch.set_num_threads(1)
    policy = load_policy()
    dt = float(book.params["dt"])
    rows = []
    for fog in fogs:
        scs = [make_scenario(f, "eval", SEED + i, book.params) for f in families for i in range(episodes)]
        res = drive(book, scs, policy, fog=fog, batch=batch)
        for family in families:
            sel = [r for r in res if r.scenario.family == family]
            late = []
            for r in sel:
                if r.collided:
                    t_need, t_track = detection_timing(r.book, r.realization, r.perceived_realization, dt)
                    late.append({"seed": r.scenario.seed, "t_need": t_need, "t_track": t_track,
                                 "t_collision": r.collision.step * dt, "impact_speed": r.collision.impact_speed})
            totals = np.sum([r.violations.sum(axis=0) for r in sel], axis=0)
            rows.append({"family": family, "fog": fog, "episodes": len(sel),
                         "collision_rate": bootstrap_ci(np.array([r.collided for r in sel], float)),
                         "collisions": late, "totals": dict(zip(book.rule_names, totals.tolist()))})
    return rows


def _fmt(x, nd: int = 2) -> str:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{nd}f}"


def print_tables(out: dict) -> None:
    if "gt" in out:
        print("\n| family | map | episodes | r1 | r2 | r3 | r4 | collisions | states d < 0 | states d < d_0 "
              "| min gap (m) | r3/r4 states: reason |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for row in out["gt"]:
            t = list(row["totals"].values())
            why = ", ".join(f"{v} ({k})" for k, v in row["r3_r4_reasons"].items()) or "none"
            print(f"| {row['family']} | {row['map']} | {row['episodes']} | " + " | ".join(f"{x:.3g}" for x in t)
                  + f" | {row['collisions']} | {row['states_below_0']} | {row['states_below_d0']} | "
                  f"{_fmt(row['min_gap'], 3)} | {why} |")
    if "perfect" in out:
        bins = list(out["perfect"][0]["gap_error_by_bin"]) if out["perfect"] else []
        print("\n| family | episodes | collision rate [95% CI] | " + " | ".join(f"median err {b} m" for b in bins)
              + " | max jump (m) | lost steps (<= 40 m) | r2 | r3 | r4 |")
        print("|---|---|---|" + "---|" * len(bins) + "---|---|---|---|---|")
        for row in out["perfect"]:
            m, lo, hi = row["collision_rate"]
            errs = " | ".join(_fmt(row["gap_error_by_bin"][b]["median_abs_error"], 3) for b in bins)
            t = row["totals"]
            print(f"| {row['family']} | {row['episodes']} | {m:.2f} [{lo:.2f}, {hi:.2f}] | {errs} | "
                  f"{_fmt(row['max_jump'], 2)} | {row['lost_steps_40m']} | {t['clearance']:.3g} | "
                  f"{t['unnecessary_brake']:.3g} | {t['progress']:.3g} |")
    if "detector" in out:
        fogs = sorted({row["fog"] for row in out["detector"]})
        fams = list(dict.fromkeys(row["family"] for row in out["detector"]))
        print("\n| family | " + " | ".join(f"fog {f:g}" for f in fogs) + " |")
        print("|---|" + "---|" * len(fogs))
        cell = {(r["family"], r["fog"]): r for r in out["detector"]}
        for fam in fams:
            parts = []
            for f in fogs:
                m, lo, hi = cell[(fam, f)]["collision_rate"]
                parts.append(f"{m:.2f} [{lo:.2f}, {hi:.2f}]")
            print(f"| {fam} | " + " | ".join(parts) + " |")
        print("\ncollisions (detector): t_need = first state the controller brakes on ground truth; "
              "t_track = first confirmed track of the critical object")
        print("| family | fog | seed | t_need (s) | t_track (s) | late by (s) | t_collision (s) | impact (m/s) |")
        print("|---|---|---|---|---|---|---|---|")
        for r in out["detector"]:
            for c in r["collisions"]:
                late = c["t_track"] - c["t_need"] if np.isfinite(c["t_track"]) and np.isfinite(c["t_need"]) else None
                print(f"| {r['family']} | {r['fog']:g} | {c['seed']} | {_fmt(c['t_need'], 1)} | "
                      f"{_fmt(c['t_track'], 1)} | {_fmt(late, 1)} | {c['t_collision']:.1f} | {c['impact_speed']:.2f} |")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--section", choices=("gt", "perfect", "detector", "all"), default="all")
    p.add_argument("--episodes", type=int, default=50, help="episodes per family (and map, fog)")
    p.add_argument("--families", default=",".join(FAMILIES))
    p.add_argument("--fog", default="0,20,40,60", help="fog densities of the detector section")
    p.add_argument("--rules", default="repaired", help="rule file: a path, `repaired` (default) or `paper`")
    p.add_argument("--batch", type=int, default=64, help="detector episodes driven in lockstep")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    book = rulebook.load(rule_file(args.rules))
    families = [f for f in args.families.split(",") if f]
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        print(f"closed_loop_table: unknown families {', '.join(unknown)}", file=sys.stderr)
        return 2
    out: dict = {"rules": str(args.rules), "episodes": args.episodes}
    t0 = time.perf_counter()
    if args.section in ("gt", "all"):
        out["gt"] = section_gt(book, families, args.episodes)
    if args.section in ("perfect", "all"):
        out["perfect"] = section_perfect(book, families, args.episodes)
    if args.section in ("detector", "all"):
        out["detector"] = section_detector(book, families, args.episodes, [float(f) for f in args.fog.split(",")],
                                           args.batch)
    out["seconds"] = time.perf_counter() - t0
    print_tables(out)
    print(f"\n{out['seconds']:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

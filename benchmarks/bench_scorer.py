"""Scorer speed and memory: compiled numpy and torch vs a hand-written numpy version of the paper's four
rules, in the same process, on N states x 8 objects; the reference interpreter on a subsample.

    .venv/bin/python benchmarks/bench_scorer.py [--states 1000000] [--objects 8]

Prints time, ratio to the hand-written baseline, and peak traced memory (numpy; tracemalloc).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np
import torch

import rulebook


def random_world(n: int, m: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"ego.v": rng.uniform(0, 20, n), "ego.a": rng.uniform(-6, 2, n), "obj.d": rng.uniform(-2, 80, (n, m)),
            "obj.v": rng.uniform(-5, 20, (n, m)), "obj.a_brake": rng.uniform(3, 8, (n, m)),
            "obj.vehicle": rng.random((n, m)) < 0.7, "obj.in_path": rng.random((n, m)) < 0.4,
            "obj.valid": rng.random((n, m)) < 0.8}


def hand_written(w: dict[str, np.ndarray], p: dict[str, float], chunk: int = 1 << 14) -> np.ndarray:
    """The four rules of rules/paper.rb written directly in numpy, as a user would."""
    n = len(w["ego.v"])
    out = np.empty((n, 4))
    ab, tau, eps, r, a_max, v_lim, dt = (p[k] for k in ("a_brake", "tau", "eps", "r", "a_max", "v_lim", "dt"))
    with np.errstate(all="ignore"):
        for s in range(0, n, chunk):
            sl = slice(s, s + chunk)
            v, a = w["ego.v"][sl], w["ego.a"][sl]
            d, vi, abi = w["obj.d"][sl], w["obj.v"][sl], w["obj.a_brake"][sl]
            veh, inO = w["obj.vehicle"][sl], w["obj.valid"][sl] & w["obj.in_path"][sl]
            ve2 = (v * v / (2 * ab))[:, None]
            c = np.where(veh, np.maximum(0, ve2 - vi * vi / (2 * abi)), ve2)
            out[sl, 0] = np.where(inO & (d < eps), (v * v)[:, None], 0).sum(1)
            out[sl, 1] = np.where(inO, np.maximum(0, c - d), 0).sum(1)
            far = d > c + (v * tau)[:, None] + ab * tau * tau / 2
            all_far = np.where(inO, far, True).all(1)
            empty = ~inO.any(1)
            vmi = np.where(veh, np.sqrt(np.maximum(0, 2 * ab * (d + vi * vi / (2 * abi)))),
                           np.sqrt(np.maximum(0, 2 * ab * d)))
            v_max = np.where(inO, vmi, np.inf).min(1)
            a_t = np.where(empty, np.minimum(a_max, (v_lim - v) / dt),
                           np.where(all_far, np.minimum(a_max, (v_max - ab * dt - v) / dt), 0))
            out[sl, 2] = np.where(all_far, np.maximum(0, -a), 0)
            out[sl, 3] = np.where(all_far & (a_t > 0), np.maximum(r - a / a_t, 0), 0)
    return out


def timed(fn, repeat: int = 5):
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t)
    return best, result


def peak_memory(fn) -> float:
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, default=1_000_000)
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--reference-states", type=int, default=2000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    book = rulebook.load("rules/paper.rb")
    w = random_world(args.states, args.objects)
    # interleaved best-of-7, so that a load spike on the machine hits both alike
    t_hand = t_np = float("inf")
    for _ in range(7):
        t, ref = timed(lambda: hand_written(w, book.params), repeat=1)
        t_hand = min(t_hand, t)
        t, out = timed(lambda: book.score(w), repeat=1)
        t_np = min(t_np, t)
    assert np.allclose(out, ref, rtol=1e-9, atol=1e-9), "compiled numpy disagrees with the hand-written rules"
    t_torch, out_t = timed(lambda: book.score(w, backend="torch"))
    assert np.allclose(out_t.numpy(), ref, rtol=1e-9, atol=1e-9)
    sub = {k: v[: args.reference_states] for k, v in w.items()}
    t_ref, _ = timed(lambda: book.score(sub, backend="reference"), repeat=1)
    t_ref_full = t_ref * args.states / args.reference_states
    mem_hand = peak_memory(lambda: hand_written(w, book.params))
    mem_np = peak_memory(lambda: book.score(w))
    print(f"rules/paper.rb, {args.states} states x {args.objects} objects (torch threads: 1)")
    print(f"{'scorer':<28}{'time (s)':>10}{'x hand-written':>16}{'peak MiB':>10}")
    print(f"{'hand-written numpy':<28}{t_hand:>10.3f}{1.0:>16.2f}{mem_hand:>10.1f}")
    print(f"{'compiled numpy':<28}{t_np:>10.3f}{t_np / t_hand:>16.2f}{mem_np:>10.1f}")
    print(f"{'compiled torch (cpu)':<28}{t_torch:>10.3f}{t_torch / t_hand:>16.2f}{'':>10}")
    print(f"{'reference (extrapolated)':<28}{t_ref_full:>10.1f}{t_ref_full / t_hand:>16.0f}{'':>10}"
          f"   measured on {args.reference_states} states")


if __name__ == "__main__":
    main()

"""Scorer speed and memory: compiled numpy, torch and fused (numba) vs a hand-written numpy version of the
paper's four rules, in the same process, on N states x 8 objects; the reference interpreter on a
subsample; and the time it takes only to read the world's arrays once (the floor for any scorer).

    .venv/bin/python benchmarks/bench_scorer.py [--states 1000000] [--objects 8] [--json]

Prints time, ratio to the hand-written baseline, and peak traced memory (numpy; tracemalloc); with
--json, one object: {"hand_s", "numpy_s", "torch_s", "fused_s", "read_s", "fused_threads_2_s"} (seconds,
best of several runs; fused_s with one thread). Without --json it also splits `fused_s` into the world
checks every backend runs in `Rulebook.score` (shapes, types, one NaN/inf pass over the floats) and
the compiled kernel alone, each against the read time, and does the same for rules/repaired.rb.

How times are taken (so that a run on a shared machine can be judged): every time is wall clock
(time.perf_counter), the best of 7 rounds, the scorers interleaved within each round so that a load
spike hits all alike. One-thread times are also taken as process CPU time (time.process_time, best of
7) where the table says so: CPU time is what another job on the same core cannot inflate much. The
2-thread speed-up is wall(1 thread) / wall(2 threads) and means something only when a second core is
free: the load average over the last minute is printed (stderr with --json) with the number of cores,
and the 2-thread line says "not shown" when the load leaves less than one core idle (load > cores - 1).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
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


def read_once(w: dict[str, np.ndarray]) -> float:
    """Touch every byte of every array once, at memory speed: the time any scorer must spend."""
    acc = 0.0
    for v in w.values():
        acc += float(np.count_nonzero(v)) if v.dtype == np.bool_ else float(np.add.reduce(v, axis=None))
    return acc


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
    ap.add_argument("--json", action="store_true", help="print only the JSON object of times")
    args = ap.parse_args()
    torch.set_num_threads(1)
    book = rulebook.load("rules/paper.rb")
    w = random_world(args.states, args.objects)
    small = {k: v[:100] for k, v in w.items()}
    book.score(small, backend="fused", threads=1)  # compile (or load numba's cache) before timing
    book.score(small, backend="fused", threads=2)
    # interleaved best-of-7, so that a load spike on the machine hits all alike
    t_hand = t_np = t_fused = t_fused2 = t_read = float("inf")
    for _ in range(7):
        t, ref = timed(lambda: hand_written(w, book.params), repeat=1)
        t_hand = min(t_hand, t)
        t, out = timed(lambda: book.score(w), repeat=1)
        t_np = min(t_np, t)
        t, out_f = timed(lambda: book.score(w, backend="fused", threads=1), repeat=1)
        t_fused = min(t_fused, t)
        t, out_f2 = timed(lambda: book.score(w, backend="fused", threads=2), repeat=1)
        t_fused2 = min(t_fused2, t)
        t_read = min(t_read, timed(lambda: read_once(w), repeat=1)[0])
    assert np.allclose(out, ref, rtol=1e-9, atol=1e-9), "compiled numpy disagrees with the hand-written rules"
    assert np.allclose(out_f, ref, rtol=1e-9, atol=1e-9), "fused disagrees with the hand-written rules"
    assert out_f.tobytes() == out_f2.tobytes(), "fused with 2 threads differs from 1 thread"
    t_torch, out_t = timed(lambda: book.score(w, backend="torch"))
    assert np.allclose(out_t.numpy(), ref, rtol=1e-9, atol=1e-9)
    load = os.getloadavg()
    if args.json:
        print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores", file=sys.stderr)
        print(json.dumps({"hand_s": t_hand, "numpy_s": t_np, "torch_s": t_torch, "fused_s": t_fused,
                          "read_s": t_read, "fused_threads_2_s": t_fused2}))
        return
    sub = {k: v[: args.reference_states] for k, v in w.items()}
    t_ref, _ = timed(lambda: book.score(sub, backend="reference"), repeat=1)
    t_ref_full = t_ref * args.states / args.reference_states
    mem_hand = peak_memory(lambda: hand_written(w, book.params))
    mem_np = peak_memory(lambda: book.score(w))
    mem_fused = peak_memory(lambda: book.score(w, backend="fused", threads=1))
    size = sum(v.nbytes for v in w.values()) / 2**20
    print(f"rules/paper.rb, {args.states} states x {args.objects} objects ({size:.0f} MiB; torch threads: 1); "
          f"load average {load[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'scorer':<28}{'time (s)':>10}{'x hand-written':>16}{'x read':>8}{'peak MiB':>10}")
    rows = [("hand-written numpy", t_hand, mem_hand), ("compiled numpy", t_np, mem_np),
            ("compiled torch (cpu)", t_torch, None), ("fused (numba), 1 thread", t_fused, mem_fused),
            ("fused (numba), 2 threads", t_fused2, None), ("read the arrays once", t_read, None)]
    for name, t, mem in rows:
        print(f"{name:<28}{t:>10.3f}{t / t_hand:>16.3f}{t / t_read:>8.2f}{'' if mem is None else f'{mem:.1f}':>10}")
    print(f"{'reference (extrapolated)':<28}{t_ref_full:>10.1f}{t_ref_full / t_hand:>16.0f}{'':>8}{'':>10}"
          f"   measured on {args.reference_states} states")
    print(f"fused is {t_hand / t_fused:.1f}x faster than hand-written numpy (1 thread); {t_fused / t_read:.2f}x "
          "the read time")
    idle = (os.cpu_count() or 1) - load[0]
    scaling = f"2 threads: {t_fused / t_fused2:.2f}x the 1-thread speed (wall clock)"
    print(scaling if idle >= 1 else f"{scaling}: not shown, the load average {load[0]:.2f} leaves less than one of "
          f"{os.cpu_count()} cores idle")
    for path in ("rules/paper.rb", "rules/repaired.rb"):
        breakdown(rulebook.load(path), w, t_read)


def breakdown(book, w: dict[str, np.ndarray], t_read: float) -> None:
    """`Rulebook.score(backend="fused", threads=1)` = the world checks + the kernel: CPU times, best of 7."""
    from rulebook.world import validate_world

    fused = book._fused
    book.score({k: v[:100] for k, v in w.items()}, backend="fused", threads=1)  # compile first
    checked = validate_world(book.program, w)
    # Since the kernel checks NaN/inf as it reads (registry._FusedScorer), the checks outside it are the
    # shapes, dtypes and units only (and NaN/inf in the schema fields no rule reads).
    parts = {"score (checks + kernel)": lambda: book.score(w, backend="fused", threads=1),
             "world checks outside the kernel": lambda: validate_world(book.program, w, check_finite=False),
             "kernel alone (its NaN/inf check included)":
                 lambda: fused.evaluate(fused.rules, checked, book.params, threads=1),
             "read the arrays once": lambda: read_once(w)}
    best = dict.fromkeys(parts, float("inf"))
    for _ in range(7):
        for name, fn in parts.items():
            t = time.process_time()
            fn()
            best[name] = min(best[name], time.process_time() - t)
    print(f"{book.program.source}, fused, 1 thread, CPU time: " + "; ".join(
        f"{name} {t:.3f} s ({t / best['read the arrays once']:.2f}x read)" for name, t in best.items()))


if __name__ == "__main__":
    main()

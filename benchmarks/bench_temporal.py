"""Temporal kernels against rtamt's offline discrete-time monitor, per sample, in one process.

    PYTHONPATH=. python benchmarks/bench_temporal.py            # table
    PYTHONPATH=. python benchmarks/bench_temporal.py --json     # {"formulas": [...], "window_sweep": [...]}

Times are CPU time of this process (time.process_time): on a shared machine wall time also counts
the other users' processes. Signals: x ~ N(0, 1), 20,000 samples, dt = 1 s (interval bounds are
sample counts, rtamt's default period). For each formula: ours = best of `--repeat` runs of
stl.robustness (numpy), rtamt = one `StlDiscreteTimeSpecification().evaluate` (parse excluded), both
divided by the samples evaluated.
rtamt's timed `until` costs O(window^2) per sample (two nested loops over its buffers, whatever the
trace length), so it is measured on the first `--until-samples` samples only and reported per sample
(said in the output). Both results are compared on the samples both evaluated (tolerance 1e-9).
Window sweep: ours on always[0,w]((x > 0.5) -> eventually[0,w](x < 0)) and ((x < 0.5) until[0,w] (x < 0)),
w = 10 .. 10,000, measured round robin: the cost per sample must stay flat (within 2x).

`--batch` (not in the JSON): 1,000 realizations x 1,000 steps x 8 objects at dt = 0.1 s, a per-object
formula with past and future windows (ego.v, obj.d, obj.v), evaluated chunk by chunk
(Timeline.chunks); CPU time and tracemalloc's peak (numpy reports its buffers to it) per chunk size.
The online monitor's cost per step for 100 parallel runs is printed too.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

import numpy as np

from rulebook.temporal import stl
from rulebook.temporal.stl import Always, And, Compare, Const, Eventually, Implies, Interval, Once, Until, Var
from rulebook.temporal.timeline import Timeline

X = Var("x")


def lt(c: float) -> Compare:
    return Compare(X, "<", Const(c))


def gt(c: float) -> Compare:
    return Compare(X, ">", Const(c))


FORMULAS = [
    ("(x < 0.5) and (x > -0.5)", And(lt(0.5), gt(-0.5))),
    ("always[0,1000](x > 0.5 -> eventually[0,100](x < 0))",
     Always(Implies(gt(0.5), Eventually(lt(0), Interval(0, 100))), Interval(0, 1000))),
    ("(x < 0.5) until[0,1000] (x < 0)", Until(lt(0.5), lt(0), Interval(0, 1000))),
]
RTAMT_TEXT = {
    "(x < 0.5) and (x > -0.5)": "(x < 0.5) and (x > -0.5)",
    "always[0,1000](x > 0.5 -> eventually[0,100](x < 0))": "always[0,1000]((x > 0.5) -> eventually[0,100](x < 0))",
    "(x < 0.5) until[0,1000] (x < 0)": "(x < 0.5) until[0,1000] (x < 0)",
}
SWEEP = [10, 30, 100, 300, 1000, 3000, 10000]


def sweep_formula(w: int) -> stl.Formula:
    return And(Always(Implies(gt(0.5), Eventually(lt(0), Interval(0, w))), Interval(0, w)),
               Until(lt(0.5), lt(0), Interval(0, w)))


def ours_us(phi: stl.Formula, x: np.ndarray, repeat: int) -> tuple[float, np.ndarray]:
    timeline = Timeline.from_lengths([len(x)], 1.0)
    best = float("inf")
    out = None
    for _ in range(repeat):
        start = time.process_time()
        out = stl.robustness(phi, {"x": x}, timeline)
        best = min(best, time.process_time() - start)
    return best / len(x) * 1e6, out


def rtamt_us(text: str, x: np.ndarray) -> tuple[float, np.ndarray]:
    import rtamt

    logging.getLogger().setLevel(logging.ERROR)
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("x", "float")
    spec.declare_var("out", "float")
    spec.spec = f"out = {text}"
    spec.parse()
    data = {"time": list(range(len(x))), "x": [float(v) for v in x]}
    start = time.process_time()
    result = spec.evaluate(data)
    elapsed = time.process_time() - start
    return elapsed / len(x) * 1e6, np.array([v for _, v in result])


BATCH_FORMULA = Always(
    Implies(Once(Compare(Var("obj.d"), "<", Const(10.0)), Interval(0, 3.0)),
            Eventually(Compare(Var("obj.v"), ">", Var("ego.v")), Interval(0, 2.0))),
    Interval(0, 1.0))


def batch_report(seed: int, episodes: int = 1000, steps: int = 1000, objects: int = 8) -> None:
    import tracemalloc

    from rulebook.temporal.monitor import Monitor

    rng = np.random.default_rng(seed)
    timeline = Timeline.from_lengths([steps] * episodes, 0.1)
    n = timeline.n_states
    signals = {"ego.v": rng.normal(10, 2, size=n), "obj.d": rng.uniform(0, 50, size=(n, objects)),
               "obj.v": rng.normal(10, 3, size=(n, objects))}
    present = rng.random((n, objects)) < 0.9
    print(f"batch: {episodes} realizations x {steps} steps x {objects} objects, dt = 0.1 s; formula:")
    print("  always[0,1 s](once[0,3 s](obj.d < 10) -> eventually[0,2 s](obj.v > ego.v))")
    for chunk in (10_000, 100_000, 1_000_000):
        tracemalloc.start()
        start = time.process_time()
        violated = 0
        for a, b, sub in timeline.chunks(chunk):
            part = {k: v[a:b] for k, v in signals.items()}
            rho = stl.robustness(BATCH_FORMULA, part, sub, present[a:b])
            violated += int(((rho < 0) & present[a:b]).sum())
        elapsed = time.process_time() - start
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"  chunk {chunk:>9,d} states: {elapsed:6.2f} s CPU ({elapsed / (n * objects) * 1e9:5.1f} ns per "
              f"state x object), peak {peak / 2**20:7.1f} MiB; {violated} violating (state, object) pairs")
    runs = 100
    monitor = Monitor({"phi": BATCH_FORMULA}, 0.1, n_runs=runs)
    steps_online = 200
    start = time.process_time()
    for k in range(steps_online):
        row = slice(k, None, steps)  # step k of the first `runs` realizations
        monitor.step({key: v[row][:runs] for key, v in signals.items()}, present[row][:runs])
    elapsed = time.process_time() - start
    print(f"monitor: {runs} parallel runs, buffer {monitor.capacity} states: "
          f"{elapsed / steps_online * 1e3:.2f} ms CPU per step ({elapsed / steps_online / runs * 1e6:.1f} µs per run)")


def interstate_world(rng: np.random.Generator, episodes: int, steps: int, objects: int) -> dict:
    """Random traffic for rules/examples/interstate.rb: `episodes` realizations of `steps` states every 0.1 s,
    `objects` vehicle slots whose ids move between slots every state (the rules follow them by id)."""
    n = episodes * steps
    ids = np.argsort(rng.random((n, objects)), axis=1)  # a permutation of 0..objects-1 per state
    return {"ego.v": rng.uniform(15, 40, n), "ego.a": rng.normal(0, 2, n), "ego.v_lane": np.full(n, 36.0),
            "ego.d_fov": rng.uniform(50, 300, n), "obj.d": rng.uniform(-50, 120, (n, objects)),
            "obj.v": rng.uniform(10, 40, (n, objects)), "obj.a": rng.normal(0, 1, (n, objects)),
            "obj.same_lane": rng.random((n, objects)) < 0.5, "obj.cutting_in": rng.random((n, objects)) < 0.02,
            "obj.valid": rng.random((n, objects)) < 0.9, "obj.id": ids,
            "time.t": np.tile(np.arange(steps) * 0.1, episodes), "time.episode": np.repeat(np.arange(episodes), steps)}


def interstate_report(seed: int, episodes: int, steps: int, objects: int = 8) -> None:
    """R_G1..R_G4 scored through the language over a batch: CPU time and peak memory per chunk size."""
    import tracemalloc

    import rulebook

    book = rulebook.load("rules/examples/interstate.rb")
    world = interstate_world(np.random.default_rng(seed), episodes, steps, objects)
    n = episodes * steps
    print(f"interstate.rb (R_G1..R_G4): {episodes} realizations x {steps} steps x {objects} objects, dt = 0.1 s")
    for chunk in (10_000, 100_000):
        tracemalloc.start()
        start = time.process_time()
        totals = book.episode_totals(world, chunk_size=chunk)
        elapsed = time.process_time() - start
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        inputs = sum(v.nbytes for v in world.values()) / 2**20
        print(f"  chunk {chunk:>9,d} states: {elapsed:7.2f} s CPU ({elapsed / (n * objects) * 1e9:6.1f} ns per "
              f"state x object), peak {peak / 2**20:8.1f} MiB (inputs {inputs:.0f} MiB); "
              f"mean totals {np.round(totals.mean(axis=0), 3).tolist()}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true", help="print only the JSON summary")
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--until-samples", type=int, default=40,
                        help="samples for rtamt's timed until (O(window^2) per sample)")
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", action="store_true", help="also the 1,000 x 1,000 x 8 batch and the monitor")
    parser.add_argument("--interstate", type=int, nargs=2, metavar=("EPISODES", "STEPS"),
                        help="only: score rules/examples/interstate.rb on EPISODES x STEPS x 8 (e.g. 1000 1000)")
    args = parser.parse_args(argv)
    if args.interstate:
        interstate_report(args.seed, *args.interstate)
        return 0
    x = np.random.default_rng(args.seed).normal(size=args.samples)
    formulas = []
    notes = []
    for name, phi in FORMULAS:
        ours, values = ours_us(phi, x, args.repeat)
        subset = x if "until" not in name else x[:args.until_samples]
        theirs, their_values = rtamt_us(RTAMT_TEXT[name], subset)
        _, check = ours_us(phi, subset, 1)
        if not np.allclose(check, their_values, rtol=0, atol=1e-9):
            raise SystemExit(f"bench_temporal: ours and rtamt disagree on {name}")
        if len(subset) < len(x):
            notes.append(f"rtamt on `{name}` measured on {len(subset)} samples (its timed until is "
                         f"O(window^2) per sample); ours on {len(x)}")
        formulas.append({"name": name, "ours_us": ours, "rtamt_us": theirs})
    # round robin over the windows, best of `repeat` each: a load spike on a shared machine then hits
    # one try of every window rather than all tries of one
    best = {w: float("inf") for w in SWEEP}
    for _ in range(args.repeat):
        for w in SWEEP:
            best[w] = min(best[w], ours_us(sweep_formula(w), x, 1)[0])
    sweep = [{"window": w, "ours_us": best[w]} for w in SWEEP]
    if args.batch and not args.json:
        batch_report(args.seed)
    if args.json:
        print(json.dumps({"formulas": formulas, "window_sweep": sweep}))
        return 0
    print(f"{args.samples} samples, dt = 1 s; CPU µs per sample (ours: best of {args.repeat}; rtamt: one run)")
    print(f"{'formula':58s} {'ours':>10s} {'rtamt':>10s} {'ratio':>9s}")
    for f in formulas:
        print(f"{f['name']:58s} {f['ours_us']:10.4f} {f['rtamt_us']:10.2f} {f['rtamt_us'] / f['ours_us']:8.0f}x")
    for note in notes:
        print("note:", note)
    print("window sweep: always[0,w](x > 0.5 -> eventually[0,w](x < 0)) and ((x < 0.5) until[0,w] (x < 0))")
    for s in sweep:
        print(f"  w = {s['window']:6d}: {s['ours_us']:.4f} µs/sample")
    values = [s["ours_us"] for s in sweep]
    print(f"max/min over the sweep: {max(values) / min(values):.2f} (flat means within 2x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

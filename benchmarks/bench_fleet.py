"""Fleet scoring end to end: Parquet logs on disk (rules/paper.rb's world, 8 object slots) scored by the
local engine (numpy and fused backends) and by Ray Data on the same machine, decode included.

    .venv/bin/python benchmarks/bench_fleet.py [--states 1000000 10000000] [--ray] [--dir /tmp/fleet-bench]

For each size: the fleet is written once (`rulebook fleet`, 500 steps per log), then every engine runs
in a fresh subprocess so that its peak RSS (ru_maxrss) is its own. Prints states/s, peak RSS, and the
fraction of the local engine's time spent decoding Parquet (read + Arrow -> numpy) vs checking vs
scoring vs the exact per-log totals. With --json, one object per (size, engine).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPS = 500


def make_fleet(states: int, root: Path) -> Path:
    out = root / f"fleet-{states}"
    if (out / "done").is_file():
        return out
    from rulebook.fleet import FleetConfig, write_fleet

    t = time.perf_counter()
    write_fleet(FleetConfig(logs=max(1, states // STEPS), steps=STEPS, seed=0, logs_per_file=200), out)
    (out / "done").write_text(f"{time.perf_counter() - t:.1f} s\n")
    return out


def run_local(fleet: Path, backend: str, batch_size: int) -> dict:
    """The local engine's loop, timed by phase (the same calls as rulebook.logs.score_file)."""
    import rulebook
    from rulebook import logs

    book = rulebook.load("rules/paper.rb")
    files = logs.log_files([fleet])
    if backend == "fused":  # compile (or load numba's cache) outside the timing
        first = next(logs.LogFile(files[0], book.program).batches(100))
        logs.score_batch(book, first, backend, 1, "warm-up")
    phases = dict(decode=0.0, check=0.0, score=0.0, totals=0.0)
    states = 0
    start = time.perf_counter()
    for path in files:
        log = logs.LogFile(path, book.program)
        totals = logs.LogTotals(book.rule_names, tuple(r.over for r in book.rules))
        last, finished = {}, set()
        batches = log.batches(batch_size)
        while True:
            t0 = time.perf_counter()
            batch = next(batches, None)
            t1 = time.perf_counter()
            phases["decode"] += t1 - t0
            if batch is None:
                break
            logs.check_batch(log, batch, last, finished)
            t2 = time.perf_counter()
            scores = logs.score_batch(book, batch, backend, 1 if backend == "fused" else None, str(path))
            t3 = time.perf_counter()
            totals.add(batch.log_ids, scores, batch.log_codes, batch.log_names)
            t4 = time.perf_counter()
            phases["check"] += t2 - t1
            phases["score"] += t3 - t2
            phases["totals"] += t4 - t3
            states += len(batch.t)
    total = time.perf_counter() - start
    return {"states": states, "seconds": total, **{f"{k}_fraction": v / total for k, v in phases.items()}}


def run_ray(fleet: Path, backend: str, batch_size: int) -> dict:
    import ray

    import rulebook
    from rulebook import logs

    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    book = rulebook.load("rules/paper.rb")
    out = fleet.parent / f"ray-{fleet.name}.parquet"
    start = time.perf_counter()
    summary = logs.score_logs(book, [fleet], out, backend=backend, batch_size=batch_size, engine="ray")
    return {"states": summary.states, "seconds": time.perf_counter() - start}


def child(args) -> None:
    fn = {"local": run_local, "ray": run_ray}[args.child]
    result = fn(Path(args.fleet), args.backend, args.batch_size)
    result["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(result))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--states", type=int, nargs="+", default=[1_000_000])
    ap.add_argument("--batch-size", type=int, default=1 << 16)
    ap.add_argument("--dir", default="/tmp/rulebook-fleet-bench")
    ap.add_argument("--ray", action="store_true", help="also run the Ray engine (starts a local Ray)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--child", choices=("local", "ray"), help=argparse.SUPPRESS)
    ap.add_argument("--fleet", help=argparse.SUPPRESS)
    ap.add_argument("--backend", default="numpy", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    root = Path(args.dir)
    root.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    results = []
    for states in args.states:
        fleet = make_fleet(states, root)
        size = sum(p.stat().st_size for p in fleet.glob("*.parquet")) / 2**20
        runs = [("local", "numpy"), ("local", "fused")] + ([("ray", "fused")] if args.ray else [])
        for engine, backend in runs:
            cmd = [sys.executable, __file__, "--child", engine, "--fleet", str(fleet), "--backend", backend,
                   "--batch-size", str(args.batch_size)]
            done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
            if done.returncode != 0:
                print(done.stderr[-2000:], file=sys.stderr)
                raise SystemExit(f"{engine}/{backend} failed")
            r = json.loads(done.stdout.strip().splitlines()[-1])
            r.update(size=states, engine=engine, backend=backend, parquet_mib=size,
                     states_per_s=r["states"] / r["seconds"])
            results.append(r)
            if not args.json:
                fractions = "" if engine == "ray" else (
                    f"  decode {r['decode_fraction']:.0%} check {r['check_fraction']:.0%} "
                    f"score {r['score_fraction']:.0%} totals {r['totals_fraction']:.0%}")
                print(f"{states:>10,} states ({size:6.0f} MiB Parquet)  {engine:<5} {backend:<6} "
                      f"{r['seconds']:7.2f} s  {r['states_per_s']:>12,.0f} states/s  "
                      f"peak RSS {r['peak_rss_mib']:7.0f} MiB{fractions}", flush=True)
    load = os.getloadavg()
    if args.json:
        print(json.dumps({"load_average": load[0], "runs": results}))
    else:
        print(f"load average {load[0]:.2f} on {os.cpu_count()} cores; batch size {args.batch_size}")


if __name__ == "__main__":
    main()

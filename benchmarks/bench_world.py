"""Benchmark of the PyBullet world: closed-loop speed against rendering alone, the detector-data
sampler's speed, and (with --check) the ground-truth / blind violation tables of docs/world.md.

    .venv/bin/python benchmarks/bench_world.py                 # speed, default resolution (96)
    .venv/bin/python benchmarks/bench_world.py --check --seeds 50

Speed: one scenario's scene; "render only" renders the camera from the ego's moving pose (PyBullet
buffers -> metric depth), "closed loop" runs Episode.observe + Episode.step with ground-truth
perception (render, radar scan, fog, 2D boxes, schema, book.control, book.score, kinematics,
traffic), "with tracker" the same with the frames' exact 2D boxes through radar association, camera
depth and the Kalman tracker (perception/stack.py) feeding the controller. All in one process, one
thread, after a warm-up. Rules: rules/repaired.rb unless --rules says otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import track
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rulebook  # noqa: E402
from safeperc.perception.stack import TrackedPerception, perfect_boxes  # noqa: E402
from safeperc.world import (  # noqa: E402
    FAMILIES,
    CameraSpec,
    Episode,
    make_scenario,
    run_episode,
    sample_frames,
    stack_states,
)
from safeperc.world.rules import rule_file  # noqa: E402

TOL = 1e-9


def bench_loop(book, resolution: int, steps: int, family: str, map_name: str,
               chunk: int = 20) -> tuple[float, float, float, float]:
    """(render-only, closed-loop, closed-loop scoring every step, closed loop with the tracker) steps/s
    over the very same scenes (the tracker's run drives its own ego, so its scenes differ slightly).

    The closed loop runs `chunk` steps recording every step's ego pose and body poses; "render only"
    then replays those poses and times just the renders, so both see identical images. Chunks of the
    three measurements alternate, so a change in machine load hits all three alike.
    """
    camera = CameraSpec(resolution=resolution)
    scenario = make_scenario(family, map_name, 0, book.params)
    loop_time = render_time = per_step_time = tracked_time = 0.0
    tracked_perception = TrackedPerception(perfect_boxes)
    with Episode(book, scenario, camera) as ep, Episode(book, scenario, camera) as scored, \
            Episode(book, scenario, camera) as tracked:
        traffic = ep._traffic
        for _ in range(10):  # warm-up: first renders and the scorer's first call are slower
            ep.observe()
            ep.step()
        ep.reset()
        for start in range(0, steps, chunk):
            n = min(chunk, steps - start)
            poses = []
            t0 = time.perf_counter()
            for _ in range(n):
                ep.observe()
                poses.append((ep.ego_front_x, ep.ego_y, traffic.x.copy(), traffic.y.copy()))
                ep.step(score=False)
            book.score(stack_states([r.state for r in ep.records[-n:]]))  # run_episode scores at the end
            loop_time += time.perf_counter() - t0
            t0 = time.perf_counter()
            for _ in range(n):
                scored.observe()
                scored.step()  # scores x_t at once, as PerceptionEnv does for its reward
            per_step_time += time.perf_counter() - t0
            t0 = time.perf_counter()
            for _ in range(n):
                if tracked.done:
                    tracked.reset()
                    tracked_perception.reset()
                tracked.step(tracked_perception(tracked.observe()), score=False)
            book.score(stack_states([r.state for r in tracked.records[-n:]]))
            tracked_time += time.perf_counter() - t0
            for ego_x, ego_y, xs, ys in poses:
                for body, x, y, heading in zip(traffic.body_ids, xs, ys, traffic.heading):
                    ep.scene.place(body, x, y, int(heading))
                t0 = time.perf_counter()
                ep.scene.render(camera, ego_x, ego_y)
                render_time += time.perf_counter() - t0
            for body, x, y, heading in zip(traffic.body_ids, traffic.x, traffic.y, traffic.heading):
                ep.scene.place(body, x, y, int(heading))  # back to the loop's own state
    return steps / render_time, steps / loop_time, steps / per_step_time, steps / tracked_time


def bench_frames(map_name: str, n: int, resolution: int) -> float:
    t0 = time.perf_counter()
    count = sum(1 for _ in sample_frames(map_name, n, seed=0, resolution=resolution))
    return count / (time.perf_counter() - t0)


def check(book, seeds: int, console: Console) -> None:
    """Ground-truth totals per rule and blind collision counts, every family and map."""
    gt = Table(title=f"ground-truth perception: summed violation over {seeds} episodes of 100 steps")
    gt.add_column("family")
    gt.add_column("map")
    for name in book.rule_names:
        gt.add_column(name, justify="right")
    gt.add_column(f"states > {TOL:g}", justify="right")
    gt.add_column("states over v_lim", justify="right")
    gt.add_column("blind: episodes colliding", justify="right")
    jobs = [(f, m) for f in FAMILIES for m in ("train", "eval")]
    for family, map_name in track(jobs, description="episodes", console=console):
        totals = np.zeros(len(book.rule_names))
        bad_states = over = collided = 0
        for seed in range(seeds):
            r = run_episode(book, family, map_name=map_name, seed=seed, render=False)
            totals += r.violations.sum(axis=0)
            bad_states += int((r.violations > TOL).any(axis=1).sum())
            over += int((r.realization["ego.v"] > book.params["v_lim"]).sum())
            with Episode(book, make_scenario(family, map_name, seed, book.params)) as ep:
                for _ in range(100):
                    ep.step([])
                    if ep.done:
                        break
                collided += int(ep.collision is not None)
        gt.add_row(family, map_name, *(f"{t:.3g}" for t in totals), str(bad_states), str(over),
                   f"{collided}/{seeds}")
    console.print(gt)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=96)
    parser.add_argument("--steps", type=int, default=400, help="steps timed per measurement")
    parser.add_argument("--frames", type=int, default=400, help="frames timed for sample_frames")
    parser.add_argument("--rules", default="repaired", help="a path, `repaired` (default) or `paper`")
    parser.add_argument("--check", action="store_true", help="also print the violation tables")
    parser.add_argument("--seeds", type=int, default=50)
    args = parser.parse_args()
    console = Console(width=130)
    book = rulebook.load(rule_file(args.rules))

    table = Table(title=f"closed loop vs rendering alone, {args.resolution}x{args.resolution}, one thread")
    for col in ("scenario", "map", "render only", "closed loop", "loop / render", "loop, scored per step",
                "/ render", "loop with tracker", "/ render"):
        table.add_column(col, justify="right")
    for family, map_name in (("lead_brake", "train"), ("distractors", "eval")):
        render, loop, per_step, tracked = bench_loop(book, args.resolution, args.steps, family, map_name)
        table.add_row(family, map_name, f"{render:.0f}/s", f"{loop:.0f}/s", f"{loop / render:.0%}",
                      f"{per_step:.0f}/s", f"{per_step / render:.0%}", f"{tracked:.0f}/s", f"{tracked / render:.0%}")
    console.print(table)

    frames = Table(title="sample_frames (detector data)")
    for col in ("map", "resolution", "frames/s"):
        frames.add_column(col, justify="right")
    for map_name in ("train", "eval"):
        frames.add_row(map_name, str(args.resolution), f"{bench_frames(map_name, args.frames, args.resolution):.0f}")
    console.print(frames)

    if args.check:
        check(book, args.seeds, console)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The tracker's Kalman filter against filterpy's (`filterpy.kalman.KalmanFilter`, one object per track):
the same tracks to 1e-9, and the time per frame of each, on the measurements of real episodes.

Data flow: perfect-boxes episodes (perception/drive.py, fog 0) -> every frame's `Measurements` and
odometry, recorded once -> replayed through `perception.tracker.Tracker` (predict, gate, update: batched
numpy over tracks) and through `FilterpyTracker`, the same class with the filter's predict and update
done by one filterpy KalmanFilter per track (association and track management unchanged, so both see
the same tracks) -> max |difference| of every confirmed track's gap, lateral and speed, and CPU time
per frame, interleaved best of 7.

    pip install filterpy        # (and scipy, which it imports); not a dependency of the project
    python benchmarks/bench_tracker.py [--episodes 3]

Why this exists: issue 13 asks for a well-kept library for the filter where one fits, or a small
documented implementation if measured better; docs/world.md (Perception stack) has the numbers.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import rulebook  # noqa: E402
from safeperc.perception.stack import PerceptionStack, perfect_boxes  # noqa: E402
from safeperc.perception.tracker import Tracker, TrackerSpec  # noqa: E402
from safeperc.world.loop import Episode, step_lockstep  # noqa: E402
from safeperc.world.rules import DEFAULT_RULES  # noqa: E402
from safeperc.world.scenarios import make_scenario  # noqa: E402

FAMILIES = ("lead_brake", "distractors", "ped_behind_parked", "cut_in")


class FilterpyTracker(Tracker):
    """`Tracker` whose predict and update are filterpy's, one KalmanFilter per track (x, P mirrored
    into the arrays the association and track management read)."""

    def reset(self) -> None:
        super().reset()
        self.kfs: list = []

    def _new_filter(self, x: np.ndarray, P: np.ndarray):
        from filterpy.kalman import KalmanFilter

        kf = KalmanFilter(dim_x=4, dim_z=3)
        kf.F, kf.Q = self._F.copy(), self._Q.copy()
        kf.x, kf.P = x.reshape(4, 1).copy(), P.copy()
        return kf

    def _mirror(self) -> None:
        if self.kfs:
            self.x = np.stack([kf.x[:, 0] for kf in self.kfs])
            self.P = np.stack([kf.P for kf in self.kfs])

    def _predict(self) -> None:
        for kf in self.kfs:
            kf.predict()
        self._mirror()

    def _update(self, t: np.ndarray, z: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
        for a, i in enumerate(t):
            self.kfs[int(i)].update(z[a].reshape(3, 1), R=R[a], H=H[a])
        self._mirror()

    def _select(self, keep: np.ndarray) -> None:
        super()._select(keep)
        self.kfs = [kf for kf, k in zip(self.kfs, keep) if k]

    def _birth(self, z, R, has_speed, cls, score) -> None:
        n_before = len(self.ids)
        super()._birth(z, R, has_speed, cls, score)
        self.kfs += [self._new_filter(self.x[i], self.P[i]) for i in range(n_before, len(self.ids))]


def record(book, episodes: int) -> list[list[tuple]]:
    """Per episode: every frame's (Measurements, odometry), from a perfect-boxes drive."""
    out = []
    for family in FAMILIES:
        for seed in range(episodes):
            stack = PerceptionStack(tracker_spec=TrackerSpec(dt=float(book.params["dt"])))
            frames = []
            with Episode(book, make_scenario(family, "eval", 70_001 + seed, book.params)) as ep:
                for _ in range(100):
                    if ep.done:
                        break
                    frame = ep.observe()
                    perceived = stack.update(frame, *perfect_boxes(frame))
                    frames.append((stack.last_measurements, frame.odometry))
                    step_lockstep([ep], [perceived])
            out.append(frames)
    return out


def replay(cls, spec: TrackerSpec, episodes: list[list[tuple]]) -> list[list]:
    views = []
    for frames in episodes:
        tracker = cls(spec)
        views.append([tracker.update(m, odo) for m, odo in frames])
    return views


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=3, help="episodes per family")
    args = p.parse_args(argv)
    try:
        import filterpy  # noqa: F401
    except ImportError:
        print("bench_tracker needs filterpy (pip install filterpy scipy)", file=sys.stderr)
        return 2
    book = rulebook.load(DEFAULT_RULES)
    episodes = record(book, args.episodes)
    spec = TrackerSpec(dt=float(book.params["dt"]))
    ours, theirs = replay(Tracker, spec, episodes), replay(FilterpyTracker, spec, episodes)
    worst, tracks = 0.0, 0
    for ep_a, ep_b in zip(ours, theirs):
        for va, vb in zip(ep_a, ep_b):
            assert [v.track_id for v in va] == [v.track_id for v in vb], "the two trackers' tracks differ"
            for a, b in zip(va, vb):
                worst = max(worst, abs(a.gap - b.gap), abs(a.lateral - b.lateral),
                            abs(a.speed_estimate - b.speed_estimate))
                tracks += 1
    n_frames = sum(len(f) for f in episodes)
    best = {Tracker: np.inf, FilterpyTracker: np.inf}
    for _ in range(7):
        for cls in best:
            t0 = time.process_time()
            replay(cls, spec, episodes)
            best[cls] = min(best[cls], time.process_time() - t0)
    ms = {cls: 1000 * t / n_frames for cls, t in best.items()}
    print(f"{len(episodes)} episodes, {n_frames} frames, {tracks} confirmed track-frames compared")
    print(f"max |difference| of gap, lateral, speed: {worst:.2e}")
    print(f"tracker.Tracker (batched numpy): {ms[Tracker]:.3f} ms per frame")
    print(f"filterpy KalmanFilter per track:  {ms[FilterpyTracker]:.3f} ms per frame "
          f"({ms[FilterpyTracker] / ms[Tracker]:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

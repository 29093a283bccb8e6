"""hypothesis strategies shared by the temporal tests (no tests here): random formulas, random ragged batches."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

from rulebook.temporal import stl
from rulebook.temporal.timeline import Timeline

DT = 0.5  # seconds per sample in the random batches; intervals are drawn in seconds


def _interval(future: bool, max_hi: int = 5):
    @st.composite
    def draw(data):
        lo = data(st.integers(0, 3))
        if not future and data(st.integers(0, 5)) == 0:
            return stl.Interval(lo * DT, math.inf)
        hi = lo + data(st.integers(0, max_hi))
        # sometimes bounds off the grid: [a, b] still means the multiples of dt inside it
        wiggle = data(st.sampled_from([0.0, 0.0, 0.2]))
        a = max(lo * DT - wiggle, 0.0)
        return stl.Interval(a, hi * DT + wiggle)

    return draw()


def expressions(names=("x", "y")):
    leaves = st.one_of(st.sampled_from([stl.Var(n) for n in names]),
                       st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0]).map(stl.Const))
    return st.recursive(leaves, lambda e: st.one_of(
        st.builds(stl.PrevValue, e, st.sampled_from([None, 0.0, 2.0])),
        st.builds(stl.Aggregate, st.sampled_from(["max", "min", "sum"]), e, _interval(False, 4), st.just(False)),
        st.builds(stl.Aggregate, st.sampled_from(["max", "min", "sum"]), e, _interval(True, 4), st.just(True)),
    ), max_leaves=2)


def formulas(names=("x", "y"), max_leaves: int = 6):
    atoms = st.builds(stl.Compare, expressions(names), st.sampled_from(stl.COMPARISONS), expressions(names))
    return st.recursive(atoms, lambda f: st.one_of(
        st.builds(stl.Not, f),
        st.builds(stl.And, f, f),
        st.builds(stl.Or, f, f),
        st.builds(stl.Implies, f, f),
        st.builds(stl.Prev, f),
        st.builds(stl.Next, f),
        st.builds(stl.Once, f, _interval(False)),
        st.builds(stl.Historically, f, _interval(False)),
        st.builds(stl.Since, f, f, _interval(False)),
        st.builds(stl.Eventually, f, _interval(True)),
        st.builds(stl.Always, f, _interval(True)),
        st.builds(stl.Until, f, f, _interval(True)),
    ), max_leaves=max_leaves)


@st.composite
def batches(draw, objects: bool = False, max_episodes: int = 4, max_length: int = 12):
    """(timeline, signals, present): x (N,) or (N, M) per object, y (N,) for the ego; values on a
    coarse grid so that ties and exact-equality comparisons happen."""
    lengths = draw(st.lists(st.integers(1, max_length), min_size=1, max_size=max_episodes))
    timeline = Timeline.from_lengths(lengths, DT)
    n = timeline.n_states
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    m = draw(st.integers(1, 3)) if objects else 0
    shape = (n, m) if objects else (n,)
    grid = draw(st.booleans())
    x = rng.integers(-4, 5, size=shape) / 4 if grid else rng.normal(size=shape)
    y = rng.integers(-4, 5, size=n) / 4 if grid else rng.normal(size=n)
    present = rng.random(shape) < 0.75 if objects else None
    return timeline, {"x": x, "y": y}, present

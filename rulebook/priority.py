"""Comparing realizations under a rulebook's priority order (Censi et al., 2019).

x1 is at least as good as x2 when every rule on which x1 is worse is outranked by a rule on which x1
is better. From the two directions: better, worse, equal (both hold, hence every rule ties within
the tolerance) or incomparable (neither). Ties use a tolerance, never float `==`.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence

import numpy as np

from rulebook import ir

Totals = Sequence[float] | np.ndarray  # per-rule totals, in the order of the rule names


class Comparison(str, enum.Enum):
    BETTER = "better"
    WORSE = "worse"
    EQUAL = "equal"
    INCOMPARABLE = "incomparable"


def at_least_as_good(s1: Totals, s2: Totals, names: Sequence[str],
                     above: Mapping[str, frozenset[str]], tol: float) -> bool:
    index = {n: i for i, n in enumerate(names)}
    for i, r in enumerate(names):
        worse = s1[i] > s2[i] + tol  # then some higher rule must make up for it
        if worse and not any(s1[index[h]] < s2[index[h]] - tol for h in above[r]):
            return False
    return True


def compare_scores(s1: Totals, s2: Totals, names: Sequence[str], priority: ir.Priority,
                   tol: float = 1e-9) -> Comparison:
    """Compare two realizations given their per-rule totals (same order as `names`)."""
    a = at_least_as_good(s1, s2, names, priority.above, tol)
    b = at_least_as_good(s2, s1, names, priority.above, tol)
    if a and b:
        return Comparison.EQUAL
    if a:
        return Comparison.BETTER
    if b:
        return Comparison.WORSE
    return Comparison.INCOMPARABLE

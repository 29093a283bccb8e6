"""Rulebook comparison (Censi et al.): better, worse, equal, incomparable, with a tolerance."""

from __future__ import annotations

import pytest

import rulebook
from rulebook import Comparison

SRC = """world { ego { v: float m/s } }
rule a = max(0, ego.v)
rule b = max(0, ego.v)
rule c = max(0, ego.v)
rulebook { a > b, c }
"""


@pytest.mark.parametrize(
    "x1, x2, expected",
    [
        ([0, 0, 0], [0, 0, 0], Comparison.EQUAL),
        ([0, 0, 0], [1e-12, 0, 0], Comparison.EQUAL),  # within tolerance
        ([0, 5, 5], [1, 0, 0], Comparison.BETTER),  # better on the top rule outweighs the rest
        ([1, 0, 0], [0, 5, 5], Comparison.WORSE),
        ([0, 1, 0], [0, 0, 1], Comparison.INCOMPARABLE),  # b and c share a level: neither outranks
        ([0, 0, 1], [0, 0, 2], Comparison.BETTER),
        ([0, 1, 1], [0, 1, 1], Comparison.EQUAL),
    ],
)
def test_compare_totals(x1, x2, expected):
    book = rulebook.loads(SRC)
    assert book.compare(x1, x2) == expected


def test_compare_realizations():
    """Worlds are scored and aggregated before comparison."""
    import numpy as np

    book = rulebook.loads(SRC)
    slow = {"ego.v": np.array([1.0, 1.0]), "obj.valid": np.zeros((2, 0), bool)}
    fast = {"ego.v": np.array([1.0, 3.0]), "obj.valid": np.zeros((2, 0), bool)}
    assert book.compare(slow, fast) == Comparison.BETTER
    assert book.compare(fast, slow).value == "worse"


def test_no_rulebook_means_all_incomparable():
    book = rulebook.loads(SRC.replace("rulebook { a > b, c }", ""))
    assert book.compare([0, 1, 0], [1, 0, 0]) == Comparison.INCOMPARABLE

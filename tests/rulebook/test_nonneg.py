"""The z3 proof that rule scores are >= 0, and its counterexamples."""

from __future__ import annotations

from pathlib import Path

import pytest

import rulebook
from rulebook.nonneg import prove_nonnegative

HEAD = "param k = 1.0 m where k > 0\nworld { ego { v: float m/s } object { d: float m } }\nset O = objects\n"


@pytest.mark.parametrize("path", sorted(str(p) for p in Path("rules").rglob("*.rb")))
def test_every_shipped_rule_is_proved_nonnegative_for_any_number_of_objects(path):
    results = prove_nonnegative(rulebook.compile_file(path))
    assert all(r.status == "proved" for r in results), results


@pytest.mark.parametrize(
    "rule",
    ["rule bad = sum(k - o.d for o in O)", "rule bad = max(o.d for o in O)", "rule bad = ego.v - 1 [m/s]"],
)
def test_a_rule_that_can_go_negative_is_rejected_with_a_counterexample(rule):
    with pytest.raises(rulebook.NonNegativityError) as info:
        rulebook.loads(HEAD + rule, name="neg.rb")
    message = str(info.value)
    assert message.startswith("neg.rb:4:1:")
    assert "< 0 at" in message


def test_constraints_are_assumed():
    """k - d is negative for some worlds, but max(0, .) and a constraint-bounded param are fine."""
    rulebook.loads(HEAD + "rule ok = sum(max(0, k - o.d) for o in O) + k")

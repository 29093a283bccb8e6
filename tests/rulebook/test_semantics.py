"""Hand-checkable tables, rtamt-style: each construct's value on small states, on every backend."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rulebook
from rulebook.backends import registry

SCHEMA = """
param k = 2.0
world {
  ego { x: float 1  flag: bool }
  object { y: float 1  b: bool  kind: enum(car, truck, pedestrian) }
}
set S = objects where o.b
"""
# one state: ego.x = 3, flag = true; objects (y, b, kind): (1, T, car) (4, F, truck) (-2, T, pedestrian)
# and a padded slot that is not valid
WORLD = {
    "ego.x": np.array([3.0]), "ego.flag": np.array([True]),
    "obj.y": np.array([[1.0, 4.0, -2.0, 100.0]]), "obj.b": np.array([[True, False, True, True]]),
    "obj.kind": np.array([[0, 1, 2, 2]]), "obj.valid": np.array([[True, True, True, False]]),
}
EMPTY = {**{k: v[:, :0] if k.startswith("obj.") else v for k, v in WORLD.items()}}

TABLE = [
    ("ego.x + k", 5.0), ("ego.x - k * 2", -1.0), ("ego.x / k", 1.5), ("ego.x ^ 2", 9.0), ("-ego.x ^ 2", -9.0),
    ("2 ^ -1", 0.5), ("sqrt(ego.x + 1)", 2.0), ("sqrt(-4)", 0.0), ("abs(-ego.x)", 3.0), ("min(ego.x, k, 7)", 2.0),
    ("max(ego.x, k)", 3.0), ("clip(ego.x, -1, 1)", 1.0), ("clip(-ego.x, -1, 1)", -1.0),
    ("if ego.x > 2 then 1 elif ego.x > 0 then 2 else 3", 1.0),
    ("if ego.x > 5 then 1 elif ego.x > 0 then 2 else 3", 2.0),
    ("if ego.x > 5 then 1 elif ego.x > 4 then 2 else 3", 3.0),
    ("if ego.flag and not (ego.x == 3) then 1 else 0", 0.0), ("if ego.flag or ego.x < 0 then 1 else 0", 1.0),
    ("if ego.x != 3 then 1 else 0", 0.0), ("if ego.x >= 3 and ego.x <= 3 then 1 else 0", 1.0),
    ("sum(o.y for o in objects)", 3.0), ("sum(o.y for o in S)", -1.0), ("sum(o.y for o in objects if o.y > 0)", 5.0),
    ("min(o.y for o in objects)", -2.0), ("max(o.y for o in S)", 1.0), ("count(S)", 2.0),
    ("count(o.y > 0 for o in objects)", 2.0), ("if all(o.y < 5 for o in objects) then 1 else 0", 1.0),
    ("if any(o.y > 5 for o in objects) then 1 else 0", 0.0),
    ('count(o.kind == "pedestrian" for o in objects)', 1.0), ('sum(o.y for o in objects if o.kind != "car")', 2.0),
    ("sum(sum(p.y * o.y for p in objects) for o in S)", -3.0),  # nested: (1 + -2) * (1 + 4 - 2)
    ("if empty(S) then 1 else 0", 0.0),
]
EMPTY_TABLE = [  # the empty-set identities
    ("sum(o.y for o in objects)", 0.0), ("min(o.y for o in objects)", math.inf),
    ("max(o.y for o in objects)", -math.inf), ("if all(o.y > 0 for o in objects) then 1 else 0", 1.0),
    ("if any(o.y > 0 for o in objects) then 1 else 0", 0.0), ("count(objects)", 0.0),
    ("if empty(objects) then 1 else 0", 1.0),
]


def _value(expr: str, world, backend: str) -> float:
    """The expression's value, as a controller's command (a rule must score >= 0; a command may not)."""
    book = rulebook.loads(SCHEMA + f"controller c = ({expr}) * 1 [m/s^2]\n", verify=False)
    out = book.control(world, backend=backend)
    return float(out[0])


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
@pytest.mark.parametrize("expr, expected", TABLE)
def test_construct_table(expr, expected, backend):
    assert _value(expr, WORLD, backend) == pytest.approx(expected)


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
@pytest.mark.parametrize("expr, expected", EMPTY_TABLE)
def test_empty_set_identities(expr, expected, backend):
    assert _value(expr, EMPTY, backend) == expected


def test_nan_in_a_taken_branch_is_reported_with_the_rule():
    book = rulebook.loads(SCHEMA + "rule r = (ego.x - 3) / (ego.x - 3)\n", verify=False)
    with pytest.raises(rulebook.EvaluationError, match="rule `r` is NaN at state 0"):
        book.score(WORLD)


def test_division_by_zero_in_an_untaken_branch_is_harmless():
    book = rulebook.loads(SCHEMA + "rule r = if ego.x == 3 then 0 else 1 / (ego.x - 3)\n", verify=False)
    assert book.score(WORLD)[0, 0] == 0.0


def test_torch_is_differentiable_through_untaken_branches():
    """Gradients stay finite where an untaken branch divides by zero or takes sqrt of a negative."""
    import torch

    book = rulebook.loads(SCHEMA + "rule r = if ego.x > -5 then ego.x ^ 2 else 1 / ego.x + sqrt(ego.x)\n",
                          verify=False)
    x = torch.tensor([3.0, 0.0, -1.0], dtype=torch.float64, requires_grad=True)
    world = {"ego.x": x, "ego.flag": torch.ones(3, dtype=torch.bool), "obj.y": torch.zeros(3, 0),
             "obj.b": torch.zeros(3, 0, dtype=torch.bool), "obj.kind": torch.zeros(3, 0, dtype=torch.int64),
             "obj.valid": torch.zeros(3, 0, dtype=torch.bool)}
    book.score(world, backend="torch").sum().backward()
    assert x.grad.tolist() == pytest.approx([6.0, 0.0, -2.0])


@pytest.mark.parametrize("backend", ["reference", "numpy", "torch"])
def test_a_negative_score_is_reported_with_the_rule_the_state_and_its_values(backend):
    """The static proof is over the reals; the scorers check every value: a rule accepted `unproved`
    that goes negative is an EvaluationError naming the rule, the state and the world's values."""
    book = rulebook.loads(SCHEMA + "rule r unproved = ego.x - 2.5\n", verify=False)
    world = {**WORLD, "ego.x": np.array([3.0])}
    assert book.score(world, backend=backend)[0, 0] == 0.5
    world2 = {k: np.concatenate([v, v]) for k, v in WORLD.items()}
    world2["ego.x"] = np.array([3.0, 2.0])
    with pytest.raises(rulebook.EvaluationError) as info:
        book.score(world2, backend=backend)
    message = str(info.value)
    assert "rule `r` is -0.5 < 0 at state 1" in message
    assert "ego.x = 2" in message and "obj.y = [1, 4, -2]" in message  # valid objects only


def test_reference_sum_overflows_like_ieee_instead_of_raising():
    """Audit finding 16: finite terms whose partial sums overflow gave `OverflowError` in fsum; the
    reference now gives +inf as the array backends do, and inf + -inf is NaN."""
    import math

    from rulebook.backends.reference import AGGREGATE

    total = AGGREGATE["sum"][1]
    assert total([1e308, 1e308]) == math.inf
    assert total([-1e308, -1e308]) == -math.inf
    assert math.isnan(total([math.inf, -math.inf]))
    assert total([0.1] * 10) == 1.0  # still the correctly rounded sum (plain addition gives 0.9999999999999999)


SIGNED_ZERO = [  # ties between 0 and -0 keep the first argument (Python's min/max); the sign shows through 1/x
    ("1 / min(ego.x * 0, -ego.x * 0)", math.inf), ("1 / min(-ego.x * 0, ego.x * 0)", -math.inf),
    ("1 / max(ego.x * 0, -ego.x * 0)", math.inf), ("1 / max(-ego.x * 0, ego.x * 0)", -math.inf),
    ("1 / min(-ego.x * 0, ego.x * 0, 1)", -math.inf), ("1 / clip(-ego.x * 0, 0, 1)", -math.inf),
    ("1 / clip(ego.x * 0, -ego.x * 0, 1)", math.inf),
]


@pytest.mark.parametrize("backend", registry.names("scorer"))
@pytest.mark.parametrize("expr, expected", SIGNED_ZERO)
def test_two_argument_min_max_keep_the_first_of_equal_zeros_in_every_backend(expr, expected, backend):
    if backend == "fused":
        pytest.importorskip("numba")
    assert _value(expr, WORLD, backend) == expected

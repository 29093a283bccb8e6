"""The random-program strategy (programs.py) is not vacuous: over a fixed sample it reaches every
operator, function, aggregate and node kind, so the agreement tests that draw from it (every backend
in rulebook.api.BACKENDS, fused included) exercise all of them."""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings

import rulebook
from rulebook import ir
from tests.rulebook.programs import rule_files

EXPECTED = {
    "add", "sub", "mul", "div", "pow", "neg",  # arithmetic
    "lt", "le", "gt", "ge", "eq", "ne", "and", "or", "not",  # comparisons and logic
    "sqrt", "abs", "min", "max", "clip",  # functions
    "sum", "count", "all", "any",  # aggregates (min/max also as aggregates)
    "Const", "Param", "EgoField", "ObjField", "DefRef", "Piecewise",  # node kinds
}


def test_the_generator_reaches_every_construct():
    seen: set[str] = set()

    # derandomized: a fixed sample, so the assertion is about the strategy, not one lucky draw
    @settings(max_examples=200, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(rule_files())
    def collect(text):
        program = rulebook.loads(text, verify=False).program  # every generated file type-checks
        roots = [b for _, b in program.defs] + [r.body for r in program.rules] + [c.body for c in program.controllers]
        for root in roots:
            for n in ir.walk(root):
                seen.add(str(getattr(n, "op", None) or getattr(n, "fn", None) or type(n).__name__))

    collect()
    assert seen >= EXPECTED, EXPECTED - seen

"""rulebook: a declarative language for AV safety rules.

Data flow: a `.rb` file -> lark parse tree (grammar.lark) -> syntax tree (syntax.py) -> typed IR
(typecheck.py) -> backends (backends/) -> the `Rulebook` facade (api.py) that users import:

    book = rulebook.load("rules/paper.rb", params={"a_brake": 3.5})
    scores = book.score(world)            # (N, K) float64
"""

from rulebook.api import Rulebook, compile_file, load, loads, monitor
from rulebook.errors import (
    EvaluationError,
    NonNegativityError,
    ParamError,
    PriorityError,
    RulebookError,
    RuleNameError,
    RuleSyntaxError,
    RuleTypeError,
    UnitError,
    WorldError,
)
from rulebook.priority import Comparison

__all__ = [
    "Comparison", "EvaluationError", "NonNegativityError", "ParamError", "PriorityError", "RuleNameError",
    "RuleSyntaxError", "RuleTypeError", "Rulebook", "RulebookError", "UnitError", "WorldError",
    "compile_file", "load", "loads", "monitor",
]

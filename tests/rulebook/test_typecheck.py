"""Static checks before any backend: names, duplicates, types, units, priorities, parameters."""

from __future__ import annotations

import pytest

import rulebook

SCHEMA = """
param a_brake = 3.0 m/s^2 where a_brake > 0
param tau = 1.0 s where tau > 0
world {
  ego { v: float m/s  a: float m/s^2 }
  object { d: float m  v: float m/s  vehicle: bool  kind: enum(car, pedestrian) }
}
set O = objects where o.vehicle
"""


def _error(body: str, kind=rulebook.RulebookError) -> str:
    with pytest.raises(kind) as info:
        rulebook.loads(SCHEMA + body, name="t.rb")
    return str(info.value)


@pytest.mark.parametrize(
    "body, kind, fragment",
    [
        ("rule x = ego.vv", rulebook.RuleNameError, "did you mean `v`"),
        ("rule x = a_brak", rulebook.RuleNameError, "did you mean `a_brake`"),
        ("rule x = sum(o.dd for o in O)", rulebook.RuleNameError, "did you mean `d`"),
        ("rule x = sum(o.d for o in Q)", rulebook.RuleNameError, "unknown set `Q`"),
        ("rule x = foo(1)", rulebook.RuleNameError, "unknown function"),
        ("param a_brake = 1.0 m/s^2", rulebook.RuleNameError, "already defined"),
        ("rule x = 0\nrule x = 0", rulebook.RuleNameError, "already defined"),
        ("def f = g\ndef g = f\nrule x = f", rulebook.RuleNameError, "cycle"),
        ("rule x = ego.v + ego.a", rulebook.UnitError, "cannot add"),
        ("rule x = sum(o.d - o.v for o in O)", rulebook.UnitError, "[m] and [m/s]"),
        ("rule x = if ego.v then 1 else 0", rulebook.RuleTypeError, "needs a condition"),
        ("rule x = if ego.v > 0 then 1 else true", rulebook.RuleTypeError, "different types"),
        ("rule x = sum(o.vehicle for o in O)", rulebook.RuleTypeError, "needs a number"),
        ("rule x = ego.v > 0", rulebook.RuleTypeError, "needs a number"),
        ("rule x = not ego.v", rulebook.RuleTypeError, "needs a condition"),
        ('rule x = count(O) * (if any(o.kind == "pedestrain" for o in O) then 1 else 0)', rulebook.RuleTypeError,
         "did you mean `pedestrian`"),
        ("rule x = O", rulebook.RuleTypeError, "is a set"),
        ("rule x = ego.v ^ ego.a", rulebook.UnitError, "dimensionless"),
        ("rule x = 0\nrule y = 0\nrulebook { x > y > x }", rulebook.PriorityError, "cycle"),
        ("rule x = 0\nrulebook { x > z }", rulebook.PriorityError, "not a rule"),
        ("controller c = ego.v", rulebook.UnitError, "acceleration"),
        ("param sum = 1", rulebook.RuleNameError, "reserved"),
    ],
)
def test_static_errors(body, kind, fragment):
    """Each mistake is caught before any backend runs, with a position and a helpful message."""
    message = _error(body, kind)
    assert fragment in message
    assert message.startswith("t.rb:")


def test_units_scale_to_si():
    book = rulebook.loads("param v_lim = 36 km/h\nworld { ego { v: float m/s } }\nrule x = max(0, ego.v - v_lim)")
    assert book.params["v_lim"] == pytest.approx(10.0)


def test_parameter_overrides():
    """Unknown names and constraint-breaking values are errors; good overrides take effect."""
    src = SCHEMA + "rule x = max(0, ego.v * tau)"
    with pytest.raises(rulebook.ParamError, match="did you mean `a_brake`"):
        rulebook.loads(src, params={"a_brak": 1.0})
    with pytest.raises(rulebook.ParamError, match="constraint of `a_brake`"):
        rulebook.loads(src, params={"a_brake": -1.0})
    with pytest.raises(rulebook.ParamError, match="must be a number"):
        rulebook.loads(src, params={"a_brake": "fast"})
    assert rulebook.loads(src, params={"tau": 2.0}).params["tau"] == 2.0


def test_paper_contract():
    book = rulebook.load("rules/paper.rb", params={"a_brake": 3.5})
    assert book.rule_names == ("collision", "clearance", "unnecessary_brake", "progress")
    assert set(book.params) >= {"a_brake", "a_min", "a_max", "tau", "eps", "r", "v_lim", "dt"}
    assert book.params["a_brake"] == 3.5
    with pytest.raises(rulebook.ParamError):
        rulebook.load("rules/paper.rb", params={"a_brakes": 3.5})

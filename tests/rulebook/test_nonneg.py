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
    assert "< 0 with" in message


def test_constraints_are_assumed():
    """k - d is negative for some worlds, but max(0, .) and a constraint-bounded param are fine."""
    rulebook.loads(HEAD + "rule ok = sum(max(0, k - o.d) for o in O) + k")


# The issue's reproductions: each was accepted ("every rule proved >= 0") and each is negative somewhere.
REFUTED = [
    ("rule r = sum(1 [m] / o.d for o in objects)", "obj[0].d = -"),  # -0.5 at d = -2 m
    ("rule r = 2 - count(objects)", "with 3 objects"),  # a search over 2 objects is not a proof
    ("rule r = 1 [m/s] / ego.v", "ego.v = -"),
    ("rule r = if count(O) >= 3 then -1 else 0", "with 3 objects"),
    ("rule r = if ego.v == 0 [m/s] then -1 [m/s] / ego.v else 0", "score -inf < 0"),  # divides by zero
    ("rule r = max(abs(o.d) for o in O)", "score -inf < 0 with 0 objects"),  # empty max is -inf
]


@pytest.mark.parametrize("rule, witness", REFUTED)
def test_the_issue_rules_are_refused_with_their_witness(rule, witness):
    with pytest.raises(rulebook.NonNegativityError) as info:
        rulebook.loads(HEAD + rule, name="neg.rb")
    message = str(info.value)
    assert message.startswith("neg.rb:4:1: rule `r` can be negative: score ")
    assert witness in message


@pytest.mark.parametrize("rule, witness", REFUTED)
def test_the_witness_replays_negative(rule, witness):
    """The counterexample is data: replayed by the reference interpreter, it scores < 0."""
    from rulebook.nonneg import _replay, _search

    program = rulebook.loads(HEAD + rule, verify=False).program
    found, cex, score = _search(program, program.rules[0])
    assert found == "sat" and score < 0 and _replay(program, program.rules[0], cex) == score


@pytest.mark.parametrize("rule", [
    "rule r = clip(ego.v, 0, inf)", "rule r = 2 ^ 3 ^ 2", "rule r = min(abs(o.d) for o in O)",
    "rule r = sum(sum(abs(p.d - o.d) for p in O) for o in O)", "rule r = if count(O) >= 3 then 1 else 0",
    "rule r = max(0, max(o.d for o in O if o.d > k))", "rule r = count(objects) * k",
])
def test_rules_that_are_nonnegative_for_every_number_of_objects_are_proved(rule):
    (result,) = prove_nonnegative(rulebook.loads(HEAD + rule, verify=False).program)
    assert result.status == "proved", result


def test_unknown_is_an_error_unless_the_rule_is_declared_unproved(capsys, tmp_path):
    """(v*v)^0.3 >= 0 holds, but the encoding does not prove it: an error, unless `unproved` says so."""
    from rulebook.cli import main

    with pytest.raises(rulebook.NonNegativityError, match="not proved >= 0.*declare `rule r unproved"):
        rulebook.loads(HEAD + "rule r = (ego.v * ego.v / 1 [m^2/s^2]) ^ 0.3", name="u.rb")
    book = rulebook.loads(HEAD + "rule r unproved = (ego.v * ego.v / 1 [m^2/s^2]) ^ 0.3")
    assert book.program.rules[0].unproved
    path = tmp_path / "u.rb"
    path.write_text(HEAD + "rule r unproved = (ego.v * ego.v / 1 [m^2/s^2]) ^ 0.3\nrule s = k\n")
    assert main(["lint", str(path)]) == 0
    out = capsys.readouterr().out
    assert "NOT proved (declared unproved): r" in out and "every rule proved" not in out
    assert main(["show", str(path)]) == 0
    assert "unproved: accepted without a proof" in capsys.readouterr().out
    path.write_text(HEAD + "rule r = (ego.v * ego.v / 1 [m^2/s^2]) ^ 0.3\n")
    assert main(["lint", str(path)]) == 2
    path.write_text(HEAD + "rule r unproved = ego.v / 1 [m/s]\n")  # refuted: `unproved` does not excuse
    assert main(["lint", str(path)]) == 2
    assert "can be negative" in capsys.readouterr().err


# More false statements the proof must refuse (grow this corpus with every feature).
MORE_REFUTED = [
    ("rule r = min(o.d for o in O) / 1 [m]", "< 0 with 1 object"),
    ("rule r = if any(o.d < 0 [m] for o in O) then -1 else 0", "< 0 with 1 object"),
    ("rule r = if all(o.d > 0 [m] for o in O) then 0 else -1", "< 0 with 1 object"),
    ("rule r = k - 1 [m]", "k = "),  # the constraint k > 0 allows k < 1 m
    ("rule r = sum(sum(p.d for p in O) for o in O) / 1 [m]", "< 0 with 1 object"),
    ("rule r = count(O) - 2 * count(o.d > 0 [m] for o in O)", "< 0 with"),
    ("rule r = inf - inf", "score NaN"),
    ("rule r = max(0, ego.v / 1 [m/s]) - min(abs(o.d) for o in O) / 1 [m]", "< 0 with"),
]


@pytest.mark.parametrize("rule, witness", MORE_REFUTED)
def test_more_false_rules_are_refused(rule, witness):
    with pytest.raises(rulebook.NonNegativityError) as info:
        rulebook.loads(HEAD + rule, name="neg.rb")
    assert witness in str(info.value)


# Audit 2026-12-15 finding 7: IEEE values the reals do not have, hidden in a window the probe misses.
# The empty min is +inf (inf - inf is NaN, NaN != 0), a fractional power of a negative base is NaN,
# 0/0 is NaN, 1/inf is 0: each was "proved >= 0" because the reals read them as numbers.
AUDIT = "docs/audit/2026-12-15/"
WINDOW = "ego.v > 3.14159 [m/s] and ego.v < 3.1416 [m/s]"
IEEE_REFUTED = [
    f"rule r = if {WINDOW} and min(o.d for o in O) - min(o.d for o in O) != 0 [m] then -1 else 0",
    f"rule r = if {WINDOW} and not ((ego.v - 3.1416 [m/s]) ^ 0.5 >= 0) then -1 else 0",
    f"rule r = if {WINDOW} and 0 * min(o.d for o in O) == 0 [m] then 0 else -1",
    "rule r = if ego.v >= 3.14159 [m/s] and ego.v <= 3.14159 [m/s] and "
    "not (0 [m] / (ego.v * 1 [s] - 3.14159 [m]) >= 0) then -1 else 0",
    f"rule r = if {WINDOW} and 1 [m] / min(o.d for o in O) == 0 then -1 else 0",
    # 0/0 of a world field in a per-object def (the shipped paper.rb had this at o.v = o.a = 0)
    "rule r = sum(max(0, 1 - o.d * o.d / (o.d * o.d)) for o in O)",
]


@pytest.mark.parametrize("path", ["n/window_nan.rb", "n/window_half.rb", "n/empty_min_diff.rb",
                                  "n/zero_times_inf.rb", "n/max_empty_inf.rb", "n/half_pow.rb"])
def test_the_audit_window_rules_are_refused(path):
    with pytest.raises(rulebook.NonNegativityError, match="can be negative"):
        rulebook.load(AUDIT + path)


@pytest.mark.parametrize("rule", IEEE_REFUTED)
def test_nan_and_quotients_by_infinity_are_not_proved(rule):
    results = prove_nonnegative(rulebook.loads(HEAD + rule, verify=False).program)
    assert results[0].status != "proved", results


IEEE_PROVED = [
    "rule r = max(0, 10 [m] - min(o.d for o in O))",  # empty: 10 - inf = -inf, max(0, -inf) = 0
    "rule r = if min(o.d for o in O) > 5 [m] then 0 else 1",  # inf > 5
    "rule r = sum(if o.d == 0 [m] then 0 else 1 [m] / o.d ^ 2 for o in O)",  # guarded 0 divisor
]


@pytest.mark.parametrize("rule", IEEE_PROVED)
def test_ieee_infinities_that_cannot_produce_nan_are_still_proved(rule):
    rulebook.loads(HEAD + rule)


def test_rounding_is_not_proved_away_lint_says_so_and_the_scorer_names_the_state(capsys):
    """Audit 2026-12-15 #8 (n/rounding.rb): (v + 1) - v - 1 is 0 in the reals and -1 at v = 1e16. Lint's
    `ok` says what its proof covers; the scorer's per-state check names the rule and the state."""
    import numpy as np

    from rulebook.cli import main

    assert main(["lint", AUDIT + "n/rounding.rb"]) == 0
    out = capsys.readouterr().out
    assert "proved >= 0 in real arithmetic; rounding and overflow not modelled" in out
    book = rulebook.load(AUDIT + "n/rounding.rb")
    world = {"ego.v": np.array([1.0, 1e16]), "ego.w": np.zeros(2), "obj.d": np.zeros((2, 0)),
             "obj.valid": np.zeros((2, 0), bool)}
    with pytest.raises(rulebook.EvaluationError, match=r"rule `r`.*state 1|state 1.*rule `r`"):
        book.score(world)


TEMPORAL_NEGATIVE = [
    # (rule, the states its value at a state reads: back, ahead)
    ("rule r = (max(0 [m/s], ego.v) - prev(max(0 [m/s], ego.v))) / 1 [m/s]", 1),
    ("rule r = if once[0 [s], 0.2 [s]](ego.v > 5 [m/s]) then sum(o.d for o in O) / 1 [m] else 0", 2),
    ("rule r = prev(prev(ego.v)) / 1 [m/s] - 2", 2),
]


@pytest.mark.parametrize("rule, back", TEMPORAL_NEGATIVE)
def test_a_temporal_counterexample_names_the_earlier_states_and_replays_from_the_message(rule, back):
    """Audit finding 4 (docs/audit/2026-12-22): lint printed only x_t's values for a rule that reads earlier
    states. The message now names the state (time.pos) and gives every state the value reads, field by
    field; replayed from the message's text alone, as a realization of its own, the rule scores the
    reported negative value at that state."""
    import re

    import numpy as np

    with pytest.raises(rulebook.NonNegativityError) as info:
        rulebook.loads(HEAD + rule, name="neg.rb")
    message = str(info.value).splitlines()[0]
    head = re.search(r"score (\S+) < 0 at state (\d+) \(time\.pos = \2\)", message)
    assert head, message
    score, at = float(head.group(1)), int(head.group(2))
    rows = re.findall(r"state (\d+): ([^;]+)", message.split("the states the rule reads there: ")[1])
    states = [int(k) for k, _ in rows]
    assert states == list(range(max(0, at - back), at + 1))  # exactly the reach back, nothing ahead
    values = [dict(kv.split(" = ") for kv in fields.split(", ")) for _, fields in rows]
    n = len({k.split("].")[0] for k in values[0] if k.startswith("obj[")})
    world = {"time.t": np.array([float(v["time.t"]) for v in values]),
             "ego.v": np.array([float(v["ego.v"]) for v in values]),
             "obj.d": np.array([[float(v[f"obj[{j}].d"]) for j in range(n)] for v in values]).reshape(len(values), n),
             "obj.valid": np.ones((len(values), n), dtype=bool),
             "obj.id": np.broadcast_to(np.arange(n), (len(values), n))}
    from rulebook.backends.reference import Interpreter, states_from_world
    from rulebook.temporal.language import world_timeline

    book = rulebook.loads(HEAD + rule, verify=False)  # the reference interpreter, no >= 0 check on its values
    states = states_from_world(world, book.program)
    replayed = Interpreter(book.program, book.params).trace_values(
        [book.program.rules[0].body], states, world_timeline(world, len(states)))
    assert float(replayed[-1][0]) == pytest.approx(score, rel=1e-5) and score < 0

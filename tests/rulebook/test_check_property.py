"""Property: whatever `rulebook check` proves holds on 10,000 random states (the reference interpreter).

hypothesis builds a random controller and a random lemma about x_t over the paper's world (comparisons
of speeds, accelerations and gaps, with aggregates, definitions, quotients and square roots inside);
each lemma the checker proves (exact model, symbolic parameters, any number of objects) is evaluated
by the reference interpreter on 10,000 random states, 0-5 objects each, with ego.a = the controller's
command, at the file's parameter values: no state may violate it. Few examples in CI; each covers many
states at once.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from rulebook.api import Rulebook, compile_file
from rulebook.backends.reference import Interpreter, states_from_world
from rulebook.check.run import check_file
from tests.profiles import examples

ROOT = Path(__file__).resolve().parents[2]
STATES = 10_000
OUTCOMES: list[str] = []  # the statuses the property met (the test below asserts some proofs among them)

SPEEDS = ("ego.v", "v_lim", "v_max", "2 * ego.v", "ego.v + a_brake * dt",
          "sqrt(2 * a_brake * max(0 [m], min(o.d for o in O)))")
ACCELERATIONS = ("ego.a", "a_max", "-a_min", "-a_brake", "(v_lim - ego.v) / dt", "a_target")
LENGTHS = ("min(o.d for o in O)", "clearance", "ego.v^2 / (2 * a_brake)", "sum(o.d for o in O)")
CONSTANTS = {"speed": "m/s", "acceleration": "m/s^2", "length": "m"}


@st.composite
def comparisons(draw) -> str:
    kind, terms = draw(st.sampled_from((("speed", SPEEDS), ("acceleration", ACCELERATIONS), ("length", LENGTHS))))
    left = draw(st.sampled_from(terms))
    right = draw(st.one_of(st.sampled_from(terms),
                           st.integers(-10, 30).map(lambda k: f"{k} [{CONSTANTS[kind]}]")))
    op = draw(st.sampled_from(("<", "<=", ">", ">=", "==", "!=")))
    return f"{left} {op} {right}"


@st.composite
def controllers(draw) -> str:
    near = draw(st.integers(1, 60))
    brake = draw(st.sampled_from(("a_brake", "a_min", "1 [m/s^2]")))
    free = draw(st.sampled_from(("min(a_max, (v_lim - ego.v) / dt)", "a_max", "0 [m/s^2]",
                                 "min(a_max, (v_max - a_brake * dt - ego.v) / dt)")))
    return (f"controller rand = clip(if any(o.d < {near} [m] for o in O) then -{brake} "
            f"elif ego.v > v_lim then -a_min else {free}, -a_min, a_max)")


@st.composite
def lemma_files(draw) -> tuple[str, str]:
    ctrl = draw(controllers())
    assumptions = draw(st.lists(comparisons(), max_size=2))
    show = draw(comparisons())
    premise = " and ".join(f"({a})" for a in assumptions) or "true"
    lemma = "lemma random_lemma {\n  using rand\n" + "".join(f"  assume {a}\n" for a in assumptions) + \
        f"  show {show}\n}}\n"
    check_rule = f"rule broken = if ({premise}) and not ({show}) then 1 else 0\n"
    return f"{ctrl}\n{lemma}", f"{ctrl}\n{check_rule}"


def _random_world(rng: np.random.Generator, n: int, m: int) -> dict:
    count = rng.integers(0, m + 1, n)
    valid = np.arange(m)[None, :] < count[:, None]
    return {
        "ego.v": np.where(rng.random(n) < 0.2, rng.choice([0.0, 1.0, 15.0], n), rng.uniform(0, 30, n)),
        "ego.a": np.zeros(n),
        "obj.d": np.where(rng.random((n, m)) < 0.1, 0.0, rng.uniform(-5, 100, (n, m))),
        "obj.v": np.where(rng.random((n, m)) < 0.2, 0.0, rng.uniform(-5, 20, (n, m))),
        "obj.a_brake": np.where(rng.random((n, m)) < 0.05, 0.0, rng.uniform(0.5, 9, (n, m))),
        "obj.vehicle": rng.random((n, m)) < 0.5,
        "obj.in_path": rng.random((n, m)) < 0.7,
        "obj.valid": valid,
    }


# at least 12 in every profile: the test below needs this derandomized sample to meet both verdicts
@settings(max_examples=examples(0.12, minimum=12), deadline=None, database=None, derandomize=True,
          phases=[Phase.generate], suppress_health_check=list(HealthCheck))
@given(lemma_files())
def test_what_the_checker_proves_holds_on_random_states(files):
    """A proved lemma is violated by no state of 10,000 (reference interpreter, 0-5 objects)."""
    lemma_text, rule_text = files
    with tempfile.TemporaryDirectory(prefix="rulebook-prop-") as tmp:
        _check_one(Path(tmp), lemma_text, rule_text)


def _check_one(folder: Path, lemma_text: str, rule_text: str) -> None:
    (folder / "paper.rb").write_text((ROOT / "rules" / "paper.rb").read_text())  # includes are relative
    (folder / "lemma.rb").write_text(f'include "paper.rb"\n{lemma_text}')
    ranked = "rulebook with_broken { collision > clearance > unnecessary_brake, progress, broken }"  # every rule
    (folder / "broken.rb").write_text(f'include "paper.rb"\n{rule_text}\n{ranked}\n')
    row = check_file(str(folder / "lemma.rb"), "exact", timeout_s=2.0)[0]
    OUTCOMES.append(row["status"])
    if row["status"] != "proved":
        return
    book = Rulebook(compile_file(folder / "broken.rb"))
    world = _random_world(np.random.default_rng(0), STATES, 5)
    with np.errstate(all="ignore"):
        world["ego.a"] = book.control(world, "rand")
    finite = np.isfinite(world["ego.a"])  # a state where the command is not a number has no ego.a to score
    assert finite.all() or "ego.a" not in lemma_text, "a proved lemma reads a command that is not a number"
    world = {k: v[finite] for k, v in world.items()}
    program = book.program
    rule = next(r for r in program.rules if r.name == "broken")
    interp = Interpreter(program, book.params)
    broken = [interp.eval(rule.body, state) for state in states_from_world(world, program)]
    assert len(broken) > 0.9 * STATES and max(broken, default=0) == 0, f"proved, yet violated: {lemma_text}"


def test_the_property_met_proofs_and_refutations():
    """The random lemmas above are not all trivially refuted: some were proved (and then evaluated)."""
    if not OUTCOMES:
        test_what_the_checker_proves_holds_on_random_states()
    assert "proved" in OUTCOMES and "counterexample" in OUTCOMES, OUTCOMES

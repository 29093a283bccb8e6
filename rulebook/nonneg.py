"""The static proof that every rule's per-state score is >= 0 (a rule is a map to R>=0).

Runs on the IR (typecheck.py) when a file is linted or loaded; `require_nonnegative` turns the
verdicts into errors. The claim is: for every world with any number of objects and every parameter
valuation the constraints allow, the rule's score is >= 0, in real arithmetic, where a quotient by
zero may be any value, `inf` is some positive number, an empty `min` is some positive number and an
empty `max` some negative one (docs/language.md, "The non-negativity contract"), and where these
stand-ins differ from IEEE (a NaN from inf - inf, 0 * inf, 0/0 or a fractional power of a negative,
a quotient by an infinity) is a further goal: `RealEncoder.hazard` must be unreachable too.
Floating-point rounding and overflow are not modelled: the scorers check every state's value (api.py).

1. *Proof for any number of objects*: each aggregate is encoded through one generic *witness*
   member (a fresh symbolic object): `min`/`max` equal their witness's body when the set is not
   empty; `sum` is >= 0 when its body is proved >= 0 for a generic member (a sub-query); `count` is
   a natural number, >= 1 exactly when a witness satisfies it; `all` false / `any` true have a
   witness. Whatever holds for every value of these symbols holds for every world: unsat is a proof.
0. *Probe*: a fixed, seeded grid of small worlds through the reference interpreter (a NaN, which
   real arithmetic cannot see, or a plain negative value is refuted at once).
2. *Counterexample search*: the exact encoding over 0, 1, ... SEARCH_MAX_OBJECTS symbolic objects,
   first with every divisor non-zero, then without; each model is replayed through the reference
   interpreter and only a negative replay is a counterexample.
A rule neither proved nor refuted is `unknown`: an error unless the rule is declared `unproved`.

The encoders, the parameter symbols and the solver call are backends/z3_real.py's (shared with
check/engine.py); this module holds the three steps, the verdicts and their cache.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import z3

from rulebook import ir
from rulebook.backends.reference import Interpreter, State
from rulebook.backends.z3_backend import value_of
from rulebook.backends.z3_real import MAX_PROOF_WORK, AbstractEncoder, OverBudget, RealEncoder, param_symbols, solve
from rulebook.errors import BackendError, NonNegativityError, WorldError

SEARCH_TIMEOUT_MS = 2000  # each counterexample query (at most 2 per object count): lint stays bounded
SEARCH_MAX_OBJECTS = 3


@dataclass(frozen=True)
class NonnegResult:
    rule: str
    status: str  # "proved" | "counterexample" | "unknown"
    detail: str = ""


def _prove_any_objects(program: ir.Program, rule: ir.RuleIR) -> str:
    """"unsat" (proved for every world), "sat" (not proved) or "unknown" (z3 gave up)."""
    symbols, facts = param_symbols(program)
    enc = AbstractEncoder(program, symbols, 0, assumptions=tuple(facts))
    value = enc.encode(rule.body)
    hazard = enc.hazard(rule.body)
    return solve([*facts, *enc.side, *enc.world_constraints()], z3.Or(value < 0, hazard))[0]


def _search(program: ir.Program, rule: ir.RuleIR) -> tuple[str, dict | None, float]:
    """A replayed counterexample over 0..SEARCH_MAX_OBJECTS objects: ("sat", world, score), or the
    last verdict ("unsat" / "unknown" / "spurious") with None."""
    last = "unsat"
    for n in range(SEARCH_MAX_OBJECTS + 1):
        symbols, facts = param_symbols(program)
        enc = RealEncoder(program, symbols, n)
        value = enc.encode(rule.body)
        hazard = enc.hazard(rule.body)  # a NaN or 1/inf the reals do not see: replayed like the rest
        base = [*facts, *enc.side, *enc.world_constraints()]
        # exact models first (no quotient by zero), then models that divide by zero
        for extra in ([b != 0 for b in enc.divisors], []) if enc.divisors else ([],):
            verdict, model = solve([*base, *extra], z3.Or(value < 0, hazard), SEARCH_TIMEOUT_MS)
            if verdict == "unknown":
                last = "unknown"
            if verdict != "sat":
                continue
            cex = {"params": {name: float(value_of(model, s)) for name, s in symbols.items()},
                   "ego": {f.name: value_of(model, enc.ego[f.name]) for f in program.ego},
                   "objects": [{k: value_of(model, v) for k, v in obj.items()} for obj in enc.objects]}
            try:
                score = _replay(program, rule, cex)
            except WorldError:  # a window the one-state replay cannot sample (it has no time.t): no refutation
                last = "unknown" if last == "unknown" else "spurious"
                continue
            if score < 0 or math.isnan(score):
                return "sat", cex, score
            if last != "unknown":
                last = "spurious"
    return last, None, 0.0


def _replay(program: ir.Program, rule: ir.RuleIR, cex: dict) -> float:
    interp = Interpreter(program, cex["params"])
    return float(interp.eval(rule.body, State(cex["ego"], cex["objects"])))


def _describe(cex: dict, score: float) -> str:
    def shown_value(v) -> str:
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    parts = [f"{k} = {v:.6g}" for k, v in cex["params"].items()]
    members = [obj for obj in cex["objects"] if obj.get("valid")]
    world = f"{len(members)} object{'s' if len(members) != 1 else ''}"
    shown = "score NaN (not >= 0: a 0/0 or inf - inf)" if math.isnan(score) else f"score {score:.6g} < 0"
    states = cex.get("states")
    if states is not None:  # a temporal rule: its value at one state of a realization reads other states
        rows = "; ".join(f"state {k}: " + ", ".join(f"{name} = {shown_value(v)}" for name, v in fields.items())
                         for k, fields in states["rows"])
        ids = " (obj.id = its slot throughout)" if members else ""
        at = f", at {', '.join(parts)}" if parts else ""
        return (f"{shown} at state {states['at']} (time.pos = {states['at']}) of a realization sampled every "
                f"{PROBE_DT:g} s with {world}{ids}{at}; the states the rule reads there: {rows}")
    parts += [f"ego.{k} = {shown_value(v)}" for k, v in cex["ego"].items()]
    for j, obj in enumerate(members):
        parts += [f"obj[{j}].{k} = {shown_value(v)}" for k, v in obj.items() if k != "valid"]
    return f"{shown} with {world} at " + ", ".join(parts) if parts else f"{shown} with {world}"


PROBE_STATES = 32  # per object count, 0..SEARCH_MAX_OBJECTS
_PALETTE = (0.0, 1.0, -1.0, 2.5, -0.5, 10.0)


def _probe(program: ir.Program, rule: ir.RuleIR) -> tuple[dict, float] | None:
    """A world, from a fixed seeded grid of small ones, where the rule scores < 0 or NaN.

    Real arithmetic cannot see IEEE's NaN (`inf - inf`, `0 * inf`, an empty `min` minus itself): a
    rule proved over the reals can still be NaN somewhere, and these few worlds find the usual cases.
    Evaluated by the numpy backend (linear in a program's shared subtrees; the reference interpreter
    re-evaluates an inlined function at every call); only a refutation comes from here, never a proof."""
    import numpy as np

    from rulebook.backends import numpy_backend

    rng = np.random.default_rng(0)
    params = {p.name: p.default for p in program.params}
    ev = numpy_backend.compile_program(program, params)
    root = ev.rules[[r.name for r in program.rules].index(rule.name)]

    def column(ty, shape):
        if isinstance(ty, ir.BoolT):
            return rng.integers(2, size=shape).astype(bool)
        if isinstance(ty, ir.EnumT):
            return rng.integers(len(ty.members), size=shape)
        return np.asarray(_PALETTE)[rng.integers(len(_PALETTE), size=shape)]

    for n in range(SEARCH_MAX_OBJECTS + 1):
        world = {f"ego.{f.name}": column(f.ty, (PROBE_STATES,)) for f in program.ego}
        world.update({f"obj.{f.name}": column(f.ty, (PROBE_STATES, n)) for f in program.objects})
        world["obj.valid"] = np.ones((PROBE_STATES, n), dtype=bool)
        if ev.temporal:  # one realization sampled every 0.1 s, each slot one object throughout
            world["time.t"] = np.arange(PROBE_STATES) * 0.1
            world["obj.id"] = np.broadcast_to(np.arange(n), (PROBE_STATES, n))
        try:
            scores = numpy_backend.evaluate(ev, [root], world)[:, 0]
        except WorldError:  # a window this probe's step cannot sample: no refutation from here
            return None
        bad = np.flatnonzero(~(scores >= 0))
        if len(bad):
            i = int(bad[0])
            ego = {f.name: world[f"ego.{f.name}"][i].item() for f in program.ego}
            objects = [{**{f.name: world[f"obj.{f.name}"][i, j].item() for f in program.objects}, "valid": True}
                       for j in range(n)]
            cex = {"params": params, "ego": ego, "objects": objects}
            if ev.temporal:
                cex["states"] = _states_read(program, rule, params, world, i, n)
            return cex, float(scores[i])
    return None


PROBE_DT = 0.1  # the probe realization's step (s)


def _states_read(program: ir.Program, rule: ir.RuleIR, params: dict, world: dict, i: int, n: int) -> dict:
    """The probe realization's states a temporal rule's value at state `i` reads (from i - P to i + H,
    P and H its reach back and ahead in samples, the whole past when unbounded), each state's fields by
    name, so that the message can be replayed: {"at": i, "rows": [(k, {field: value}), ...]}."""
    import numpy as np

    from rulebook.temporal.rule_monitor import horizons
    from rulebook.temporal.timeline import Timeline

    ahead, back = horizons(rule.body, dict(program.defs), params,
                           Timeline(np.array([0, 2], dtype=np.int64), PROBE_DT))
    first = 0 if back is None else max(0, i - back)
    last = min(PROBE_STATES - 1, i + ahead)
    rows = []
    for k in range(first, last + 1):
        fields = {"time.t": round(k * PROBE_DT, 10)}
        fields.update({f"ego.{f.name}": world[f"ego.{f.name}"][k].item() for f in program.ego})
        for j in range(n):
            fields.update({f"obj[{j}].{f.name}": world[f"obj.{f.name}"][k, j].item() for f in program.objects})
        rows.append((k, fields))
    return {"at": i, "rows": rows}


def prove_rule(program: ir.Program, rule: ir.RuleIR) -> NonnegResult:
    probed = _probe(program, rule)
    if probed is not None:
        return NonnegResult(rule.name, "counterexample", _describe(*probed))
    try:
        verdict = _prove_any_objects(program, rule)
        if verdict == "unsat":
            return NonnegResult(rule.name, "proved")
        found, cex, score = _search(program, rule)
    except BackendError as e:  # an encoding this proof cannot make: not proved, said by name
        return NonnegResult(rule.name, "unknown", f"the z3 encoding failed: {e.message}")
    except OverBudget:
        return NonnegResult(rule.name, "unknown", f"not proved within the budget of {MAX_PROOF_WORK} encoded "
                            "nodes (nested aggregates over per-object defs grow at each level)")
    if found == "sat":
        assert cex is not None  # _search pairs "sat" with the replayed world
        return NonnegResult(rule.name, "counterexample", _describe(cex, score))
    why = "z3 gave up" if "unknown" in (verdict, found) else "no proof"
    return NonnegResult(rule.name, "unknown",
                        f"{why} for every number of objects, and no counterexample with up to "
                        f"{SEARCH_MAX_OBJECTS} objects")


def proof_key(program: ir.Program) -> tuple:
    """What the proof reads of a program, by content: its rules, definitions, parameters (defaults and
    constraints) and world. Equal keys, equal verdicts; the controllers, lemmas and priorities play no part
    (so a file's lemma variants share one proof)."""
    return program.rules, program.defs, program.params, program.ego, program.objects


class ProofCache:
    """The verdicts of the programs proved so far, by `proof_key` (content, never id()): equal programs built
    apart share an entry, different ones never do (a dict: equal hashes are told apart by equality). Bounded:
    past `size` programs the least recently used goes. `PROOFS` is the one `load` and `lint` share."""

    def __init__(self, size: int = 64):
        self.size = size
        self._verdicts: OrderedDict[tuple, tuple[NonnegResult, ...]] = OrderedDict()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._verdicts)

    def clear(self) -> None:
        self._verdicts.clear()

    def verdicts(self, program: ir.Program) -> tuple[NonnegResult, ...]:
        key = proof_key(program)
        found = self._verdicts.get(key)
        if found is not None:
            self.hits += 1
            self._verdicts.move_to_end(key)
            return found
        self.misses += 1
        found = tuple(prove_rule(program, rule) for rule in program.rules)
        self._verdicts[key] = found
        if len(self._verdicts) > self.size:
            self._verdicts.popitem(last=False)
        return found


PROOFS = ProofCache()


def prove_nonnegative(program: ir.Program, cache: ProofCache | None = None) -> tuple[NonnegResult, ...]:
    """One result per rule; cached per program content (in `cache`, by default the shared PROOFS)."""
    return (PROOFS if cache is None else cache).verdicts(program)


def require_nonnegative(program: ir.Program) -> tuple[NonnegResult, ...]:
    """Raise NonNegativityError at the first rule that is refuted, or unknown and not declared
    `unproved`. Returns every result (an accepted unknown stays "unknown")."""
    results = prove_nonnegative(program)
    for res in results:
        rule = next(r for r in program.rules if r.name == res.rule)
        if res.status == "counterexample":
            raise NonNegativityError(f"rule `{res.rule}` can be negative: {res.detail}", rule.span)
        if res.status == "unknown" and not rule.unproved:
            raise NonNegativityError(
                f"rule `{res.rule}` is not proved >= 0 ({res.detail}); declare `rule {res.rule} unproved = ...` "
                "to accept it without a proof (the scorers still check every state)", rule.span)
    return results

"""The static proof that every rule's per-state score is >= 0 (a rule is a map to R>=0).

For every world and every parameter value the constraints allow. Two tactics, in order:
1. *Any number of objects* (sound): aggregates and definitions inside the rule are replaced by fresh
   unconstrained symbols (an over-approximation), except that a top-level `sum`/`min` over a set is
   split into its body for one generic member: if every term is >= 0, so is the sum.
2. *Counterexample search*: the full encoding over two symbolic objects. A model is replayed through
   the reference interpreter; if the replay is negative too, the rule is rejected with that world.
   If tactic 1 failed and this finds nothing, the rule is accepted as proved for up to two objects.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import z3

from rulebook import ir
from rulebook.backends.reference import Interpreter, State
from rulebook.backends.z3_backend import Z3Encoder, value_of
from rulebook.errors import NonNegativityError

TIMEOUT_MS = 5000
SEARCH_OBJECTS = 2


@dataclass(frozen=True)
class NonnegResult:
    rule: str
    status: str  # "proved" | "proved-bounded" | "counterexample" | "unknown"
    detail: str = ""


class _AbstractEncoder(Z3Encoder):
    """Aggregates and definitions become fresh symbols: whatever holds for all their values holds."""

    def encode(self, node, env=None):
        if isinstance(node, ir.Aggregate):
            if isinstance(node.ty, ir.BoolT):
                self._fresh += 1
                return z3.Bool(f"agg!{self._fresh}")
            v = self.fresh("agg")
            if node.op == "count":
                self.side.append(v >= 0)
            return v
        if isinstance(node, ir.DefRef):
            if node.name not in self._defs:
                ty = node.ty
                self._defs[node.name] = z3.Bool(f"def!{node.name}") if isinstance(ty, ir.BoolT) else z3.Real(
                    f"def!{node.name}")
            return self._defs[node.name]
        return super().encode(node, env)


def _param_symbols(program: ir.Program, enc_cls=Z3Encoder) -> tuple[dict, list]:
    symbols = {p.name: z3.Real(f"param.{p.name}") for p in program.params}
    enc = enc_cls(program, symbols, 0)
    constraints = [enc.encode(p.constraint) for p in program.params if p.constraint is not None]
    return symbols, constraints + enc.side


def _check(solver_facts: list, goal_negated) -> tuple[str, z3.ModelRef | None]:
    s = z3.Solver()
    s.set("timeout", TIMEOUT_MS)
    s.add(*solver_facts)
    s.add(goal_negated)
    r = s.check()
    if r == z3.unsat:
        return "unsat", None
    if r == z3.sat:
        return "sat", s.model()
    return "unknown", None


def _obligations(body: ir.Node) -> list[tuple[ir.Node, tuple[ir.Node, ...], int]]:
    """(term, membership conditions, objects bound) whose non-negativity implies the rule's."""
    if isinstance(body, ir.Aggregate) and body.op in ("sum", "min") and isinstance(body.ty, ir.FloatT):
        return [(t, (*body.conds, *conds), k + 1) for t, conds, k in _obligations(body.body)]
    return [(body, (), 0)]


def _prove_any_objects(program: ir.Program, rule: ir.RuleIR) -> str:
    symbols, facts = _param_symbols(program)
    for term, conds, k in _obligations(rule.body):
        enc = _AbstractEncoder(program, symbols, k)
        env = {f"o{i + 1}": i for i in range(k)}
        value = enc.encode(term, env)
        member = [enc.objects[i]["valid"] for i in range(k)] + [enc.encode(c, env) for c in conds]
        verdict, _ = _check([*facts, *enc.side, *enc.world_constraints(), *member], value < 0)
        if verdict != "unsat":
            return verdict
    return "unsat"


def _search(program: ir.Program, rule: ir.RuleIR) -> tuple[str, dict | None]:
    symbols, facts = _param_symbols(program)
    enc = Z3Encoder(program, symbols, SEARCH_OBJECTS)
    value = enc.encode(rule.body)
    verdict, model = _check([*facts, *enc.side, *enc.world_constraints()], value < 0)
    if verdict != "sat":
        return verdict, None
    params = {n: float(value_of(model, s)) for n, s in symbols.items()}
    ego = {f.name: value_of(model, enc.ego[f.name]) for f in program.ego}
    objects = [{k: value_of(model, v) for k, v in obj.items()} for obj in enc.objects]
    return "sat", {"params": params, "ego": ego, "objects": objects}


def _replay(program: ir.Program, rule: ir.RuleIR, cex: dict) -> float:
    interp = Interpreter(program, cex["params"])
    return float(interp.eval(rule.body, State(cex["ego"], cex["objects"])))


def _describe(cex: dict, score: float) -> str:
    parts = [f"{k} = {v:.6g}" for k, v in cex["params"].items()]
    parts += [f"ego.{k} = {v:.6g}" if isinstance(v, float) else f"ego.{k} = {v}" for k, v in cex["ego"].items()]
    for j, obj in enumerate(cex["objects"]):
        if obj.get("valid"):
            parts += [f"obj[{j}].{k} = {v:.6g}" if isinstance(v, float) else f"obj[{j}].{k} = {v}"
                      for k, v in obj.items() if k != "valid"]
    return f"score {score:.6g} < 0 at " + ", ".join(parts)


@functools.lru_cache(maxsize=64)
def _prove_cached(key: tuple, program_ref: tuple) -> tuple[NonnegResult, ...]:
    program = program_ref[0]
    results = []
    for rule in program.rules:
        if _prove_any_objects(program, rule) == "unsat":
            results.append(NonnegResult(rule.name, "proved"))
            continue
        verdict, cex = _search(program, rule)
        if verdict == "unsat":
            results.append(NonnegResult(rule.name, "proved-bounded",
                                        f"proved for up to {SEARCH_OBJECTS} objects only"))
        elif verdict == "sat":
            score = _replay(program, rule, cex)
            if score < 0:
                results.append(NonnegResult(rule.name, "counterexample", _describe(cex, score)))
            else:
                results.append(NonnegResult(rule.name, "unknown", "z3 found a model the replay does not confirm"))
        else:
            results.append(NonnegResult(rule.name, "unknown", f"z3 gave up after {TIMEOUT_MS} ms"))
    return tuple(results)


class _Ref(tuple):
    """Carries the program through lru_cache without making it part of the key."""

    def __hash__(self):
        return 0

    def __eq__(self, other):
        return True


def prove_nonnegative(program: ir.Program) -> tuple[NonnegResult, ...]:
    """One result per rule; cached per program content."""
    key = (program.rules, program.defs, program.params)
    return _prove_cached(key, _Ref((program,)))


def require_nonnegative(program: ir.Program) -> tuple[NonnegResult, ...]:
    """Raise NonNegativityError (at the rule) for the first rule with a confirmed negative score."""
    results = prove_nonnegative(program)
    for res in results:
        if res.status == "counterexample":
            rule = next(r for r in program.rules if r.name == res.rule)
            raise NonNegativityError(f"rule `{res.rule}` can be negative: {res.detail}", rule.span)
    return results

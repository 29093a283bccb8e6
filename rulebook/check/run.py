"""`rulebook check FILE`: every lemma of a file under one model -> one report row each."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from rulebook import ir, strict_json
from rulebook.api import compile_file, resolve_params
from rulebook.atomic import write_text_atomic
from rulebook.check.engine import SEARCH_OBJECTS, check_cites, check_schema, prove
from rulebook.check.models import model as step_model
from rulebook.check.program import step_program
from rulebook.check.replay import TOLERANCE, replay
from rulebook.errors import RulebookError

# only `proved` is a proof; only a replayed model a refutation; `vacuous`: no state meets the premises
STATUSES = ("proved", "counterexample", "unknown", "vacuous")

# What every verdict's arithmetic is (each row's "arithmetic"): z3 decides over the real numbers, with
# IEEE's inf and NaN modelled where the language produces them (a NaN or an infinity reachable in a
# statement is a counterexample); float64 rounding and overflow are not: `(v + 1) - v == 1` is proved
# although it fails at v = 1e16 (docs/check.md, "What a verdict covers").
ARITHMETIC = "real numbers with IEEE inf and NaN; float64 rounding and overflow are not modelled"


def check_file(path: str, model_name: str = "exact", timeout_s: float = 10.0,
               params: Mapping[str, float] | None = None, falsify_n: int = 0,
               save_dir: str | None = None, include_paths: Sequence[str | Path] = ()) -> list[dict]:
    """Every lemma of the file under one model -> one report row each.

    Parameters are symbolic except those `params` fixes (--param). A z3 model is a counterexample only
    when its replay through the compiled controller and scorer violates the statement; a model of the
    abstraction that does not replay is searched again in concrete worlds of 1..4 objects, and the row
    is `unknown` if none replays either. Includes resolve as in `compile_file` (`include_paths`)."""
    program = compile_file(path, include_paths)
    if not program.lemmas:
        raise RulebookError(f"{path} states no lemma (write `lemma NAME {{ ... show EXPR }}`)")
    check_schema(program)
    fixed = dict(params or {})
    for name, value in fixed.items():  # the checker's parameters are finite reals (docs/check.md)
        if not math.isfinite(value):
            raise RulebookError(f"--param {name}={value:g}: `rulebook check` models parameters as finite reals "
                                "(z3's reals have no inf or nan); give a finite value")
    values = resolve_params(program, fixed)  # checks the fixed values; defaults for what a model leaves out
    if falsify_n:
        try:
            import hypothesis  # noqa: F401  (--falsify draws its trajectories with hypothesis)
        except ImportError:
            raise RulebookError("--falsify needs hypothesis: install the checker's extra, "
                                "`pip install 'rulebook-av[check]'`") from None
    step = step_model(model_name)
    sp = step_program(program)
    lemmas = {lemma.name: lemma for lemma in sp.lemmas}
    for lemma in sp.lemmas:
        check_cites(sp, lemma, lemmas)
    rows = []
    proved: set[str] = set()  # a lemma may cite only what is proved under this model
    for lemma in sp.lemmas:
        started = time.perf_counter()
        result = prove(sp, lemma, lemmas, step, timeout_s, params=fixed, usable=proved)
        row = {
            "lemma": lemma.name, "kind": lemma.kind, "model": model_name, "status": result.status,
            "expected": ir.expected_verdict(lemma, model_name), "time_s": 0.0,
            "assumptions": result.assumptions, "params": {"fixed": fixed, "symbolic": sorted(set(values) - set(fixed))},
            "objects": result.objects if result.status == "proved" else None,
            "counterexample": None, "replay": None, "trace": None,
            "case": result.case, "reason": result.reason, "queries": result.queries, "doc": lemma.doc,
            "arithmetic": ARITHMETIC,
        }
        if result.status == "counterexample":
            rep, result = _replayed(program, sp, lemma, lemmas, step, values, fixed, timeout_s, proved, result, row)
            if rep is None:
                row["status"] = "unknown"
        if row["status"] == "proved":
            proved.add(lemma.name)
        if falsify_n and row["status"] == "proved":
            from rulebook.api import Rulebook
            from rulebook.check.falsify import falsify

            f = falsify(Rulebook(program, values), sp, lemma, step, falsify_n, fixed=tuple(fixed))
            row["falsify"] = {"trajectories": f.trajectories, "steps": f.steps, "steps_checked": f.steps_checked,
                              "failure": f.failure}
        if row["status"] == "counterexample" and save_dir is not None:
            save_fixture(save_dir, path, lemma.name, model_name, row, values)
        row["time_s"] = round(time.perf_counter() - started, 3)
        rows.append(row)
    return rows


def _replayed(program, sp, lemma, lemmas, step, values, fixed, timeout_s, proved, result, row):
    """Replay z3's model; if it does not violate the statement, search concrete worlds of 1..4 objects.
    Returns (the confirming replay or None, the result it came from) and fills the row."""
    tried = []
    candidate, n_next = result, iter(SEARCH_OBJECTS)
    while True:
        if candidate is not None and candidate.status == "counterexample":
            cex = {k: v[1] for k, v in candidate.model.items() if "!" not in k}
            rep = replay(program, sp, candidate.lemma or lemma, cex, step, values, candidate.part)
            tried.append(f"{'abstract model' if candidate is result else candidate.objects}: {rep.note}")
            if rep.confirmed and candidate.part == "bmc" and not any(
                    v > TOLERANCE or v != v for v in (*rep.rules_before.values(), *rep.rules_after.values())):
                rep = None  # an invariant is refuted by a rule's violation, not by an undefined command alone
                tried.append("the trace violates no rule")
            if rep is not None and rep.confirmed:
                row.update(status="counterexample", case=candidate.case, counterexample=cex,
                           exact={k: v[0] for k, v in candidate.model.items() if "!" not in k},
                           replay={**rep.rules_before, **{f"next:{k}": v for k, v in rep.rules_after.items()},
                                   "ego.a": rep.command, "next:ego.a": rep.next_command,
                                   "confirmed": True, "note": rep.note})
                if candidate.part == "bmc":
                    row["trace"] = _trace(rep)
                return rep, candidate
        n = next(n_next, None)
        if n is None:
            break
        candidate = prove(sp, result.lemma or lemma, lemmas, step, timeout_s, params=fixed, usable=proved,
                          n_objects=n)
        candidate.objects = f"{n} objects"
    row["reason"] = ("z3 found a model of the abstraction, and no model replays as a violation: "
                     + "; ".join(tried)) if tried else row["reason"]
    row["case"] = None
    return None, result


def _trace(rep) -> list[dict]:
    """An invariant's refutation: x_0 and x_1 with every rule's violation (some rule's is > 0)."""
    return [{"t": 0, "ego.a": rep.command, "rules": rep.rules_before},
            {"t": 1, "ego.a": rep.next_command, "rules": rep.rules_after}]


def verdict_ok(row: dict) -> bool:
    if row["status"] not in ("proved", "counterexample") or row["status"] != row["expected"]:
        return False
    if row["status"] == "counterexample" and not (row["replay"] or {}).get("confirmed", False):
        return False
    return not (row.get("falsify") or {}).get("failure")


def save_fixture(folder: str, source: str, lemma: str, model_name: str, row: dict, params: Mapping) -> Path:
    """A counterexample as JSON: enough to replay it as a regression test."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{Path(source).stem}.{lemma}.{model_name}.json"
    data = {"file": source, "lemma": lemma, "model": model_name, "params": dict(params),
            "counterexample": row["counterexample"], "exact": row["exact"], "replay": row["replay"]}
    write_text_atomic(path, strict_json.dumps(data, indent=1, sort_keys=True))
    return path

"""`rulebook check FILE`: every lemma of a file under one model -> one report row each."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path

from rulebook import ir
from rulebook.api import compile_file, resolve_params
from rulebook.check.engine import prove
from rulebook.check.models import model as step_model
from rulebook.check.program import step_program
from rulebook.check.replay import replay
from rulebook.errors import RulebookError


def check_file(path: str, model_name: str = "exact", timeout_s: float = 10.0,
               params: Mapping[str, float] | None = None, falsify_n: int = 0,
               save_dir: str | None = None) -> list[dict]:
    program = compile_file(path)
    if not program.lemmas:
        raise RulebookError(f"{path} states no lemma (write `lemma NAME {{ ... show EXPR }}`)")
    values = resolve_params(program, params)
    step = step_model(model_name)
    sp = step_program(program)
    lemmas = {lemma.name: lemma for lemma in sp.lemmas}
    rows = []
    proved: set[str] = set()  # a lemma may cite only what is proved under this model
    for lemma in sp.lemmas:
        started = time.perf_counter()
        result = prove(sp, lemma, lemmas, step, timeout_s, params=values, usable=proved)
        if result.status == "proved":
            proved.add(lemma.name)
        row = {
            "lemma": lemma.name, "model": model_name, "status": result.status,
            "expected": ir.expected_verdict(lemma, model_name), "time_s": 0.0,
            "assumptions": result.assumptions, "counterexample": None, "replay": None,
            "case": result.case, "reason": result.reason, "queries": result.queries, "doc": lemma.doc,
        }
        if result.status == "counterexample":
            cex = {k: v[1] for k, v in result.model.items() if "!" not in k}
            row["counterexample"] = cex
            row["exact"] = {k: v[0] for k, v in result.model.items() if "!" not in k}
            part = result.case.split(":")[0] if lemma.kind == "invariant" else "step"
            rep = replay(program, sp, lemma, cex, step, values, part)
            row["replay"] = {**rep.rules_before, **{f"next:{k}": v for k, v in rep.rules_after.items()},
                             "ego.a": rep.command, "next:ego.a": rep.next_command,
                             "confirmed": rep.confirmed, "note": rep.note}
            if save_dir is not None:
                save_fixture(save_dir, path, lemma.name, model_name, row, values)
        if falsify_n and result.status == "proved":
            from rulebook.api import Rulebook
            from rulebook.check.falsify import falsify

            f = falsify(Rulebook(program, values), sp, lemma, step, falsify_n)
            row["falsify"] = {"trajectories": f.trajectories, "steps": f.steps, "steps_checked": f.steps_checked,
                              "failure": f.failure}
        row["time_s"] = round(time.perf_counter() - started, 3)
        rows.append(row)
    return rows


def verdict_ok(row: dict) -> bool:
    if row["status"] != row["expected"]:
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
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    tmp.replace(path)
    return path

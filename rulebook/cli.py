"""The `rulebook` command: lint, show and score rule files; simulation and learning commands are
registered by safeperc (imported lazily, so the language never depends on it).

Exit codes: 0 success, 1 a failed check, 2 usage or input errors. No traceback reaches the user.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rulebook.errors import RulebookError


def _parse_params(pairs: Sequence[str]) -> dict[str, float]:
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep:
            raise RulebookError(f"--param takes NAME=VALUE, got `{pair}`")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise RulebookError(f"--param {name}: `{value}` is not a number") from None
    return out


def cmd_lint(args: argparse.Namespace) -> int:
    from rulebook.api import Rulebook, compile_file
    from rulebook.nonneg import require_nonnegative

    failed = False
    for path in args.files:
        try:
            program = compile_file(path)
            Rulebook(program)  # defaults must satisfy the constraints
            results = require_nonnegative(program)
        except RulebookError as e:
            print(e, file=sys.stderr)
            failed = True
            continue
        notes = [f"  warning: rule `{r.rule}`: {r.detail}" for r in results if r.status != "proved"]
        print(f"{path}: ok ({len(program.rules)} rules, {len(program.controllers)} controllers, every rule "
              f"proved >= 0{' with warnings' if notes else ''})")
        for n in notes:
            print(n)
    return 2 if failed else 0


def cmd_show(args: argparse.Namespace) -> int:
    import sympy as sp
    from rich.console import Console
    from rich.table import Table

    from rulebook.api import load
    from rulebook.backends.sympy_backend import display, latex

    book = load(args.file, verify=False)
    program = book.program
    if args.latex:
        for name, body in program.defs:
            print(f"% def {name}\n{name} = {latex(program, body)}\n")
        for r in program.rules:
            print(f"% rule {r.name}" + (f": {r.doc}" if r.doc else "") + f" (over {r.over})")
            print(f"\\mathit{{rb}}_{{\\text{{{r.name}}}}}(x) = {latex(program, r.body)}\n")
        for c in program.controllers:
            print(f"% controller {c.name}\n\\mathrm{{{c.name}}}(x) = {latex(program, c.body)}\n")
        return 0
    console = Console()
    table = Table(title=f"parameters of {args.file}")
    for col in ("name", "value (SI)", "unit", "meaning"):
        table.add_column(col)
    for p in program.params:
        table.add_row(p.name, f"{book.params[p.name]:g}", p.unit_text, p.doc or "")
    console.print(table)
    for name, body in program.defs:
        console.print(f"[bold]def[/bold] {name} = {sp.sstr(display(program, body))}", soft_wrap=True)
    for r in program.rules:
        console.print(f"[bold]rule[/bold] {r.name} (over {r.over}) = {sp.sstr(display(program, r.body))}",
                      soft_wrap=True)
    for c in program.controllers:
        console.print(f"[bold]controller[/bold] {c.name} = {sp.sstr(display(program, c.body))}", soft_wrap=True)
    if program.priority.levels:
        console.print("[bold]priority[/bold] " + " > ".join(", ".join(g) for g in program.priority.levels))
    return 0


def load_world_npz(path: str) -> dict[str, np.ndarray]:
    """A world from an .npz whose array names are the world keys (`ego.v`, `obj.d`, ...)."""
    p = Path(path)
    if not p.is_file():
        raise RulebookError(f"world file {path} not found")
    try:
        with np.load(p, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError) as e:
        raise RulebookError(f"cannot read world file {path}: {e}") from None


def cmd_score(args: argparse.Namespace) -> int:
    from rulebook.api import load

    book = load(args.file, params=_parse_params(args.param))
    world = load_world_npz(args.world)
    totals = book.total(world, backend=args.backend)
    n = len(world["obj.valid"])
    if args.json:
        print(json.dumps({"file": args.file, "states": n, "totals": dict(zip(book.rule_names, totals.tolist()))}))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{args.file} on {args.world} ({n} states)")
    table.add_column("rule")
    table.add_column("over")
    table.add_column("violation", justify="right")
    for r, t in zip(book.rules, totals):
        table.add_row(r.name, r.over, f"{t:.6g}")
    Console().print(table)
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from rulebook.check.models import MODELS
    from rulebook.check.run import check_file, verdict_ok

    models = MODELS if args.model == "all" else (args.model,)
    if args.timeout <= 0:
        raise RulebookError("--timeout must be positive")
    rows = []
    for m in models:
        rows += check_file(args.file, m, args.timeout, _parse_params(args.param), args.falsify, args.save)
    ok = all(verdict_ok(r) for r in rows)
    if args.json:
        for r in rows:
            print(json.dumps(r, default=float))
        return 0 if ok else 1
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"rulebook check {args.file}")
    for col in ("lemma", "model", "status", "expected", "", "time (s)", "detail"):
        table.add_column(col)
    for r in rows:
        detail = r["reason"] or ""
        if r["status"] == "counterexample":
            rep = r["replay"]
            detail = f"{r['case']}; replay: {rep['note']}"
            if r.get("trace"):
                violated = [f"{k} = {v:g} at t = {s['t']}" for s in r["trace"] for k, v in s["rules"].items()
                            if not v <= 1e-9]
                detail += "; trace: " + ", ".join(violated)
        elif r["status"] == "proved":
            fixed = (r.get("params") or {}).get("fixed") or {}
            detail = (r.get("objects") or "") + ("; " + ", ".join(f"{k} = {v:g}" for k, v in fixed.items())
                                                 if fixed else "; parameters symbolic")
        if r.get("falsify"):
            f = r["falsify"]
            detail += f" falsify: {f['trajectories']} x {f['steps']} steps, {f['steps_checked']} checked, " + (
                "FAILED" if f["failure"] else "no failure")
        mark = "ok" if verdict_ok(r) else "FAIL"
        table.add_row(r["lemma"], r["model"], r["status"], r["expected"], mark, f"{r['time_s']:.2f}", detail)
    Console().print(table)
    return 0 if ok else 1


LANGUAGE_COMMANDS = ("lint", "show", "score", "check")


def build_parser(with_safeperc: bool = True) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rulebook", description="AV safety rules: lint, score, prove, train.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("lint", help="check rule files (syntax, names, types, units, priorities, rule >= 0)")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.set_defaults(func=cmd_lint)

    p = sub.add_parser("show", help="print a rule file's parameters, definitions and rules")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--latex", action="store_true", help="print every rule as LaTeX")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("score", help="per-rule violation totals of a realization stored as .npz")
    p.add_argument("file", metavar="FILE")
    p.add_argument("world", metavar="WORLD.npz")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="override a parameter (SI)")
    p.add_argument("--backend", choices=("numpy", "torch", "reference"), default="numpy")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_score)

    p = sub.add_parser("check", help="prove (z3) or refute a lemma file's lemmas about a controller")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--model", choices=("exact", "semi-implicit", "euler", "all"), default="all",
                   help="the one-step model (default: each of them)")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds per z3 query (hard limit)")
    p.add_argument("--falsify", type=int, default=0, metavar="N", help="also run N simulated trajectories")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--save", metavar="DIR", default=None, help="write each counterexample as a JSON fixture")
    p.add_argument("--json", action="store_true", help="one JSON object per lemma and model")
    p.set_defaults(func=cmd_check)

    if with_safeperc:  # simulation and learning subcommands live in safeperc (PyBullet, torch models)
        try:
            from safeperc.cli import register
        except ImportError:
            register = None
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # the language's own commands never load the simulator (it prints on import and takes a second)
    parser = build_parser(with_safeperc=not (argv and argv[0] in LANGUAGE_COMMANDS))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RulebookError as e:
        print(e, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as e:  # a bug of ours: one line for the user, the traceback on request
        if os.environ.get("RULEBOOK_DEBUG"):
            raise
        print(f"rulebook: internal error: {type(e).__name__}: {e} (set RULEBOOK_DEBUG=1 for the traceback; "
              "please report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

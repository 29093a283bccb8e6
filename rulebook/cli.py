"""The `rulebook` command: lint, show, score and check rule files; other commands come from plugins.

A plugin is an entry point of the group `rulebook.commands` (pyproject.toml: safeperc's simulation and
learning commands), a function `register(subparsers)`; the language never names its consumers. A plugin
that fails to load is reported by name with its error (exit 2), not as an "invalid choice".

Exit codes: 0 success, 1 a failed check, 2 usage or input errors. No traceback reaches the user.
"""

from __future__ import annotations

import argparse
import functools
import importlib.metadata
import json
import os
import sys
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from rulebook import strict_json
from rulebook.atomic import atomic_path
from rulebook.backends import registry
from rulebook.errors import RulebookError, did_you_mean
from rulebook.strict_json import json_number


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
    from rulebook.limits import run_deep
    from rulebook.nonneg import require_nonnegative

    failed = False
    for path in args.files:
        try:
            program = compile_file(path, args.include_path)
            if program.lemmas:  # the models a lemma expects are the checker's names
                from rulebook.check.program import check_expected_models

                check_expected_models(program)
            book = Rulebook(program)  # defaults must satisfy the constraints
            results = run_deep(functools.partial(require_nonnegative, program), book.depth)
        except RulebookError as e:
            print(e, file=sys.stderr)
            failed = True
            continue
        unproved = [r.rule for r in results if r.status != "proved"]  # only `unproved` rules get here
        # The proof is in real arithmetic with IEEE's inf and NaN: say so; rounding and overflow are
        # caught when scoring (docs/language.md, the non-negativity contract).
        proof = "every rule proved >= 0 in real arithmetic" if not unproved else (
            f"{len(results) - len(unproved)} rules proved >= 0 in real arithmetic, NOT proved (declared unproved): "
            + ", ".join(unproved))
        print(f"{path}: ok ({len(program.rules)} rules, {len(program.controllers)} controllers, {proof}; "
              "rounding and overflow not modelled: every score is checked >= 0 when scored)")
        for r in results:
            if r.status != "proved":
                print(f"  rule `{r.rule}` unproved: {r.detail}")
    return 2 if failed else 0


MAX_DISPLAY_NODES = 20_000  # `show` prints a formula of at most this many nodes (docs/language.md, limits)


def _inlined_size(node) -> int:
    """The number of nodes of `node` printed as a tree (its shared subtrees counted at each use),
    computed once per distinct node."""
    sizes: dict[int, int] = {}
    stack = [(node, False)]
    while stack:  # iterative post-order: a node after its children
        n, done = stack.pop()
        if id(n) in sizes:
            continue
        if done:
            sizes[id(n)] = 1 + sum(sizes[id(c)] for c in n.children())
        else:
            stack.append((n, True))
            stack.extend((c, False) for c in n.children() if id(c) not in sizes)
    return sizes[id(node)]


def _named_sets(program, display) -> dict[str, str]:
    """Each named set with its filter, as the first aggregate over it has it (the IR keeps a set only as
    the leading `set_conds` conditions of the aggregates over it)."""
    import sympy as sp

    from rulebook import ir

    roots = [b for _, b in program.defs] + [r.body for r in program.rules] + [c.body for c in program.controllers]
    out: dict[str, str] = {}
    for root in roots:
        for n in ir.walk(root):
            if isinstance(n, ir.Aggregate) and n.set_name not in out and n.set_name != "objects" and \
                    _inlined_size(n) <= MAX_DISPLAY_NODES:
                var = n.written_var or "o"
                conds = [sp.sstr(display(program, c, {n.var: var}), order="none") for c in n.conds[:n.set_conds]]
                out[n.set_name] = f"{var} in objects where " + (" and ".join(conds) if conds else "true")
    return out


def cmd_show(args: argparse.Namespace) -> int:
    from rulebook.limits import run_deep

    return run_deep(lambda: _show(args))  # the display walks each tree recursively


def _show(args: argparse.Namespace) -> int:
    import sympy as sp
    from rich.console import Console
    from rich.table import Table

    from rulebook.api import load
    from rulebook.backends.sympy_backend import display, latex, latex_name

    book = load(args.file, verify=False, include_paths=args.include_path)
    program = book.program
    def too_long(node) -> str | None:
        size = _inlined_size(node)
        if size <= MAX_DISPLAY_NODES:
            return None
        return (f"not printed: {size:.3g} nodes once its per-object defs are inlined (more than "
                f"{MAX_DISPLAY_NODES}); the formula is the one written in {args.file}")

    if args.latex:  # each formula line parses with matplotlib's mathtext (tests/rulebook/test_show.py)
        def tex(lhs: str, node) -> str:
            why = too_long(node)
            return f"% {lhs}: {why}" if why else f"{lhs} = {latex(program, node)}"

        for name, body in program.defs:
            print(f"% def {name}\n{tex(latex_name(name), body)}\n")
        for r in program.rules:
            unproved = ", unproved: accepted without a proof of >= 0" if r.unproved else ""
            print(f"% rule {r.name}" + (f": {r.doc}" if r.doc else "") + f" (over {r.over}{unproved})")
            print(tex(rf"\mathit{{rb}}_{{{latex_name(r.name)}}}(x)", r.body) + "\n")
        for c in program.controllers:
            print(f"% controller {c.name}\n{tex(latex_name(c.name) + '(x)', c.body)}\n")
        return 0
    def formula(node) -> str:  # the display form, operands in the order written
        why = too_long(node)  # per-object defs are inlined: a chain of them doubles per link
        if why:
            return f"<{why}>"
        return sp.sstr(display(program, node), order="none")

    from rulebook.units import scale_of_text

    console = Console()
    table = Table(title=f"parameters of {args.file}")
    for col in ("name", "value", "unit", "value (SI)", "meaning"):
        table.add_column(col)
    for p in program.params:  # the value in the unit the file declared, and in SI (what the formulas use)
        si = book.params[p.name]
        table.add_row(p.name, f"{si / scale_of_text(p.unit_text):g}", p.unit_text, f"{si:g}", p.doc or "")
    console.print(table)
    console.print("numbers in the formulas below are SI (m, s, kg, rad): `30 \\[km/h]` prints as 8.33333")
    for name, conds in _named_sets(program, display).items():  # sets are flattened into the aggregates
        console.print(f"[bold]set[/bold] {name} = {conds}", soft_wrap=True)
    for name, body in program.defs:
        console.print(f"[bold]def[/bold] {name} = {formula(body)}", soft_wrap=True)
    for r in program.rules:
        mark = ", unproved: accepted without a proof of >= 0" if r.unproved else ""
        console.print(f"[bold]rule[/bold] {r.name} (over {r.over}{mark}) = {formula(r.body)}", soft_wrap=True)
    for c in program.controllers:
        console.print(f"[bold]controller[/bold] {c.name} = {formula(c.body)}", soft_wrap=True)
    if program.priority.chains:  # `;` separates chains: printing them joined by `>` would read as one order
        console.print("[bold]priority[/bold] " + "; ".join(" > ".join(", ".join(g) for g in chain)
                                                           for chain in program.priority.chains))
    return 0


def load_world_npz(path: str) -> dict[str, np.ndarray]:
    """A world from an .npz whose array names are the world keys (`ego.v`, `obj.d`, ...)."""
    p = Path(path)
    if not p.is_file():
        raise RulebookError(f"world file {path} not found")
    try:
        data = np.load(p, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("an .npy array, not an .npz archive of named arrays")
        with data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:  # a 0-byte file is an EOFError
        raise RulebookError(f"cannot read world file {path}: {e or type(e).__name__}") from None


def _check_threads(args: argparse.Namespace) -> None:
    if args.threads is not None and not registry.get(args.backend).threads:
        raise RulebookError(f"--threads is for --backend {' or '.join(registry.names_with_threads())}")


def cmd_score(args: argparse.Namespace) -> int:
    from rulebook.api import load

    book = load(args.file, params=_parse_params(args.param), include_paths=args.include_path)
    inputs = args.inputs
    if any(p.endswith(".npz") for p in inputs):
        if len(inputs) != 1:
            raise RulebookError("score takes one .npz world, or Parquet log files / directories (not both)")
        if args.out is not None or args.engine != "local":
            raise RulebookError("--out and --engine are for Parquet logs; a .npz world is scored in place "
                                "(use --per-state FILE for its (N, K) matrix)")
        return _score_world(book, args)
    if args.out is None:
        raise RulebookError("scoring Parquet logs writes a file: add --out scores.parquet")
    from rulebook.logs import score_logs

    _check_threads(args)
    summary = score_logs(book, inputs, args.out, backend=args.backend, batch_size=args.batch_size,
                         threads=args.threads, per_state=args.per_state, engine=args.engine, address=args.address,
                         progress=not args.json and sys.stderr.isatty())
    rate = summary.states / summary.seconds if summary.seconds > 0 else 0.0
    if args.json:
        print(json.dumps({"file": args.file, "out": summary.out, "files": summary.files, "skipped": summary.skipped,
                          "logs": summary.logs, "states": summary.states, "seconds": summary.seconds,
                          "states_per_s": rate, "ranking": list(summary.ranking)}, allow_nan=False))
        return 0
    skipped = f" ({summary.skipped} already done, skipped)" if summary.skipped else ""
    print(f"{summary.out}: {summary.logs} logs, {summary.states:,} states from {summary.files} file(s){skipped} "
          f"in {summary.seconds:.2f} s ({rate:,.0f} states/s); best first: "
          f"{', '.join(summary.ranking[:5])}{' ...' if len(summary.ranking) > 5 else ''}")
    return 0


def _score_world(book, args: argparse.Namespace) -> int:
    """One realization from .npz: per-rule totals and per-state statistics; --per-state writes (N, K)."""
    from rulebook.api import aggregate_realization

    world = load_world_npz(args.inputs[0])
    kwargs = {"threads": args.threads} if args.threads is not None else {}
    _check_threads(args)
    scores = book.score(world, backend=args.backend, **kwargs)
    scores = np.asarray(scores.detach().cpu().numpy() if hasattr(scores, "detach") else scores, dtype=np.float64)
    totals = aggregate_realization(scores, [r.over for r in book.rules])
    n = scores.shape[0]
    if args.per_state is not None:
        _write_per_state(args.per_state, scores, book.rule_names)
    rows = []
    for k, r in enumerate(book.rules):
        col = scores[:, k]
        hit = np.flatnonzero(col > 0)
        rows.append({"rule": r.name, "over": r.over, "total": json_number(totals[k]),
                     "max": json_number(col.max() if n else 0.0), "violating_states": int(len(hit)),
                     "first_violation": int(hit[0]) if len(hit) else None})
    episodes = _episode_rows(book, world, scores)
    if args.json:
        out = {"file": args.file, "world": args.inputs[0], "states": n,
               "totals": {row["rule"]: row["total"] for row in rows}, "rules": rows}
        if episodes is not None:
            out["episodes"] = episodes
        print(json.dumps(out, allow_nan=False))
        return 0
    from rich.console import Console
    from rich.table import Table

    batch = "" if episodes is None else f", {len(episodes)} episodes: each rule over all of them"
    table = Table(title=f"{args.file} on {args.inputs[0]} ({n} states{batch})")
    headings: tuple[tuple[str, Literal["left", "right"]], ...] = (
        ("rule", "left"), ("over", "left"), ("violation", "right"), ("max/state", "right"),
        ("states>0", "right"), ("first>0", "right"))
    for heading, justify in headings:
        table.add_column(heading, justify=justify)
    for row in rows:
        first = "-" if row["first_violation"] is None else str(row["first_violation"])
        table.add_row(row["rule"], row["over"], f"{float(row['total']):.6g}", f"{float(row['max']):.6g}",
                      str(row["violating_states"]), first)
    Console().print(table)
    if episodes is not None:
        per_episode = Table(title=f"per episode (`time.episode`): each rule over its realization ({len(episodes)} "
                                  "episodes)")
        per_episode.add_column("episode", justify="right")
        per_episode.add_column("states", justify="right")
        for r in book.rules:
            per_episode.add_column(f"{r.name} ({r.over})", justify="right")
        for e in episodes:
            per_episode.add_row(str(e["episode"]), str(e["states"]),
                                *(f"{float(e['totals'][name]):.6g}" for name in book.rule_names))
        Console().print(per_episode)
    return 0


def _episode_rows(book, world: dict, scores: np.ndarray) -> list[dict] | None:
    """A world with `time.episode` (a batch of realizations): each episode's id, states and per-rule totals
    (each rule's `over sum` / `over max` over that realization alone); None for a world without it."""
    if "time.episode" not in world:
        return None
    from rulebook.api import aggregate_episodes
    from rulebook.temporal.timeline import timeline_of

    offsets = timeline_of(world, len(scores)).offsets
    totals = aggregate_episodes(scores, offsets, [r.over for r in book.rules])
    ids = np.asarray(world["time.episode"])[offsets[:-1]]
    return [{"episode": int(ids[e]), "states": int(offsets[e + 1] - offsets[e]),
             "totals": {name: json_number(totals[e, k]) for k, name in enumerate(book.rule_names)}}
            for e in range(len(ids))]


def _write_per_state(path: str, scores: np.ndarray, rules: Sequence[str]) -> None:
    """The (N, K) matrix: .npz (`scores`, `rules`) or .parquet (one float64 column per rule)."""
    out = Path(path)
    if out.suffix not in (".npz", ".parquet"):
        raise RulebookError(f"--per-state writes .npz or .parquet, got {path}")
    with atomic_path(out) as tmp:
        if out.suffix == ".npz":
            with open(tmp, "wb") as f:  # a file handle: savez would append `.npz` to a path
                np.savez(f, scores=scores, rules=np.array(list(rules)))
        else:
            from rulebook.logs import pyarrow_modules

            pa, pq = pyarrow_modules()
            pq.write_table(pa.table({name: scores[:, k] for k, name in enumerate(rules)}), tmp)


def cmd_fleet(args: argparse.Namespace) -> int:
    from rulebook.fleet import FleetConfig, write_fleet

    config = FleetConfig(logs=args.logs, steps=args.steps, seed=args.seed, objects=args.objects,
                         logs_per_file=args.logs_per_file, rules=args.rules)
    summary = write_fleet(config, args.out)
    if args.json:
        print(json.dumps(summary, allow_nan=False))
    else:
        print(f"{args.out}: {summary['logs']} logs, {summary['states']:,} states in {summary['files']} file(s) "
              f"({config.objects} object slots, seed {config.seed})")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from rulebook.check.models import MODELS
    from rulebook.check.run import check_file, verdict_ok

    models = MODELS if args.model == "all" else (args.model,)
    if not (0 < args.timeout < float("inf")):  # nan compares false: refused too
        raise RulebookError(f"--timeout must be a positive finite number of seconds, not {args.timeout:g}")
    rows = []
    for m in models:
        rows += check_file(args.file, m, args.timeout, _parse_params(args.param), args.falsify, args.save,
                           include_paths=args.include_path)
    ok = all(verdict_ok(r) for r in rows)
    if args.json:
        for r in rows:  # strict JSON: inf and nan as the strings "inf", "-inf", "nan" (as `score --json`)
            print(strict_json.dumps(r))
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
    if any(r["status"] == "proved" for r in rows):  # where every proof stops (check/run.py ARITHMETIC)
        print(f"proved: in {rows[0]['arithmetic']}")
    return 0 if ok else 1


LANGUAGE_COMMANDS = ("lint", "show", "score", "check", "fleet")


COMMAND_PLUGINS = "rulebook.commands"  # the entry-point group: NAME = "module:register"


def register_plugins(subparsers: argparse._SubParsersAction) -> list[str]:
    """Each `rulebook.commands` entry point's `register(subparsers)`, in name order; returns one line per
    plugin that failed to load or register (its name, where it points, the error)."""
    broken = []
    for ep in sorted(importlib.metadata.entry_points(group=COMMAND_PLUGINS), key=lambda e: e.name):
        try:
            ep.load()(subparsers)
        except Exception as e:  # any failure of third-party code: reported by name, never a traceback
            broken.append(f"the command plugin `{ep.name}` ({ep.value}, entry point group {COMMAND_PLUGINS}) "
                          f"failed to load: {type(e).__name__}: {e}")
    return broken


def build_parser(with_plugins: bool = True) -> argparse.ArgumentParser:
    return _build_parser(with_plugins)[0]


def _build_parser(with_plugins: bool) -> tuple[argparse.ArgumentParser, argparse._SubParsersAction, list[str]]:
    parser = argparse.ArgumentParser(prog="rulebook", description="AV safety rules: lint, score, prove, train.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("lint", help="check rule files (syntax, names, types, units, priorities, rule >= 0)")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.set_defaults(func=cmd_lint)

    p = sub.add_parser("show", help="print a rule file's parameters, definitions and rules")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--latex", action="store_true", help="print every rule as LaTeX")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("score", help="per-rule violations of a .npz world, or of Parquet fleet logs (docs/logs.md)")
    p.add_argument("file", metavar="FILE")
    p.add_argument("inputs", nargs="+", metavar="WORLD.npz|LOGS", help="one .npz world, or log files/directories")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="override a parameter (SI)")
    p.add_argument("--backend", choices=registry.names("scorer"), default="numpy",
                   help="; ".join(f"{b.name}: {b.summary}" for b in registry.BACKENDS.values() if b.role == "scorer"))
    p.add_argument("--threads", type=int, default=None,
                   help=f"threads over states (--backend {' or '.join(registry.names_with_threads())})")
    p.add_argument("--out", default=None, metavar="SCORES.parquet", help="per-log totals, one row per log, ranked")
    p.add_argument("--per-state", default=None, metavar="PATH",
                   help="per-state scores: .npz or .parquet (N, K) for a world; .parquet rows for logs")
    p.add_argument("--batch-size", type=int, default=1 << 16, help="rows decoded at a time (bounds memory)")
    p.add_argument("--engine", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (--engine ray); default: start locally")
    p.add_argument("--json", action="store_true", help="print one JSON object (strict: inf as \"inf\")")
    p.set_defaults(func=cmd_score)

    p = sub.add_parser("fleet", help="write a synthetic fleet of Parquet logs (random traffic, docs/logs.md)")
    p.add_argument("--logs", type=int, required=True, help="number of logs (realizations)")
    p.add_argument("--steps", type=int, required=True, help="states per log")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects", type=int, default=8, help="object slots per state")
    p.add_argument("--logs-per-file", type=int, default=50)
    p.add_argument("--rules", default="rules/paper.rb", help="rule file whose world schema and controller drive it")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_fleet)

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

    for name in ("lint", "show", "score", "check"):
        sub.choices[name].add_argument(
            "--include-path", action="append", default=[], metavar="DIR",
            help="a directory includes may resolve into (besides the working directory and the file's own)")

    broken = register_plugins(sub) if with_plugins else []  # the simulator's and learners' commands
    return parser, sub, broken


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # the language's own commands never load plugins (the simulator prints on import and takes a second)
    parser, sub, broken = _build_parser(with_plugins=not (argv and argv[0] in LANGUAGE_COMMANDS))
    for line in broken:
        print(f"rulebook: {line}", file=sys.stderr)
    if argv and not argv[0].startswith("-") and argv[0] not in sub.choices:
        why = ("it may be a command of the broken plugin above" if broken else
               f"no installed `{COMMAND_PLUGINS}` entry point registers it (after editing pyproject.toml, "
               "`pip install -e .` refreshes them)")
        print(f"rulebook: no command `{argv[0]}`{did_you_mean(argv[0], sub.choices)}: {why}; commands: "
              f"{', '.join(sub.choices)}", file=sys.stderr)
        return 2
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

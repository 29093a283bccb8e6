"""The user-facing facade: `rulebook.load(path)` -> `Rulebook`, which scores, controls and compares.

load = parse (syntax.py) -> type-check and lower (typecheck.py) -> parameter overrides and their
constraints -> the z3 proof that every rule is >= 0 (nonneg.py) -> compiled backends on demand.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from rulebook import ir
from rulebook.backends import registry
from rulebook.backends.reference import Interpreter, State
from rulebook.errors import EvaluationError, ParamError, RulebookError, did_you_mean
from rulebook.limits import SHALLOW, run_deep
from rulebook.priority import Comparison, compare_scores
from rulebook.syntax import parse_file, parse_text
from rulebook.typecheck import check_program

BACKENDS = registry.names("scorer")  # what `score` / `control` take (backends/registry.py)


def resolve_params(program: ir.Program, overrides: Mapping[str, Any] | None) -> dict[str, float]:
    """Defaults (SI) updated by overrides (SI); unknown names and broken constraints are errors."""
    values = {p.name: p.default for p in program.params}
    for name, value in (overrides or {}).items():
        if name not in values:
            raise ParamError(f"unknown parameter `{name}`{did_you_mean(name, values)}")
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise ParamError(f"parameter `{name}` must be a number, got {value!r}")
        if math.isnan(float(value)):
            raise ParamError(f"parameter `{name}` cannot be NaN")
        values[name] = float(value)
    interp = Interpreter(program, values)
    for p in program.params:
        if p.constraint is not None and not interp.eval(p.constraint, State({}, [])):
            shown = ", ".join(f"{n} = {values[n]:g}" for n in sorted(_params_in(p.constraint)))
            raise ParamError(f"parameter values break the constraint of `{p.name}` ({shown})", p.span)
    return values


def _params_in(node: ir.Node) -> set[str]:
    return {n.name for n in ir.walk(node) if isinstance(n, ir.Param)}


class Rulebook:
    """A loaded, checked rule file with resolved parameters."""

    def __init__(self, program: ir.Program, params: Mapping[str, Any] | None = None):
        self.program = program
        self.params: dict[str, float] = resolve_params(program, params)
        self._fields_needed: dict[str, set[str]] = {}
        self._compiled: dict[str, Any] = {}  # backend name -> this book's compiled program, on first use

    # ------------------------------------------------------------ description
    @property
    def rule_names(self) -> tuple[str, ...]:
        return tuple(r.name for r in self.program.rules)

    @property
    def controller_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.program.controllers)

    @property
    def rules(self) -> tuple[ir.RuleIR, ...]:
        return self.program.rules

    @cached_property
    def depth(self) -> int:
        """How deep the program's trees go: a deep one is evaluated with a stack to match (limits.py)."""
        roots = [*(b for _, b in self.program.defs), *(r.body for r in self.program.rules),
                 *(c.body for c in self.program.controllers)]
        return ir.max_depth(roots)

    def with_params(self, params: Mapping[str, Any]) -> Rulebook:
        """A copy with more overrides (on top of this book's values); compiled programs that do not
        depend on parameter values (the fused kernels take them as arguments) are shared."""
        book = Rulebook(self.program, {**self.params, **params})
        for name, compiled in self._compiled.items():
            if registry.get(name).param_free:
                book._compiled[name] = compiled
        return book

    # ------------------------------------------------------------ compiled backends
    def compiled(self, backend: str) -> Any:
        """This book's program compiled by a scoring backend (on first use, then kept): it has `rules`
        (one root per rule) and `controllers` (name -> root)."""
        if backend not in self._compiled:
            _, scorer = registry.scorer(backend)
            self._compiled[backend] = scorer.compile(self.program, self.params)
        return self._compiled[backend]

    @property
    def _fused(self):
        return self.compiled("fused")

    @property
    def _reference(self) -> Interpreter:
        return self.compiled("reference")

    def _controller(self, name: str | None) -> ir.ControllerIR:
        if not self.program.controllers:
            raise RulebookError(f"{self.program.source} declares no controller")
        if name is None:
            # The default is the only controller there is, else the only one the root file declares
            # (rules/repaired.rb's over the paper's CTRL it includes).
            candidates = self.program.controllers
            if len(candidates) > 1:
                candidates = tuple(c for c in candidates if c.span.file == self.program.source)
            if len(candidates) != 1:
                raise RulebookError(
                    f"{self.program.source} declares several controllers ({', '.join(self.controller_names)});"
                    " name one"
                )
            return candidates[0]
        for c in self.program.controllers:
            if c.name == name:
                return c
        raise RulebookError(f"no controller `{name}`{did_you_mean(name, self.controller_names)}")

    def _run(self, roots_of, world: Mapping[str, Any], backend: str, needed: set[str] | None,
             chunk_size: int, device: Any = None, threads: int | None = None):
        _, scorer = registry.scorer(backend)
        compiled = self.compiled(backend)
        return scorer.evaluate(compiled, roots_of(compiled), self.program, self.params, world, needed, chunk_size,
                               device, threads)

    def score(self, world: Mapping[str, Any], backend: str = "numpy", chunk_size: int = 1 << 14,
              device: Any = None, threads: int | None = None):
        """Per-state violation of every rule: (N, K) float64 (numpy array, or tensor for torch).

        `threads` (fused backend only): numba threads over states; None keeps numba's setting."""
        if threads is not None and not registry.scorer(backend)[0].threads:
            raise RulebookError(f"`threads` is for backend {registry.threaded()}, not `{backend}`")
        return run_deep(lambda: self._score(world, backend, chunk_size, device, threads), self.depth)

    def _score(self, world: Mapping[str, Any], backend: str, chunk_size: int, device: Any,
               threads: int | None):
        out = self._run(lambda ev: ev.rules, world, backend, None, chunk_size, device, threads)
        self._check_values(out, world)
        return out

    def _check_values(self, out, world: Mapping[str, Any]) -> None:
        """Every score is >= 0 (the static proof is over the reals; rounding, overflow and NaN are not):
        one comparison per score, and a named rule, state and world values when one is not."""
        if hasattr(out, "detach"):
            bad_any = not bool((out >= 0).all())
            values = out.detach().cpu().numpy() if bad_any else None
        else:
            with np.errstate(invalid="ignore"):
                bad_any = not bool((out >= 0).all())
            values = out
        if not bad_any:
            return
        assert values is not None  # both branches set it whenever bad_any
        with np.errstate(invalid="ignore"):
            bad = ~(values >= 0)
        i, k = (int(x) for x in np.argwhere(bad)[0])
        value = float(values[i, k])
        what = (f"NaN at state {i} (a 0/0 or inf - inf in a taken branch)" if math.isnan(value)
                else f"{value:.6g} < 0 at state {i} (a rule scores >= 0)")
        raise EvaluationError(
            f"rule `{self.rule_names[k]}` is {what}; the state: {_state_values(world, i)}",
            self.program.rules[k].span,
        )

    def total(self, world: Mapping[str, Any], backend: str = "numpy") -> np.ndarray:
        """Each rule aggregated over the realization (sum, or max where the rule says `over max`): (K,)."""
        if "time.episode" in world and len(np.unique(np.asarray(world["time.episode"]))) > 1:
            raise RulebookError("this world holds several realizations (`time.episode`): use "
                                "`episode_totals(world)`, one row per realization")
        scores = self.score(world, backend=backend)
        s = scores.detach().cpu().numpy() if hasattr(scores, "detach") else np.asarray(scores)
        return aggregate_realization(s, [r.over for r in self.program.rules])

    def episode_totals(self, world: Mapping[str, Any], backend: str = "numpy", chunk_size: int = 1 << 14
                       ) -> np.ndarray:
        """Each rule aggregated over each realization of a batch (`time.episode`, rulebook/temporal's
        layout): (E, K), sum or max per rule as it says (`over sum` / `over max`), episodes in order."""
        from rulebook.temporal.timeline import timeline_of

        scores = self.score(world, backend=backend, chunk_size=chunk_size)
        s = scores.detach().cpu().numpy() if hasattr(scores, "detach") else np.asarray(scores)
        return aggregate_episodes(s, timeline_of(world, len(s)).offsets, [r.over for r in self.program.rules])

    def control(self, world: Mapping[str, Any], controller: str | None = None, backend: str = "numpy",
                chunk_size: int = 1 << 14, device: Any = None):
        """The controller's command for every state: (N,) float64."""
        if self.depth > SHALLOW:
            return run_deep(lambda: self._control(world, controller, backend, chunk_size, device), self.depth)
        return self._control(world, controller, backend, chunk_size, device)

    def _control(self, world: Mapping[str, Any], controller: str | None, backend: str, chunk_size: int,
                 device: Any):
        ctrl = self._controller(controller)
        if ctrl.name not in self._fields_needed:  # the closed loop calls this every step: walk the IR once
            self._fields_needed[ctrl.name] = ir.fields_read([ctrl.body], dict(self.program.defs))
        needed = self._fields_needed[ctrl.name]
        out = self._run(lambda ev: [ev.controllers[ctrl.name]], world, backend, needed, chunk_size, device)
        return out[:, 0]

    def compare(self, x1: Any, x2: Any, tol: float = 1e-9) -> Comparison:
        """better / worse / equal / incomparable: realizations (worlds) or per-rule totals (K,)."""
        s1 = self.total(x1) if isinstance(x1, Mapping) else np.asarray(x1, dtype=np.float64)
        s2 = self.total(x2) if isinstance(x2, Mapping) else np.asarray(x2, dtype=np.float64)
        for s in (s1, s2):
            if s.shape != (len(self.rule_names),):
                raise RulebookError(f"expected {len(self.rule_names)} rule totals, got shape {s.shape}")
        return compare_scores(s1, s2, self.rule_names, self.program.priority, tol)

    def __repr__(self) -> str:
        return f"Rulebook({self.program.source!r}, rules={self.rule_names})"


def _state_values(world: Mapping[str, Any], i: int, limit: int = 8) -> str:
    """The world's values at state i, for an error message (valid objects only, at most `limit`)."""
    def row(key):
        v = world[key]
        return (v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v))[i]

    def fmt(x) -> str:
        return f"{x:.6g}" if isinstance(x, float) else str(x)

    valid = row("obj.valid") if "obj.valid" in world else np.zeros(0, dtype=bool)
    members = np.flatnonzero(valid)[:limit]
    parts = []
    for key in sorted(k for k in world if k != "obj.valid" and k[:4] in ("ego.", "obj.")):
        v = row(key)
        shown = fmt(v.item()) if key.startswith("ego.") else "[" + ", ".join(fmt(x) for x in v[members].tolist()) + "]"
        parts.append(f"{key} = {shown}")
    more = f" (first {limit} of {int(valid.sum())} objects)" if valid.sum() > limit else ""
    return ", ".join(parts) + more


def monitor(book: Rulebook, dt: float, n_runs: int = 1):
    """Online monitoring of every rule of `book` over `n_runs` runs sampled every `dt` seconds:
    `m.step(state)` per time step returns each rule's scores as soon as they are decided (after the rule's
    future horizon, `m.delay_s(rule)`), `m.finish()` the rest at the runs' end; memory bounded by the
    longest window (rulebook/temporal/rule_monitor.py). Equal to `book.score` on the whole runs."""
    from rulebook.temporal.rule_monitor import RuleMonitor

    return RuleMonitor(book, dt, n_runs)


def aggregate_realization(scores: np.ndarray, overs: Sequence[str]) -> np.ndarray:
    """(N, K) per-state scores -> (K,) realization scores; an empty realization scores 0."""
    if scores.shape[0] == 0:
        return np.zeros(len(overs))
    return np.array([scores[:, k].max() if over == "max" else scores[:, k].sum() for k, over in enumerate(overs)])


def aggregate_episodes(scores: np.ndarray, offsets: np.ndarray, overs: Sequence[str]) -> np.ndarray:
    """(N, K) per-state scores of a batch -> (E, K): episode e (rows offsets[e]:offsets[e+1]) aggregated as
    `aggregate_realization` does (`Rulebook.episode_totals`, `rulebook score` on a multi-episode world)."""
    return np.array([aggregate_realization(scores[a:b], overs)
                     for a, b in zip(offsets[:-1], offsets[1:])]).reshape(len(offsets) - 1, len(overs))


def compile_file(path: str | Path, include_paths: Sequence[str | Path] = ()) -> ir.Program:
    """Parse and type-check a rule file (with its includes) into IR.

    An include must resolve under the working directory, the directory of `path`, or one of
    `include_paths` (docs/language.md, "Includes")."""
    return run_deep(lambda: check_program(parse_file(path, include_paths), str(path)))


def load(path: str | Path, params: Mapping[str, Any] | None = None, verify: bool = True,
         include_paths: Sequence[str | Path] = ()) -> Rulebook:
    """Load a rule file. `params` override defaults (SI units). `verify` runs the z3 proof that every
    rule's score is >= 0 (cached per program); a rule that can go negative raises NonNegativityError."""
    program = compile_file(path, include_paths)
    book = Rulebook(program, params)
    if verify:
        from rulebook.nonneg import require_nonnegative

        run_deep(lambda: require_nonnegative(program), book.depth)
    return book


def loads(text: str, params: Mapping[str, Any] | None = None, verify: bool = True,
          name: str = "<string>") -> Rulebook:
    """Like `load`, from a string (includes are not allowed: there is no file to be relative to)."""
    program = run_deep(lambda: check_program(parse_text(text, name), name))
    book = Rulebook(program, params)
    if verify:
        from rulebook.nonneg import require_nonnegative

        run_deep(lambda: require_nonnegative(program), book.depth)
    return book

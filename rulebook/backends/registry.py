"""The backend registry: every backend by name, and how a `Rulebook` drives each one that scores.

api.py (`Rulebook.score(backend=...)`), cli.py (`--backend`'s choices) and the tests read this table;
neither api.py nor cli.py names a backend. Three roles:

- a *scorer* compiles a program and evaluates its rules and controllers on a validated world:
  (N, roots) float64. `Scorer` is what a `Rulebook` needs of one; each entry below adapts a backend
  module to it (the module stays a plain IR -> arrays translator). Modules load on first use: torch
  and numba are heavy, and a missing optional dependency is an error only for its own backend.
- a *symbolic* backend translates IR to another language (sympy for `show`, z3 for proofs); `proof`
  is the non-negativity pass (nonneg.py) built on z3 (its encoders: backends/z3_real.py). They do not
  score worlds.

`coverage(name)` lists a backend's dispatch: its visitor classes (one `<semantics>_<Node>` method per
node kind) and its op tables; tests/rulebook/test_backends_cover.py checks them against the IR's lists.
Adding a backend: its module, one `Backend(...)` entry here (and a `Scorer` if it scores).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from rulebook import ir
from rulebook.errors import RulebookError, did_you_mean
from rulebook.world import check_finite_fields, validate_world

Roots = Callable[[Any], Sequence[ir.Node]]  # compiled program -> the roots to evaluate (its rules, a controller)


class Scorer(Protocol):
    """A scoring backend as a `Rulebook` drives it. A compiled program has `rules` (one root per rule)
    and `controllers` (name -> root), its own nodes, so that roots are picked alike for every scorer."""

    def compile(self, program: ir.Program, params: Mapping[str, float]) -> Any: ...

    def evaluate(self, compiled: Any, roots: Sequence[ir.Node], program: ir.Program, params: Mapping[str, float],
                 world: Mapping[str, Any], needed: set[str] | None, chunk_size: int, device: Any,
                 threads: int | None) -> Any:
        """(N, len(roots)) float64, a numpy array (a torch tensor for torch), unchecked (NaN stays)."""
        ...


def _host_arrays(world: Mapping[str, Any]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v.cpu() if hasattr(v, "cpu") else v) for k, v in world.items()}


class _NumpyScorer:
    def compile(self, program: ir.Program, params: Mapping[str, float]) -> Any:
        from rulebook.backends import numpy_backend

        return numpy_backend.compile_program(program, params)

    def evaluate(self, compiled, roots, program, params, world, needed, chunk_size, device, threads):
        from rulebook.backends import numpy_backend

        arrays = _host_arrays(validate_world(program, world, needed, check_finite=False))
        floats = [k for k, v in arrays.items() if v.dtype == np.float64]
        fully_checked: list[bool] = []

        def check_chunk(chunk):  # NaN/inf, chunk by chunk; the full check names the first bad value
            if not fully_checked and not all(np.isfinite(chunk[k].sum()) for k in floats):
                validate_world(program, world, needed)
                fully_checked.append(True)  # only padded slots hold NaN/inf: fine

        return numpy_backend.evaluate(compiled, roots, arrays, chunk_size, check_chunk)


class _TorchScorer:
    def compile(self, program: ir.Program, params: Mapping[str, float]) -> Any:
        from rulebook.backends import torch_backend

        return torch_backend.compile_program(program, params)

    def evaluate(self, compiled, roots, program, params, world, needed, chunk_size, device, threads):
        from rulebook.backends import torch_backend

        checked = validate_world(program, world, needed)
        return torch_backend.evaluate(compiled, roots, torch_backend.to_tensors(checked, device), chunk_size)


class _FusedScorer:
    """The fused (numba) kernels take parameters as arguments: one compilation serves every value."""

    def compile(self, program: ir.Program, params: Mapping[str, float]) -> Any:
        from rulebook.backends import fused

        return fused.compile_program(program)

    def evaluate(self, compiled, roots, program, params, world, needed, chunk_size, device, threads):
        # The kernel checks the values it reads for NaN/inf as it reads them (one pass over the data,
        # not two); the checked fields it does not read are checked here.
        checked = validate_world(program, world, needed, check_finite=False)
        read = set(compiled.source(roots).fields)
        check_finite_fields(checked, [k for k in checked if k in compiled.numeric and k not in read])
        return compiled.evaluate(roots, checked, params, threads)


class _ReferenceScorer:
    """The oracle, state by state (slow): one cache per state, shared by the roots; temporal nodes over
    the world's time axis."""

    def compile(self, program: ir.Program, params: Mapping[str, float]) -> Any:
        from rulebook.backends.reference import Interpreter

        return Interpreter(program, params)

    def evaluate(self, compiled, roots, program, params, world, needed, chunk_size, device, threads):
        from rulebook.backends.reference import states_from_world
        from rulebook.temporal.language import world_timeline

        arrays = _fill_unread(_host_arrays(validate_world(program, world, needed)), program)
        states = states_from_world(arrays, program)
        # the whole trace at once: temporal nodes read other states of their realization (`time.*`)
        values = compiled.trace_values(list(roots), states, world_timeline(arrays, len(states)))
        return np.array(values, dtype=np.float64).reshape(len(states), len(roots))


def _fill_unread(arrays: dict, program: ir.Program) -> dict:
    """Zeros for fields the roots do not read (a controller's world may lack them), so the oracle's
    State has every field."""
    n, m = arrays["obj.valid"].shape
    full = dict(arrays)
    for f in program.ego:
        full.setdefault(f"ego.{f.name}", np.zeros(n, dtype=bool if isinstance(f.ty, ir.BoolT) else float))
    for f in program.objects:
        full.setdefault(f"obj.{f.name}", np.zeros((n, m), dtype=bool if isinstance(f.ty, ir.BoolT) else float))
    return full


@dataclass(frozen=True)
class Coverage:
    """A backend's dispatch, for the cover test: visitor classes (each with its `semantics`) and op
    tables by kind ("unary", "binary", "call", "aggregate"), several tables of a kind where it has
    several semantics (z3's terms and their definedness)."""

    visitors: tuple[type, ...] = ()
    tables: Mapping[str, tuple[Iterable[str], ...]] = field(default_factory=dict)
    node_methods: Callable[[str], str] | None = None  # fused: node kind -> its method name


@dataclass(frozen=True)
class Backend:
    name: str
    role: str  # "scorer" | "symbolic" | "proof"
    summary: str
    module: str  # where it lives (imported on first use)
    scorer: Scorer | None = None
    param_free: bool = False  # its compiled program does not depend on parameter values (shared by copies)
    threads: bool = False  # takes `threads`
    coverage: Callable[[], Coverage] = field(default=lambda: Coverage(), compare=False)


def _reference_coverage() -> Coverage:
    from rulebook.backends import reference as m

    return Coverage((m.Interpreter,), {"unary": (m.UNARY,), "binary": ({**m.BINARY, **m.LAZY_BINARY},),
                                       "call": (m.CALL,), "aggregate": (m.AGGREGATE,)})


def _array_coverage(module: str, ops_name: str) -> Callable[[], Coverage]:
    def coverage() -> Coverage:
        from rulebook.backends.vectorized import VectorizedEvaluator

        ops = getattr(importlib.import_module(module), ops_name)
        return Coverage((VectorizedEvaluator,), {"unary": (ops.unary,), "binary": (ops.binary,),
                                                 "call": (ops.call,), "aggregate": (ops.reduce,)})

    return coverage


def _fused_coverage() -> Coverage:
    from rulebook.backends import fused as m

    return Coverage((m.KernelGenerator,), {"unary": (m.UNARY,), "binary": (m.BINARY,), "call": (m.CALL,),
                                      "aggregate": (m.AGGREGATE,)}, node_methods=lambda kind: f"expr_{kind}")


def _sympy_coverage() -> Coverage:
    from rulebook.backends import sympy_backend as m

    return Coverage((m.SympyTranslator, m.DisplayTranslator),
                    {"unary": (m.UNARY, m.DISPLAY_UNARY), "binary": (m.BINARY, m.DISPLAY_BINARY),
                     "call": (m.CALL, m.DISPLAY_CALL), "aggregate": (m.AGGREGATE, m.AGGREGATE_LATEX)})


def _z3_coverage() -> Coverage:
    from rulebook.backends import z3_backend as m

    return Coverage((m.Z3Encoder,), {"unary": (m.UNARY,), "binary": (m.BINARY, m.DEFINED_BINARY, m.LEAVES_REALS_BINARY),
                                     "call": (m.CALLS,), "aggregate": (m.AGGREGATE, m.NEEDS_MEMBER)})


def _nonneg_coverage() -> Coverage:
    from rulebook.backends import z3_real as m  # the proof's encoders (nonneg.py drives them)

    return Coverage((m.RealEncoder, m.AbstractEncoder),
                    {"unary": (m.UNARY_HAZARD,), "binary": (m.BINARY_HAZARD,), "call": (m.CALL_HAZARD,),
                     "aggregate": (m.AGGREGATE_HAZARD, m.ABSTRACT_AGGREGATE, m.ABSTRACT_AGGREGATE_HAZARD)})


BACKENDS: dict[str, Backend] = {b.name: b for b in (
    Backend("numpy", "scorer", "vectorized over states x objects (the default)", "rulebook.backends.numpy_backend",
            _NumpyScorer(), coverage=_array_coverage("rulebook.backends.numpy_backend", "NUMPY_OPS")),
    Backend("torch", "scorer", "vectorized, on any device, differentiable", "rulebook.backends.torch_backend",
            _TorchScorer(), coverage=_array_coverage("rulebook.backends.torch_backend", "TORCH_OPS")),
    Backend("reference", "scorer", "the oracle: pure Python, one state at a time", "rulebook.backends.reference",
            _ReferenceScorer(), coverage=_reference_coverage),
    Backend("fused", "scorer", "one numba kernel per set of roots, threads over states", "rulebook.backends.fused",
            _FusedScorer(), param_free=True, threads=True, coverage=_fused_coverage),
    Backend("sympy", "symbolic", "sympy expressions: `show`, LaTeX, lambdified scorers",
            "rulebook.backends.sympy_backend", coverage=_sympy_coverage),
    Backend("z3", "symbolic", "real-arithmetic terms and their definedness, for proofs",
            "rulebook.backends.z3_backend", coverage=_z3_coverage),
    Backend("nonneg", "proof", "the proof that every rule is >= 0 (z3 terms with IEEE hazards)", "rulebook.nonneg",
            coverage=_nonneg_coverage),
)}


def names(role: str | None = None) -> tuple[str, ...]:
    """Registered backends (of one role), in registration order."""
    return tuple(name for name, b in BACKENDS.items() if role is None or b.role == role)


def get(name: str, role: str | None = None) -> Backend:
    """The backend called `name` (of `role`, if given), or a RulebookError naming the candidates."""
    backend = BACKENDS.get(name)
    candidates = names(role)
    if backend is None:
        raise RulebookError(f"unknown backend `{name}`{did_you_mean(name, candidates)} (backends: "
                            f"{', '.join(candidates)})")
    if role is not None and backend.role != role:
        raise RulebookError(f"backend `{name}` is not a {role} ({backend.summary}); {role} backends: "
                            f"{', '.join(candidates)}")
    return backend


def scorer(name: str) -> tuple[Backend, Scorer]:
    """The scoring backend called `name`; a symbolic one is refused by name."""
    backend = get(name, "scorer")
    assert backend.scorer is not None  # every "scorer" entry has one
    return backend, backend.scorer


def names_with_threads() -> tuple[str, ...]:
    """The backends that take `threads` (fused)."""
    return tuple(n for n, b in BACKENDS.items() if b.threads)


def threaded() -> str:
    """`fused`: the backends that take `threads`, as an error message names them."""
    return ", ".join(f"`{n}`" for n in names_with_threads())

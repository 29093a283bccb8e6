"""Falsification: multi-step trajectories with adversarial objects, driven by the compiled controller.

hypothesis draws parameter values across their constraints (those not fixed by --param), an initial
state (ego speed up to 1.2 v_lim, 0 to 8 objects, in and out of the path, at gaps down to -5 m) and,
for every step, each
object's acceleration anywhere in [-a_brake_i, a_obj_max]; the controller sees ground truth. At every
step where a lemma's assumptions hold, its conclusion must hold; hypothesis shrinks a failure to a
minimal trajectory. z3 counterexamples are replayed first, as explicit examples.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from rulebook import ir
from rulebook.api import Rulebook
from rulebook.check.models import StepModel
from rulebook.check.replay import command_at, control_si, reads_time, stack_states, statement_holds, step_world
from rulebook.world import required_fields

A_OBJ_MAX = 2.0  # m/s^2, the largest acceleration an adversarial object uses
# m/s^2: the least braking rate of an adversarial object where the file has no `a_brake` parameter to
# anchor it to (the paper's a_brake,i >= a_brake); with one, objects brake at a_brake..2.5 a_brake
A_OBJ_BRAKE_WITHOUT_PARAM = 3.0


@dataclass(frozen=True)
class Falsification:
    trajectories: int
    steps: int
    steps_checked: int  # steps at which the assumptions held
    failure: dict | None  # the shrunk failing trajectory


MAX_OBJECTS = 8  # objects per trajectory: 0 to 8, in and out of the path, some already past the ego's front


def _trajectory(draw, book: Rulebook, steps: int):
    p = book.params
    v_lim = p.get("v_lim", 15.0)
    m = draw(st.integers(0, MAX_OBJECTS))
    ego_v = draw(st.floats(0, 1.2 * v_lim, allow_nan=False))
    objects = []
    for _ in range(m):
        vehicle = draw(st.booleans())
        least = p.get("a_brake", A_OBJ_BRAKE_WITHOUT_PARAM)
        a_brake_i = draw(st.floats(least, 2.5 * least))
        objects.append({
            "d": draw(st.floats(-5, 80)), "v": draw(st.floats(0, v_lim)) if vehicle else 0.0,
            "a_brake": a_brake_i, "vehicle": vehicle, "in_path": draw(st.booleans()),
        })
    accs = draw(st.lists(st.lists(st.floats(-1.0, 1.0), min_size=m, max_size=m), min_size=steps, max_size=steps))
    return ego_v, objects, accs


def _parameters(draw, program: ir.Program, defaults: Mapping[str, float]) -> dict[str, float]:
    """Parameter values across their constraints: each default scaled by 1/4..4 (0 stays 0 or moves to
    a small value), kept only if every `where` constraint holds; else the defaults."""
    from rulebook.api import resolve_params
    from rulebook.errors import RulebookError

    values = {}
    for name, d in defaults.items():
        scale = draw(st.sampled_from((0.25, 0.5, 1.0, 1.0, 2.0, 4.0)))
        values[name] = d * scale if d != 0 else draw(st.sampled_from((0.0, 0.0, 0.5)))
    try:
        return resolve_params(program, values)
    except RulebookError:
        return dict(defaults)


def run_trajectory(book: Rulebook, step_prog: ir.Program, lemma: ir.LemmaIR, step: StepModel, ego_v: float,
                   objects: list[dict], accs: list[list[float]]) -> tuple[int, dict | None]:
    """(steps where the assumptions held, the first failing step or None)."""
    x = {"ego.v": np.array([ego_v]), "ego.a": np.zeros(1)}
    for key in ("d", "v", "a_brake"):
        x[f"obj.{key}"] = np.array([[o[key] for o in objects]], dtype=float)
    for key in ("vehicle", "in_path"):
        x[f"obj.{key}"] = np.array([[o[key] for o in objects]], dtype=bool)
    x["obj.valid"] = np.ones((1, len(objects)), dtype=bool)
    schema = required_fields(book.program)
    x = {k: v for k, v in x.items() if k in schema}
    for f in book.program.ego:  # the fields falsification does not draw: 0 (false, the first member)
        x.setdefault(f"ego.{f.name}", np.zeros(1, dtype=bool if isinstance(f.ty, ir.BoolT) else float))
    for f in book.program.objects:
        x.setdefault(f"obj.{f.name}", np.zeros((1, len(objects)), dtype=bool if isinstance(f.ty, ir.BoolT) else
                                               (int if isinstance(f.ty, ir.EnumT) else float)))
    # each object brakes at its own drawn a_brake_i, whether or not the file declares obj.a_brake
    a_brake = np.array([[o["a_brake"] for o in objects]], dtype=float)
    x["ego.a"] = control_si(book, x, lemma.controller)
    checked = 0
    if lemma.kind == "invariant":  # a realization from `init`: INV and every rule 0 in each of its states
        start = replace(lemma, kind="lemma", show=lemma.init)
        held, fine = statement_holds(step_prog, start, book.params, x, x, np.zeros((1, len(objects))), step)
        if not (held[0] and fine[0]):
            return 0, None  # not a state the invariant speaks of
        lemma = obligation_each_state(lemma, book.program)
    # a lemma or file that reads earlier states (prev) is judged over the trajectory as one realization
    over_time = reads_time(book.program, lemma)
    temporal_controller = over_time and any(
        isinstance(n, ir.TEMPORAL_KINDS) for c in book.program.controllers if c.name == lemma.controller
        for n in ir.walk_with_defs(c.body, book.program))
    rows: list[tuple[dict, dict, np.ndarray]] = []  # (x_t, x_t+dt, the objects' accelerations)
    for t, u in enumerate(accs):
        # u in [-1, 1] -> acceleration in [-a_brake_i, A_OBJ_MAX]; pedestrians stay where they are
        acc = np.where(np.asarray(u)[None] < 0, np.asarray(u)[None] * a_brake, np.asarray(u)[None] * A_OBJ_MAX)
        if "obj.vehicle" in x:
            acc = np.where(x["obj.vehicle"], acc, 0.0)
        nxt = step_world(book, x, acc, step, lemma.controller)
        if over_time:
            if temporal_controller:
                nxt["ego.a"] = command_at(book, [*(r[0] for r in rows), x, nxt], lemma.controller, True)
            rows.append((x, nxt, acc))
            x = nxt
            continue
        held, fine = statement_holds(step_prog, lemma, book.params, x, nxt, acc, step)
        checked += int(held[0])
        if held[0] and not fine[0]:
            return checked, {"step": t, "x_t": _plain(x), "x_t+dt": _plain(nxt), "acc": acc[0].tolist()}
        x = nxt
    if over_time and rows:
        held, fine = statement_holds(step_prog, lemma, book.params, stack_states([r[0] for r in rows]),
                                     stack_states([r[1] for r in rows]), np.concatenate([r[2] for r in rows]), step,
                                     realization=True)
        bad = np.flatnonzero(held & ~fine)
        if len(bad):
            t = int(bad[0])
            return int(held[:t + 1].sum()), {"step": t, "x_t": _plain(rows[t][0]), "x_t+dt": _plain(rows[t][1]),
                                             "acc": rows[t][2][0].tolist()}
        return int(held.sum()), None
    return checked, None


def obligation_each_state(lemma: ir.LemmaIR, program: ir.Program) -> ir.LemmaIR:
    """An invariant as what each state of a realization from `init` must meet: INV and every rule 0."""
    t, zero = ir.BoolT(), ir.Const(ir.FloatT(None), 0.0)
    assert lemma.show is not None
    show: ir.Node = lemma.show
    for r in program.rules:
        show = ir.Binary(t, "and", show, ir.Binary(t, "eq", ir.DefRef(r.body.ty, f"rule:{r.name}"), zero))
    return replace(lemma, kind="lemma", show=show)


def _plain(world: Mapping[str, np.ndarray]) -> dict:
    return {k: v[0].tolist() for k, v in world.items()}


def falsify(book: Rulebook, step_prog: ir.Program, lemma: ir.LemmaIR, step: StepModel, n: int,
            steps: int = 30, vary_params: bool = True, fixed: tuple[str, ...] = ()) -> Falsification:
    """N trajectories of `steps` steps (derandomized: the same file gives the same trajectories)."""
    stats = {"checked": 0}
    failures: list[dict] = []

    @settings(max_examples=n, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck), phases=[Phase.explicit, Phase.generate, Phase.shrink])
    @given(st.data())
    def trajectory(data):
        values = {**_parameters(data.draw, book.program, book.params), **{k: book.params[k] for k in fixed}} \
            if vary_params else book.params
        trial = book if values == book.params else Rulebook(book.program, values)
        ego_v, objects, accs = _trajectory(data.draw, trial, steps)
        checked, failure = run_trajectory(trial, step_prog, lemma, step, ego_v, objects, accs)
        if failure is not None:
            failure["params"] = values
        stats["checked"] += checked
        if failure is not None:
            failures.append(failure)
            raise AssertionError("lemma violated")

    try:
        trajectory()
    except AssertionError:
        return Falsification(n, steps, stats["checked"], failures[-1])
    return Falsification(n, steps, stats["checked"], None)

"""The step program: a rule program extended to speak of two states, x_t and x_{t+dt}.

Every ego and object field `f` gets a twin `next:f`; objects get `acc`, their acceleration during the
step; the ego and objects get `travel`, the distance each covers during the step (so that a lemma can
speak of one body's motion apart from the gap: next(o.d) = o.d + o.travel - ego.travel); every
definition `d` (rules as `rule:NAME`, controllers as `ctrl:NAME`) gets `next:d`, the same expression
over the `next:` fields. All backends evaluate it unchanged: numpy for replays and
falsification, z3 for proofs.
"""

from __future__ import annotations

from dataclasses import replace

from rulebook import ir
from rulebook.typecheck import ACCELERATION
from rulebook.units import LENGTH

STEP_FIELDS = ("d", "v")  # the object fields a one-step model changes; the others are carried over


def step_program(program: ir.Program) -> ir.Program:
    span = program.ego[0].span
    ego = tuple(program.ego) + tuple(replace(f, name=ir.NEXT + f.name) for f in program.ego)
    if not any(f.name == "travel" for f in program.ego):
        ego += (ir.FieldInfo("travel", ir.FloatT(LENGTH), span),)
    objects = list(program.objects)
    if not any(f.name == "acc" for f in objects):
        objects.append(ir.FieldInfo("acc", ir.FloatT(ACCELERATION), span))
    if not any(f.name == "travel" for f in objects):
        objects.append(ir.FieldInfo("travel", ir.FloatT(LENGTH), span))
    objects += [replace(f, name=ir.NEXT + f.name) for f in program.objects]
    objects.append(ir.FieldInfo(ir.NEXT + "valid", ir.BoolT(), program.ego[0].span))
    defs = tuple(program.defs) + tuple((ir.NEXT + n, ir.to_next(b)) for n, b in program.defs)
    return replace(program, ego=tuple(ego), objects=tuple(objects), defs=defs)

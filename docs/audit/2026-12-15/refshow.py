"""Evaluate a lemma's `show` (a statement about x_t alone) with the reference interpreter on one state.
usage: refshow.py FILE LEMMA 'ego-json' 'objects-json' [param=value ...]"""
import json
import sys

from rulebook.api import compile_file, resolve_params
from rulebook.backends.reference import Interpreter, State
from rulebook.check.program import step_program

f, name, ego, objs = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), json.loads(sys.argv[4])
over = {k: float(v) for k, v in (a.split('=') for a in sys.argv[5:])}
p = step_program(compile_file(f))
vals = resolve_params(p, over)
lemma = next(l for l in p.lemmas if l.name == name)
for o in objs: o.setdefault('valid', True)
it = Interpreter(p, vals)
st = State(ego, objs)
env = {"o1": objs[0]} if lemma.for_var else {}  # the generic member: object 0
for label, a in lemma.assumptions: print("assume", label, it.eval(a, st, env))
print("show", it.eval(lemma.show, st, env))

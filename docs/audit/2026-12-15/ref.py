"""Evaluate rules / controller / a def of a rule file on one state with the reference interpreter.
usage: ref.py FILE 'ego-json' 'objects-json' [param=value ...]"""
import json
import sys

sys.path.insert(0, sys.argv.pop(1)) if sys.argv[1].startswith('/work/wt/audit') else None
from rulebook.api import compile_file, resolve_params
from rulebook.backends.reference import Interpreter, State

f, ego, objs = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
over = dict(a.split('=') for a in sys.argv[4:])
p = compile_file(f)
vals = resolve_params(p, {k: float(v) for k, v in over.items()})
it = Interpreter(p, vals)
for o in objs: o.setdefault('valid', True)
st = State(ego, objs)
print('params', vals)
for r in p.rules: print('rule', r.name, it.eval(r.body, st))
for c in p.controllers: print('ctrl', c.name, it.eval(c.body, st))
for n, b in p.defs:
    if not n.startswith(('rule:', 'ctrl:')) :
        try: print('def', n, it.eval(b, st))
        except Exception as e: print('def', n, 'ERR', type(e).__name__, e)

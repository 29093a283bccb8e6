# `rulebook lint proofs/audit/lint_window.rb`: negative only at a state whose window [0.1 s, 1 s] holds a
# speed in (3.14159, 3.1416) m/s (the reference scorer: t = [0, 0.1], ego.v = [3.1416 - 5e-6, 0]: -1 at t =
# 0.1). Lint's seeded probe misses it; before the audit, z3's candidate replayed on one state without time.t
# raised `a duration needs the step of the world's time.t`, with no file:line:col. Now: not proved, at 7:1.
param dt = 0.1 s where dt > 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m } }
rule narrow = if once[0.1 [s], 1 [s]](ego.v > 3.14159 [m/s] and ego.v < 3.1416 [m/s]) then -1 else 0

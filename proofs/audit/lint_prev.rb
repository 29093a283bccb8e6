# `rulebook lint proofs/audit/lint_prev.rb`: every rule below is negative at some state of some realization
# (the comment gives one); lint must never print ok for them (exit 2 with a counterexample, or unproved).
param dt = 0.1 s where dt > 0
param vneg = -1.0 m/s where vneg < 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s  in_path: bool } }
set O = objects where o.in_path
# first state: prev gives vneg = -1 m/s: -1
rule first_x0 = max(0, prev(max(0 [m/s], ego.v), vneg)) / 1 [m/s] + prev(max(0 [m/s], ego.v), vneg) / 1 [m/s]
# v = [2, 1]: 1 - 2 = -1 at the second state
rule drop = (max(0 [m/s], ego.v) - prev(max(0 [m/s], ego.v))) / 1 [m/s]
# v = [0, 5, 5]: prev(prev(v)) = 0 at the third state, 0 - 5 = ... the rule is prev(prev(v)) - prev(v)
rule nested = (prev(prev(max(0 [m/s], ego.v))) - prev(max(0 [m/s], ego.v))) / 1 [m/s]
# v = [0, 1]: prev(v > 0.5) false at the second state: -1
rule cond = if prev(ego.v > 0.5 [m/s]) then 1 else -1
# one object in the lane, d = [3, 1]: 1 - 3 = -2 at the second state
rule gap = sum(max(0 [m], o.d) - prev(max(0 [m], o.d)) for o in O) / 1 [m]
# one object, present at both states, in_path [false, true]: -1 at the second (the same object, another lane)
rule lane = sum(if prev(o.in_path) then 0 else -1 for o in O)

# `rulebook lint proofs/audit/lint_prev_ok.rb`: rules with prev that are >= 0 at every state (lint: ok).
param dt = 0.1 s where dt > 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s  in_path: bool } }
set O = objects where o.in_path
rule rise = max(0 [m/s], ego.v - prev(ego.v)) / 1 [m/s]
rule square = ((ego.v - prev(prev(ego.v))) / 1 [m/s])^2
rule held = prev(max(0 [m/s], ego.v), 0 [m/s]) / 1 [m/s]
rule objs = sum(prev(max(0 [m], o.d), 0 [m]) for o in O) / 1 [m]
rule cond = if prev(ego.v > 0.5 [m/s]) then 1 else 0

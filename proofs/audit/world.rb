# A one-object world for the audit of `rulebook check` over earlier states (prev, past windows):
# `brake` never accelerates, `go` always accelerates (1 m/s^2), `hyst` keeps braking once it braked
# (it reads prev: at the first state prev(ego.a, 0) is 0, so it never starts braking).
param a_brake = 3.0 m/s^2 where a_brake > 0
param dt = 0.1 s where dt > 0
param dneg "a gap before the first state" = -1.0 m where dneg < 0
param x0v = 5.0 m/s where x0v > 0
param vneg "a speed no state has (ego.v >= 0): prev(ego.v, vneg) >= 0 says a state before exists" = -1.0 m/s where vneg < 0
world { ego { v: float m/s  a: float m/s^2 } object { d: float m  v: float m/s  in_path: bool } }
set O = objects where o.in_path
def nearest "the gap to the nearest object in the lane (+inf when O is empty)" = min(o.d for o in O)
def total_gap "the sum of the gaps in the lane (0 when O is empty)" = sum(o.d for o in O)
rule speedup "the ego sped up over the last step" = max(0, ego.v - prev(ego.v)) / 1 [m/s]
controller brake = if any(o.d < 30 [m] for o in O) then -a_brake else 0
controller go = 1 [m/s^2]
controller hyst = if prev(ego.a, 0 [m/s^2]) < 0 [m/s^2] then -a_brake else 1 [m/s^2]

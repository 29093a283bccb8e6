# a minimal world for attacks: what the one-step model needs, and nothing of the paper
param dt "control period" = 0.1 s where dt > 0
param v_lim "limit" = 10 m/s where v_lim > 0
world {
  ego { v: float m/s  a: float m/s^2 }
  object { d: float m  v: float m/s  a_brake: float m/s^2  in_path: bool }
}
set O = objects where o.in_path
rule brake_on_empty = if empty(O) then max(0, -ego.a) else 0
rule fast = max(0, ego.v - v_lim)
controller c = if empty(O) then -1 [m/s^2] else 0 [m/s^2]
rulebook b { brake_on_empty > fast }

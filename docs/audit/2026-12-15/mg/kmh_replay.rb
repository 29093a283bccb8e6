# merged i11+i12: a km/h world. z3's counterexample is in SI; its replay is read as km/h again.
param dt = 0.1 s where dt > 0
world {
  ego { v: float km/h  a: float m/s^2 }
  object { d: float m  v: float km/h }
}
set O = objects
rule r = 0
controller c = if ego.v > 10 [m/s] then -1 [m/s^2] else 1 [m/s^2]
rulebook b { r }
# false: at 20 m/s (72 km/h) the controller brakes
lemma accelerates_at_72 { assume ego.v == 20 [m/s]  show ego.a > 0 [m/s^2] }

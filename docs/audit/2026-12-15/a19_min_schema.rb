param dt = 0.1 s where dt > 0
world {
  ego { v: float m/s  a: float m/s^2 }
  object { d: float m  v: float m/s }
}
set O = objects
rule r = max(0, 0 [m] - min(o.d for o in O) * 0)
controller c = 0 [m/s^2]
rulebook b { r }
lemma l { for o in O  assume o.v == 0 [m/s] and o.acc == 0 [m/s^2]  show next(o.d) <= o.d }

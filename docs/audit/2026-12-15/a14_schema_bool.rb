param dt = 0.1 s where dt > 0
world {
  ego { v: bool  a: float m/s^2 }
  object { d: float m  v: float m/s }
}
set O = objects
rule r = 0
controller c = 0 [m/s^2]
rulebook b { r }
lemma l { show next(ego.v) }

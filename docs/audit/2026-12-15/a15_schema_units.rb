param dt = 0.1 s where dt > 0
world {
  ego { v: float m  a: float m/s^2 }
  object { d: float s  v: float m/s }
}
set O = objects
rule r = 0
controller c = 0 [m/s^2]
rulebook b { r }
# ego.v declared as a length, object.d as a time: the one-step model still moves them as speed and gap
lemma l { assume ego.v == 10 [m]  show next(ego.v) == 10 [m] }

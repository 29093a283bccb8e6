param dt = 0.1 s where dt > 0
param k = 1 where k > 2 and k < 2
world {
  ego { v: float m/s  a: float m/s^2 }
  object { d: float m  v: float m/s }
}
set O = objects
rule r = 0
controller c = 0 [m/s^2]
rulebook b { r }
lemma l { show ego.v > 1000 [m/s] }

# a world in km/h, checked: the z3 model is SI, the replay's world goes through validate_world again
param dt = 0.1 s where dt > 0
param v_lim = 50 km/h where v_lim > 0
world {
  ego { v: float km/h  a: float m/s^2 }
  object { d: float m  v: float km/h }
}
set O = objects
rule fast = max(0, ego.v - v_lim)
controller c = 1 [m/s^2]
rulebook b { fast }
# false: from 49 km/h (13.61 m/s), +1 m/s^2 for 0.1 s gives 13.71 m/s = 49.36 km/h <= 50 km/h (true!) -- so use 13.88 m/s
lemma stays_below { assume ego.v <= v_lim  show next(ego.v) <= v_lim }
lemma fast_zero { assume ego.v <= 49.9 [km/h]  show fast == 0 }

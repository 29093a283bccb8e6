param dt = 0.1 s where dt > 0
world {
  ego { v: float m/s  a: float m/s^2  x: float m }
  object { d: float m  v: float m/s  lat: float m  lat_v: float m/s }
}
set O = objects where abs(o.lat) < 1.5 [m]
rule r = 0
controller c = 0 [m/s^2]
rulebook b { r }
# the ego's position x and an object's lateral position do not move in the one-step model: silently frozen
lemma ego_never_moves { assume ego.v == 10 [m/s]  show next(ego.x) == ego.x }
lemma stays_in_lane { for o in O  assume o.lat_v == 100 [m/s]  show next(abs(o.lat) < 1.5 [m]) }

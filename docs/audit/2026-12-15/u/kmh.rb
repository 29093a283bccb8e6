param v_lim = 50 km/h where v_lim > 0
world {
  ego { v: float km/h  a: float m/s^2  heading: float deg  t_green: float min }
  object { d: float km  v: float km/h }
}
set O = objects
rule over_limit = max(0, ego.v - v_lim)
rule turn = if abs(ego.heading) > 30 then 1 else 0
rule wait = max(0, ego.t_green - 1 [min])
rule gap = sum(max(0, 100 [m] - o.d) for o in O)
rulebook b { over_limit > turn > wait > gap }

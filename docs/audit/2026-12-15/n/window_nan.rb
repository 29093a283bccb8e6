# an empty road (min = inf, inf - inf = NaN, NaN != 0) with ego.v in a narrow window: -1.
# Real arithmetic says min - min = 0; the seeded probe of small worlds misses the window.
world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule r = if ego.v > 3.14159 and ego.v < 3.1416 and min(o.d for o in O) - min(o.d for o in O) != 0 then -1 else 0
rulebook b { r }

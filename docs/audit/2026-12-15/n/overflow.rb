world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# v*v = inf at 1e200: inf - inf = NaN; comparisons false -> -1
rule r = if ego.v * ego.v - ego.v * ego.v >= 0 then 0 else -1
rulebook b { r }

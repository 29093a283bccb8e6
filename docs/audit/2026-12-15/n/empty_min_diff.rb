world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# empty road: min - min = inf - inf = NaN; NaN == 0 is false -> -1
rule r = if min(o.d for o in O) - min(o.d for o in O) == 0 then 0 else -1
rulebook b { r }

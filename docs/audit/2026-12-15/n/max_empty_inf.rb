world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# empty max = -inf: -inf * 0 = NaN
rule r = if max(o.d for o in O) * 0 == 0 then 0 else -1
rulebook b { r }

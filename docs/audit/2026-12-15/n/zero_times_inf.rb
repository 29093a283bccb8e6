world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# 0 * inf = NaN; NaN == 0 false -> -1
rule r = if 0 * inf == 0 then 0 else -1
rulebook b { r }

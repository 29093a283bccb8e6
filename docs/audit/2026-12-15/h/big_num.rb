world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule r = max(0, ego.v - 1e999)
rulebook b { r }

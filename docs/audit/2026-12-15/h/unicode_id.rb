world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule rè = max(0, ego.v)
rulebook b { rè }

world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule r = -0 * ego.v
rulebook b { r }

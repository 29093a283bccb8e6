world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule r = 1e-400 / 1e-400
rulebook b { r }

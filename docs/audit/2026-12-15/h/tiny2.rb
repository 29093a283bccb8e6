world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule r = max(0, 1 / 1e-400)
rulebook b { r }

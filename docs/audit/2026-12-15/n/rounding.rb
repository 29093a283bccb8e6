world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# (1e16 + 1) - 1e16 - 1 = -1 in IEEE, 0 in reals
rule r = (ego.v + 1) - ego.v - 1
rulebook b { r }

# the proof takes the parameter symbolic (a finite real); its default is inf, which `L > 0` allows
param L = 1 where L > 0
world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule r = if L - L == 0 then 0 else -1
rulebook b { r }

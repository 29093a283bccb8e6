world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# x^0.5 of a negative is NaN in the language (reference math.pow), z3 takes it as sqrt >= 0
rule r = if (ego.v - 1) ^ 0.5 >= 0 then 0 else -1
rulebook b { r }

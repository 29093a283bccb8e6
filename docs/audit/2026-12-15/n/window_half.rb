# x^0.5 of a negative is NaN in the language; z3 reads it as sqrt (0). Negative only in a narrow window.
world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule r = if ego.v > 3.14159 and ego.v < 3.1416 and not ((ego.w - 2.5) ^ 0.5 >= 0) then -1 else 0
rulebook b { r }

world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# sqrt(x)^2 - x: 0 for x >= 0, -x > 0 for x < 0; rounding: sqrt(2)^2 - 2 = 4.4e-16 ok; sqrt(3)^2-3 = -4.4e-16
rule r = max(0, ego.v) - sqrt(max(0, ego.v))^2 + 0 * ego.w
rulebook b { r }

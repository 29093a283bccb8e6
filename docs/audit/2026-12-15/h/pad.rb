world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
rule s = max(0, sum(o.d for o in O))
rule m = max(0, min(o.d for o in O) - 100)
rule c = count(O)
rule a = if all(o.d > 0 for o in O) then 1 else 0
rule p = max(0, sum(o.d ^ 2 / (o.d + 1) for o in O))
rulebook b { s > m > c > a > p }

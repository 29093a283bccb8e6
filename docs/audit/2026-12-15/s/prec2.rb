world {
  ego { v: float 1  w: float 1  b: bool  c: bool }
  object { d: float 1 }
}
set O = objects
rule r1 = max(0, -(ego.v + ego.w) ^ 2 + 5)
rule r2 = max(0, (ego.v - ego.w) ^ 2)
rule r3 = if not (ego.b and ego.c) then 1 else 0
rule r4 = if not ego.b or ego.c then 1 else 0
rule r5 = if ego.b == (ego.v > ego.w) then 1 else 0
rule r6 = max(0, ego.v - (-ego.w) ^ 2)
rule r7 = max(0, (ego.v ^ 2) ^ 0.5)
rule r8 = max(0, 1 - ego.v / (ego.w * 2))
rule r9 = max(0, 1 - ego.v / ego.w * 2)
rule r10 = max(0, (1 + (if ego.b then 2 else 3)) * ego.v)
rule r11 = max(0, 2 ^ -ego.v)
rule r12 = max(0, -2 ^ 2 + ego.v)
rule r13 = if ego.b != ego.c then 1 else 0
rule r14 = max(0, min(o.d for o in O if o.d > 1) - 2)
rule r15 = if all(o.d > 0 for o in O if o.d != 3) then 1 else 0
rule r16 = max(0, ego.v - ego.w - (ego.v - ego.w))
rulebook b { r1 > r2 > r3 > r4 > r5 > r6 > r7 > r8 > r9 > r10 > r11 > r12 > r13 > r14 > r15 > r16 }

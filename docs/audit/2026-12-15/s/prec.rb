param k = 2 where k > 0
world {
  ego { v: float 1  w: float 1  b: bool }
  object { d: float 1  v: float 1  kind: enum(car, truck) }
}
set O = objects
set T = p in O where p.kind == "truck"
def g(o) = sum(o.d * p.d for p in O)
rule neg_pow = max(0, -ego.v ^ 2 + 10)
rule sub_chain = max(0, ego.v - (ego.w - 1) - 1)
rule div_chain = max(0, ego.v / ego.w / 2)
rule pow_chain = max(0, 2 ^ 3 ^ 2 - ego.v)
rule neg_base = max(0, (-ego.v) ^ 2 - 1)
rule pow_neg_exp = max(0, ego.w ^ -1)
rule capture = max(0, sum(g(p) for p in O))
rule not_and = if not ego.b and ego.v > 1 then 1 else 0
rule filt = count(T)
rule nested_filter = sum(count(q.d > p.d for q in T) for p in O)
rule unary_minus_sub = max(0, ego.v - -ego.w)
rule mixed = max(0, ego.v - ego.w * -ego.v)
rule neg_div = max(0, -ego.v / -ego.w)
rule mod_elif = if ego.v > 2 then 1 elif ego.v > 1 then 2 elif ego.b then 3 else 0
rule clipx = clip(ego.v, 1, 0)
rule sqrtneg = sqrt(ego.v - ego.w)
rule abs_sub = abs(ego.v - ego.w) - abs(ego.v) + abs(ego.v)
rulebook b { neg_pow > sub_chain > div_chain > pow_chain > neg_base > pow_neg_exp > capture > not_and > filt > nested_filter > unary_minus_sub > mixed > neg_div > mod_elif > clipx > sqrtneg > abs_sub }

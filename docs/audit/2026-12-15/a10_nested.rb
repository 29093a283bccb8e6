include "w.rb"
# a controller whose first `if` is inside an aggregate, and nested aggregates in a controller
controller agg_if = min(if p.d > 5 [m] then 1 [m/s^2] else -1 [m/s^2] for p in O)
controller nested = min(min(abs(p.d - q.d) for q in O) for p in O) * 1 [1/s^2]
lemma agg_if_bound { using agg_if  for o in O  show ego.a <= 1 [m/s^2] }
lemma agg_if_false { using agg_if  for o in O  show ego.a >= 0 [m/s^2] }
lemma nested_false { using nested  for o in O  show next(ego.v) <= ego.v }
lemma nested_next { for o in O  show next(min(min(abs(p.d - q.d) for q in O) for p in O)) >= 0 [m] }
lemma nested3 { show min(min(min(abs(p.d - q.d) + abs(q.d - s.d) for s in O) for q in O) for p in O) >= 0 [m] }

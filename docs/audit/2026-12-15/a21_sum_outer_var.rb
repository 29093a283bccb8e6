include "w.rb"
lemma outer_in_sum { for o in O  show sum(max(0 [m], p.d - o.d) for p in O) >= 0 [m] }
lemma outer_in_sum_false { for o in O  show sum(p.d - o.d for p in O) >= 0 [m] }
lemma nested_sum_def { show sum(sum(max(0 [m], p.d - q.d) for p in O) for q in O) >= 0 [m] }

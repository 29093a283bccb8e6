include "w.rb"
lemma nested_sum_def { show sum(sum(max(0 [m], p.d - q.d) for p in O) for q in O) >= 0 [m] }

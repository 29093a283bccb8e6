include "w.rb"
lemma outer_in_sum_false { for o in O  show sum(p.d - o.d for p in O) >= 0 [m] }

include "w.rb"
lemma outer_in_sum { for o in O  show sum(max(0 [m], p.d - o.d) for p in O) >= 0 [m] }

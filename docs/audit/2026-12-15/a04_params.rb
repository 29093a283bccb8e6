include "w.rb"
lemma dt_positive { show dt > 0 [s] }
lemma vlim_finite { show v_lim < 1e300 [m/s] }

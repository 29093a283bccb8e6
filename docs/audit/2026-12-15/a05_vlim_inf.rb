include "w.rb"
# proved with v_lim symbolic, yet v_lim = inf satisfies `v_lim > 0` and --param v_lim=inf is accepted
lemma vlim_minus_itself { show v_lim - v_lim == 0 [m/s] }

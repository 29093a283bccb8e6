include "w.rb"
# init contradicts the always-fact ego.v >= 0: "zero violation along every realization" of no realization
invariant never_starts { init ego.v < 0 [m/s]  show ego.v < 0 [m/s] }
# an assumption contradicting ground-truth perception (the controller c never commands 5 m/s^2)
lemma impossible_command { assume ego.a == 5 [m/s^2]  show next(ego.v) > 1000 [m/s] }

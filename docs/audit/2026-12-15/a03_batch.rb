include "w.rb"
controller zero = 0 [m/s^2]
# A: a `for` lemma says nothing of the empty set (vacuous), yet reads "any number of objects"
lemma for_vacuous { for o in O  show brake_on_empty == 0 }
# B: x^0.5 of a negative is NaN in the language (reference _pow), z3 encodes it as sqrt (0)
lemma half_power { show ego.v * 1 [s/m] >= 100 or (ego.v * 1 [s/m] - 100) ^ 0.5 == 0 }
# C: overflow: v*v = inf at v = 1e200, inf - inf = nan
lemma overflow { show ego.v * ego.v - ego.v * ego.v == 0 [m^2/s^2] }
# D: rounding: (1e16 + 1) - 1e16 = 0
lemma rounding { show (ego.v + 1 [m/s]) - ego.v == 1 [m/s] }
# F: contradictory assumptions (ego.v >= 0 always)
lemma from_false { assume ego.v < 0 [m/s]  show ego.v > 1000 [m/s] }
# F2: contradictory parameter assumption
lemma from_false_param { assume dt < 0 [s]  show v_lim < 0 [m/s] }

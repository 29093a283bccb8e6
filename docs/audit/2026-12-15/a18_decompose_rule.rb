include "../audit11/rules/paper.rb"
# FALSE, yet proved: a `for o in O` lemma with an assumption about o and a conclusion about a sum rule
# is decomposed to o's own term of the sum; another member of O (which need not meet the assumption)
# is forgotten. Counterexample: two objects in the path, o at d = 1 m, another at d = -1 m, ego.v = 1.
lemma one_far_no_collision { for o in O  assume o.d >= eps  show collision == 0 }
# the same with r2: o is clear, a second object is not
lemma one_clear_all_clear { for o in O  assume o.a_brake >= a_brake and o.d >= c(o)  show clearance == 0 }

# prev of definitions that read an aggregate over objects, prev inside a `for o in O` lemma.
include "world.rb"

lemma f_prev_nearest "wrong: an object may have moved away (arbitrary acceleration)" expect counterexample {
  show prev(nearest) >= nearest
}
lemma f_prev_nearest_rest "wrong: an object nearer than all now may have left O (true only under the same-objects history)" expect counterexample {
  assume all(o.v == 0 [m/s] and prev(o.v, 0 [m/s]) == 0 [m/s] for o in O)
  assume not empty(O)
  show prev(nearest) >= nearest
}
lemma f_prev_total "wrong: the gaps' sum may have shrunk or grown" expect counterexample {
  show prev(total_gap) <= total_gap
}
lemma f_prev_empty "wrong: prev(empty(O)) needs O empty a step ago; with the same objects, it is the lane's" expect counterexample {
  assume not empty(O)
  show prev(empty(O))
}
lemma f_prev_empty_left "wrong: an object may have left O during the last step (before, proved under the same-objects history)" expect counterexample {
  assume empty(O)
  show prev(empty(O))
}
lemma f_obj_prev_c "wrong: the object was nearer than 1 m a step ago only if ..." expect counterexample {
  for o in O
  show prev(o.d > 1 [m])
}
lemma f_obj_x0 "wrong at the first state: prev(o.d, 0) is 0 there" expect counterexample {
  for o in O
  assume o.d > 1 [m]
  show prev(o.d, 0 [m]) > 0 [m]
}
lemma t_obj_rest "true: at rest now and a step ago, brake: the gap did not grow" {
  for o in O
  assume o.v == 0 [m/s] and prev(o.v, 0 [m/s]) == 0 [m/s]
  show o.d <= prev(o.d)
}
# The checker's record: "the same objects at every state", "every other field held". The scorers'
# realizations can have an object that enters O (a cut-in: in_path false, then true) or that appears (a
# new id). Both lemmas below are PROVED, and both are false of such realizations, as the reference scorer
# computes them (tests/rulebook/test_soundness_temporal.py): t = [0, 0.1], ego at rest, object 0 at 10 m
# with in_path [false, true]: prev(o.in_path) is false at t = 0.1; object 0 absent at t = 0 and present at
# 5 m, at rest, at t = 0.1: prev(o.d, dneg) is dneg = -1 m < 5 m. A gap of the documented assumption.
lemma f_lane_kept_cutin "wrong: a cut-in (was proved under 'the same objects, every other field held')" expect counterexample {
  for o in O
  show prev(o.in_path)
}
lemma f_appeared "wrong: o may appear at x_t, where prev gives x0 = dneg (was proved under 'the same objects')" expect counterexample {
  for o in O
  assume prev(ego.v, vneg) >= 0 [m/s]
  assume o.d > 0 [m] and o.v == 0 [m/s] and prev(o.v, 0 [m/s]) == 0 [m/s]
  show prev(o.d, dneg) >= o.d
}
lemma f_agg_eq "wrong: the nearest gap changed" expect counterexample {
  show prev(nearest) == nearest
}
lemma f_agg_any "wrong: an object nearer than 1 m now may have been further a step ago" expect counterexample {
  assume any(o.d < 1 [m] for o in O)
  show prev(any(o.d < 1 [m] for o in O))
}
lemma f_agg_rest "wrong: nothing moved, but O may have changed (true only under the same-objects history)" expect counterexample {
  assume all(o.v == 0 [m/s] and prev(o.v, 0 [m/s]) == 0 [m/s] for o in O)
  assume ego.v == 0 [m/s] and prev(ego.v, 0 [m/s]) == 0 [m/s]
  assume not empty(O)
  show prev(nearest) == nearest
}
# Verdict unknown (a proof needs the count of the same objects at two states: the abstraction does not give it).
# Were it proved, it would be false of a realization where an object enters O (see lane_kept_cutin).
lemma same_count "under the same objects the count of O is the same a step ago" {
  show prev(count(O)) == count(O)
}
lemma f_member_vs_min_cutin "wrong: o may not have been in O a step ago (true only under the same-objects history)" expect counterexample {
  for o in O
  show prev(o.d) >= prev(nearest)
}
lemma f_member_vs_min "wrong: another object may have been nearer" expect counterexample {
  for o in O
  show prev(o.d) <= prev(nearest)
}
lemma f_prev_undefined "wrong where the earlier speed is 0: 1 / 0 is inf, and 0 * inf is nan" expect counterexample {
  show prev(ego.v * (1 [m/s] / ego.v)) == prev(1 [m/s])
}

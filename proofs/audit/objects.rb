# prev of definitions that read an aggregate over objects, prev inside a `for o in O` lemma.
include "world.rb"

lemma f_prev_nearest "wrong: an object may have moved away (arbitrary acceleration)" expect counterexample {
  show prev(nearest) >= nearest
}
lemma t_prev_nearest_rest "true: every object in the lane at rest now and a step ago, the ego moving forward" {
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
lemma t_prev_empty_first "true: prev(c) is true at the first state, and O is the same set a step ago" {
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
# new id): the reference gives prev(o.in_path) false at the cut-in's state. See the audit report.
lemma lane_kept_cutin "proved under 'the same objects, every other field held'; false of a cut-in realization" {
  for o in O
  show prev(o.in_path)
}
lemma appeared "proved under 'the same objects'; false of a realization where o appears at x_t (prev gives x0 = dneg)" {
  for o in O
  assume prev(ego.v, vneg) >= 0 [m/s]
  assume o.d > 0 [m] and o.v == 0 [m/s] and prev(o.v, 0 [m/s]) == 0 [m/s]
  show prev(o.d, dneg) >= o.d
}

# A set whose filter reads prev, and a cite across sets: the inclusion S1 ⊆ O must hold at every state,
# the first included (prev(c) is true there, so S1 holds every object at the first state).
include "world.rb"

set S1 "objects in the lane a step ago (every object at the first state)" = objects where prev(o.in_path)
set closer "in the lane and nearer than a step ago" = objects where o.in_path and o.d < prev(o.d)

lemma t_in_lane "true: a member of O is in the lane" {
  for o in O
  show o.in_path
}
lemma f_s1_in_lane "wrong at the first state: S1 is every object there" expect counterexample {
  for o in S1
  show o.in_path
}
# Refused by name, correctly (exit 2): `for o in S1  cite t_in_lane  show o.in_path` gives
#   sets.rb:18:8: `f_s1_cite` cannot cite `t_in_lane`: `t_in_lane` is proved for members of O, and a member
#   of S1 is not always one (the checker cannot prove S1 ⊆ O)
lemma t_closer "true: a member of closer is nearer than a step ago" {
  for o in closer
  show o.d < prev(o.d)
}
lemma t_closer_cite "true: closer ⊆ O, so t_in_lane applies" {
  for o in closer
  cite t_in_lane
  show o.in_path
}
lemma f_closer "wrong: a member of closer was not nearer a step ago" expect counterexample {
  for o in closer
  show prev(o.d) < o.d
}

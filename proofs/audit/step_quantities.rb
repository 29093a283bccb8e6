# prev of a step quantity: prev(o.acc) is the acceleration of the step into x_t (obj.prev1:acc), not o.acc
# (the step from x_t).
include "world.rb"

lemma f_acc_same "wrong: the two steps' accelerations are independent" expect counterexample {
  for o in O
  assume prev(ego.v, vneg) >= 0 [m/s]
  show prev(o.acc) == o.acc
}
lemma t_acc_steady "true: a speed held (and > 0) over the last step under exact: that step's acceleration was 0" {
  for o in O
  assume o.v > 0 [m/s] and o.v == prev(o.v)
  show prev(o.acc, 0 [m/s^2]) == 0 [m/s^2]
}

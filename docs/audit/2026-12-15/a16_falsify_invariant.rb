include "w.rb"
controller zero = 0 [m/s^2]
# true: a controller that never accelerates keeps a standing ego standing, and `fast` stays 0
invariant standing { using zero  init ego.v == 0 [m/s]  show ego.v == 0 [m/s] }

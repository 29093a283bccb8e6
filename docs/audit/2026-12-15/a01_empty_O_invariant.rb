include "w.rb"
# inv_for says "zero violation along every realization from init"; but when O is empty the controller
# brakes and brake_on_empty = 1 > 0 at x_0 (init holds: it speaks only of o).
invariant inv_for {
  for o in O
  init ego.v == 0 [m/s]
  show ego.v == 0 [m/s]
}

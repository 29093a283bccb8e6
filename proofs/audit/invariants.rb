# Invariants in a file whose rule reads prev (world.rb's `speedup`): init at the first state, induction
# over every n, INV => every rule is 0 at x_t (speedup reads the state before x_t).
include "world.rb"

invariant t_brake_no_speedup "true: brake never accelerates, so speedup is 0 at every state" {
  init ego.v <= 10 [m/s]
  show ego.v <= 10 [m/s]
}
invariant f_go_speedup "wrong: go speeds up, speedup > 0 at every state after the first" expect counterexample {
  using go
  init ego.v == 0 [m/s]
  show ego.v >= 0 [m/s]
}
invariant f_go_prev_inv "wrong: the invariant (a prev statement) holds, but speedup is positive" expect counterexample {
  using go
  init ego.v == 0 [m/s]
  show ego.v >= prev(ego.v)
}
# hyst never starts braking, but an invariant also claims every rule is 0: speedup is 0.1 at x_1 (bmc).
invariant f_hyst_accelerates "wrong as an invariant: hyst accelerates, so speedup > 0 after the first state" expect counterexample {
  using hyst
  init ego.v <= 10 [m/s]
  show ego.a > 0 [m/s^2]
}
invariant f_hyst_brakes "wrong: hyst never brakes" expect counterexample {
  using hyst
  init ego.v <= 10 [m/s]
  show ego.a < 0 [m/s^2]
}

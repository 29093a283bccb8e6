# A controller that reads prev or a window, at x_t+dt (its command there reads x_t and before).
include "world.rb"

controller wc "brakes if the ego was over 10 m/s within the last 0.2 s" =
  if once[0, 0.2 [s]](ego.v > 10 [m/s]) then -a_brake else 1 [m/s^2]

lemma t_hyst_keeps "true: hyst keeps braking once it braked" {
  using hyst
  assume ego.a < 0 [m/s^2]
  show next(ego.a) < 0 [m/s^2]
}
lemma t_hyst_keeps_going "true: hyst keeps accelerating" {
  using hyst
  assume ego.a > 0 [m/s^2]
  show next(ego.a) > 0 [m/s^2]
}
lemma f_hyst_switch "wrong: hyst does not switch to braking" expect counterexample {
  using hyst
  assume ego.a > 0 [m/s^2]
  show next(ego.a) < 0 [m/s^2]
}
lemma t_wc_now "true: over 10 m/s now, wc brakes" {
  using wc
  assume ego.v > 10 [m/s]
  show ego.a < 0 [m/s^2]
}
lemma f_wc_now "wrong: wc may brake for a speed 0.2 s ago" expect counterexample {
  using wc
  assume ego.v <= 10 [m/s]
  show ego.a > 0 [m/s^2]
}
# Refused by name (the whole file, exit 2) when added: `using wc  assume ego.v > 10 [m/s]  show next(ego.a) <
# 0 [m/s^2]` (true) gives: z3 backend: no rule for `once[0, 0.2]((next(ego.v) > 10))` at x_t+dt (a window at
# the next state is not encoded; the window at x_t is). Not proved: correct, if incomplete.

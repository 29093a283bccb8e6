# Nested prev, the 16-state history limit (MAX_HISTORY), a controller that reads prev, next(prev(x)).
include "world.rb"

param w = 0.6 s where w > 0

lemma t_next_prev2 "true: at x_t+dt, prev(prev(v)) is prev(v) at x_t (hold included)" {
  show next(prev(prev(ego.v))) == prev(ego.v)
}
lemma f_next_prev2 "wrong under go: at x_t+dt prev(prev(v)) is the state before x_t" expect counterexample {
  using go
  show next(prev(prev(ego.v))) == ego.v
}
lemma f_next_prev_c "wrong: next(prev(c)) is c at x_t" expect counterexample {
  show next(prev(ego.v > 1 [m/s]))
}
# 17 states back: past MAX_HISTORY, arbitrary; the statement is false (go: 1.7 m/s slower at n >= 17).
lemma f_deep_17 "wrong under go at n >= 17: 17 states back is not 16 states back" expect counterexample {
  using go
  show prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(ego.v))))))))))))))))) == prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(ego.v))))))))))))))))
}
# True (every state has ego.v >= 0, and hold gives a later state's speed), but needs state 17 constrained.
# Verdict unknown (correct: state 17 is arbitrary). Before the audit's replay fix it was a "confirmed"
# counterexample replayed from ego.v = -1 at 17 states back, a state outside the model's.
lemma t_deep_17 "true: 17 states back the speed was >= 0 (not provable past MAX_HISTORY: unknown is fine, a counterexample is not)" {
  using go
  show prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(prev(ego.v))))))))))))))))) >= 0 [m/s]
}
# hyst never brakes (at the first state prev(ego.a, 0) = 0, so it accelerates, and so at every later
# state): true, but only by induction over the whole realization: unknown or proved, never a counterexample.
lemma t_hyst_never_brakes "true: hyst accelerates at every state" {
  using hyst
  show ego.a > 0 [m/s^2]
}
lemma f_hyst_brakes "wrong: hyst never brakes" expect counterexample {
  using hyst
  show ego.a < 0 [m/s^2]
}
lemma t_hyst_step "true: hyst sped up over the last step (or it is the first state)" {
  using hyst
  assume prev(ego.a, 0 [m/s^2]) >= 0 [m/s^2]
  show ego.v >= prev(ego.v)
}
# Run with --param w=0.6 (without it the window is refused by name: its length in states is not fixed).
lemma t_window_param "true: no state has a negative speed, so none of the last w did" {
  using go
  show not once[0, w](ego.v < 0 [m/s])
}

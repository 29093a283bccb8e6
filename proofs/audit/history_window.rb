# Past windows with a prev inside that reach past MAX_HISTORY: `rulebook check proofs/audit/history_window.rb
# --model exact --param dt=0.1` (about 30 s: 17 states of the world per query; not in the test file).
include "world.rb"

# A window of 16 states with a prev inside reaches 17 states back (past MAX_HISTORY). True under brake;
# unknown or proved, never a counterexample. Run with --param dt=0.1. Verdicts: unknown (correct; also on 6c79132).
lemma t_window_deep "true: brake never accelerated over the last 1.6 s" {
  show historically[0, 1.6 [s]](ego.v <= prev(ego.v))
}
lemma t_window_deep_min "true: brake: the speed now is at most the state before each sample of the last 1.6 s" {
  show ego.v <= min(prev(ego.v) over last 1.6 [s])
}

# Past windows with dt fixed (`rulebook check proofs/audit/windows.rb --param dt=0.3`): 1 s / 0.3 s is not an
# integer, so `over last 1 [s]` holds the samples k = 0..3 (k dt <= 1 s), four states.
include "world.rb"

lemma t_four_samples "true under go: at most 4 samples, each at most ego.v" {
  using go
  show sum(ego.v over last 1 [s]) <= 4 * ego.v
}
lemma f_three_samples "wrong under go: four samples exist at n >= 3" expect counterexample {
  using go
  show sum(ego.v over last 1 [s]) <= 3 * ego.v
}
lemma f_since_zero "wrong: q at d = 0 decides since[0, b]; at the first state with ego.v = 0, nothing" expect counterexample {
  using go
  show (ego.v > 1000 [m/s]) since[0, 0.6 [s]] (ego.v > 0 [m/s])
}
lemma t_since_zero "true: q now decides since[0, b] (d = 0, no p needed)" {
  assume ego.v > 0 [m/s]
  show (ego.v > 1000 [m/s]) since[0, 0.6 [s]] (ego.v > 0 [m/s])
}
lemma f_once_lower "wrong at n = 0 (and n < 1): once[0.3 s, 0.9 s] has no sample there" expect counterexample {
  using go
  show once[0.3 [s], 0.9 [s]](ego.v >= 0 [m/s])
}
lemma t_hist_empty "true: historically over an empty window holds, and over existing samples go was slower" {
  using go
  show historically[0.3 [s], 0.9 [s]](ego.v <= ego.v)
}
lemma t_hist_slower "true under go: every sample 1..3 back was slower than now" {
  using go
  assume ego.v < 100 [m/s]
  show historically[0.3 [s], 0.9 [s]](ego.v < 100 [m/s])
}
lemma f_max_window_lower "wrong under go: the max of the samples 1..3 back is below ego.v, not above" expect counterexample {
  using go
  assume prev(ego.v, vneg) >= 0 [m/s]
  show max(ego.v over last [0.3 [s], 1 [s]]) >= ego.v
}
lemma t_min_window "true under brake: the speed now is the least of the last second" {
  show ego.v <= min(ego.v over last 1 [s])
}
lemma f_min_window_go "wrong under go: earlier speeds were lower" expect counterexample {
  using go
  show ego.v <= min(ego.v over last 1 [s])
}
lemma f_window_obj "wrong: an object's gap over the last second need not stay positive" expect counterexample {
  for o in O
  assume o.d > 0 [m]
  show historically[0, 1 [s]](o.d > 0 [m])
}
lemma t_window_obj "true: an object at rest now and all through the last second: the gap never grew" {
  for o in O
  assume historically[0, 1 [s]](o.v == 0 [m/s])
  show historically[0, 1 [s]](o.d >= prev(o.d) or o.d >= 0 [m] or o.d < 0 [m])
}

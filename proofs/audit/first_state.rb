# The first state (time.pos = 0) against later ones: prev(x) is x, prev(x, x0) is x0, prev(c) is true.
include "world.rb"

lemma f_prev_c_false_first "wrong: at the first state prev(c) is true, whatever c" expect counterexample {
  show not prev(ego.v > 1000 [m/s])
}
lemma f_prev_c "wrong: brake may have been slow a step ago only if the ego is slow" expect counterexample {
  show prev(ego.v > 1 [m/s])
}
lemma f_x0_param "wrong at the first state: prev gives x0v, ego.v may be slower" expect counterexample {
  show prev(ego.v, x0v) <= ego.v
}
lemma f_x0_inf "wrong at the first state: prev(ego.v, inf) is inf there" expect counterexample {
  show prev(ego.v, inf) < 1000 [m/s]
}
lemma t_x0_inf_later "true: a state before exists (prev(ego.v, vneg) >= 0) so prev(ego.v, inf) is finite" {
  assume prev(ego.v, vneg) >= 0 [m/s]
  assume ego.v < 100 [m/s]
  show prev(ego.v, inf) <= ego.v + a_brake * dt
}
lemma t_hold_first "true: with go, prev(ego.v) <= ego.v (hold at the first state, smaller later)" {
  using go
  show prev(ego.v) <= ego.v
}
lemma f_hold_strict "wrong at the first state: prev(ego.v) == ego.v there" expect counterexample {
  using go
  show prev(ego.v) < ego.v
}
lemma f_nested_first "wrong: three states back need not exist (hold), so the speed is the same" expect counterexample {
  using go
  show prev(prev(prev(ego.v))) < ego.v
}
lemma t_nested_dist "true under go: three steps back at most 0.3 m/s slower" {
  using go
  show ego.v - prev(prev(prev(ego.v))) <= 3 * 1 [m/s^2] * dt
}
lemma f_nested_dist "wrong under go: exactly 0.3 m/s slower needs n >= 3" expect counterexample {
  using go
  show ego.v - prev(prev(prev(ego.v))) >= 3 * 1 [m/s^2] * dt
}

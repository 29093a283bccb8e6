# prev over rules/paper.rb's CTRL (v_max: a min over O with a sqrt), under each one-step model.
include "../../rules/paper.rb"

lemma f_over_limit_hold "wrong at the first state: prev(ego.v) is ego.v there" expect counterexample {
  show prev(ego.v) <= v_lim or ego.v < prev(ego.v)
}
lemma t_over_limit_x0 "true: over the limit a step ago (a state before exists), the ego slowed down" {
  show prev(ego.v, 0 [m/s]) <= v_lim or ego.v < prev(ego.v, 0 [m/s])
}
lemma f_vmax_grew "wrong: v_max may shrink (an object braking hard)" expect counterexample {
  show v_max >= prev(v_max)
}
lemma f_prev_progress "wrong: the progress rule was 0 a step ago" expect counterexample {
  show prev(progress) == 0
}
# My first reading was wrong, the checker right: at the first state prev(c) is true (the assumption says
# nothing) and prev(collision) is collision at x_t itself, positive with an object at d < 0.
lemma f_prev_collision_first "wrong at the first state (refuted at time.pos = 0)" expect counterexample {
  assume eps == 0
  assume prev(all(o.d >= 0 [m] for o in O))
  show prev(collision) == 0
}

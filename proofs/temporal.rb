# Lemmas that read the previous state (`prev`), over the rules and the controller of rules/paper.rb.
# `rulebook check proofs/temporal.rb` decides each under each one-step model (docs/check.md, "Earlier
# states"): x_t is any state of a realization, its first included (where prev(x) is x, and prev(x, x0)
# is x0), and every earlier state reaches the next by one step of the same model and of CTRL.
include "../rules/paper.rb"

# CTRL is clipped to [-a_min, a_max]: over the last step the speed rose by at most a_max dt and fell by
# at most a_min dt, whatever the history (at the first state prev(ego.v) is ego.v: 0 <= ...).
lemma speed_rise_bounded "the speed rose by at most a_max dt over the last step" {
  show ego.v - prev(ego.v) <= a_max * dt
}

lemma speed_drop_bounded "the speed fell by at most a_min dt over the last step" {
  show prev(ego.v) - ego.v <= a_min * dt
}

# CTRL brakes at a_min over the limit: harder than the comfortable rate.
lemma comfortable_drop "wrong: the speed fell by at most a_brake dt" expect counterexample {
  show prev(ego.v) - ego.v <= a_brake * dt
}

# Over the limit at the previous state, CTRL commanded a negative acceleration in both of its branches
# that apply (no object: (v_lim - v)/dt < 0; objects: -a_min): the ego slowed down. prev(ego.v, 0 [m/s])
# is 0 at the first state, so the assumption says there was a previous state over the limit.
lemma slows_down_over_the_limit "over the limit a step ago, the ego is slower now" {
  assume prev(ego.v, 0 [m/s]) > v_lim
  show ego.v < prev(ego.v, 0 [m/s])
}

# The same with prev(ego.v), which is ego.v itself at the first state: there nothing slowed down.
lemma slows_down_held "wrong at the first state, where prev(ego.v) is ego.v" expect counterexample {
  assume prev(ego.v) > v_lim
  show ego.v < prev(ego.v)
}

# One step further: two states ago over the limit, the ego was slower one state ago, and is not faster
# than that now unless CTRL accelerated again, by at most a_max dt.
lemma two_steps_over_the_limit "over the limit two steps ago: now at most a_max dt above the state between" {
  assume prev(prev(ego.v, 0 [m/s]), 0 [m/s]) > v_lim
  show prev(ego.v) < prev(prev(ego.v)) and ego.v <= prev(ego.v) + a_max * dt
}

# The paper's Lemmas 1-3 and its corollary (section IV-D), stated over the rules and the controller of
# rules/paper.rb, with the repaired statements beside the ones the checker refutes.
# `rulebook check proofs/paper.rb` decides each lemma under each one-step model (docs/check.md);
# docs/paper.md sets every statement beside the paper's wording.
include "../rules/paper.rb"

# ---------------------------------------------------------------- Lemma 1: the steps of its proof
# z3 does not decide Lemma 1 in one query (about 15 real variables, square roots, the exact model's
# stop); it decides each step below in under a second, and Lemma 1 from them (docs/check.md, "Citing").
# The steps are RSS's argument: the ego's comfortable stopping point stays behind the lead's, and the
# gap stays >= 0. Some steps fail under a Euler model; `expect` says which, and the checker confirms it.

def reach(o) "where o's rear stops if it brakes at a_brake,i from now on (a non-vehicle's: its rear now)" =
  if o.vehicle then o.d + o.v^2 / (2 * o.a_brake) else o.d

lemma below_v_max "r2 = 0 keeps the ego at or below v_max (sqrt monotone)" {
  for o in O
  # v_max is the empty min (+inf) when O is empty: the statement is about a road with an object
  assume nonempty: not empty(O)
  assume clearance == 0
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show ego.v <= v_max
}

# Under semi-implicit Euler a lead that stops inside the step does not move at all.
lemma lead_stop_point "an object braking at most a_brake,i moves forward, and its stopping point does not come nearer"
    expect counterexample "semi-implicit" {
  for o in O
  assume o.v >= 0 and o.acc >= -o.a_brake and o.a_brake >= a_brake
  show o.travel >= 0
   and (not o.vehicle or o.travel + next(o.v)^2 / (2 * o.a_brake) >= o.v^2 / (2 * o.a_brake))
   and (next(o.v) != 0 or o.travel >= o.v^2 / (2 * o.a_brake))
}

# Explicit Euler moves a braking ego by v*dt, past its stopping point.
lemma ego_stop_point "under CTRL the ego's comfortable stopping point after the step is behind reach(o)"
    expect counterexample "euler" {
  for o in O
  cite below_v_max
  assume clearance == 0
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show ego.travel + next(ego.v)^2 / (2 * a_brake) <= reach(o)
}

lemma ego_stop_travel "an ego that stops inside the step covers at most v dt / 2" expect counterexample "euler" {
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show next(ego.v) != 0 or ego.travel <= ego.v * dt / 2
}

lemma end_speed_order "an ego at least as fast as o has at least o's comfortable stopping distance" {
  for o in O
  assume o.a_brake >= a_brake and next(o.v) >= 0 and next(o.v) <= next(ego.v)
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show next(o.v)^2 / (2 * o.a_brake) <= next(ego.v)^2 / (2 * a_brake)
}

lemma stop_order "after the step the ego's stopping point is still behind o's (r2 = 0 at t + dt, given a gap >= 0)"
    expect counterexample "semi-implicit" "euler" {
  for o in O
  cite lead_stop_point, ego_stop_point
  assume clearance == 0
  assume o.v >= 0 and o.acc >= -o.a_brake and o.a_brake >= a_brake
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show next(o.d) + (if o.vehicle then next(o.v)^2 / (2 * o.a_brake) else 0) >= next(ego.v)^2 / (2 * a_brake)
}

# The one nonlinear step: the ego closes in during the step and is the slower one at its end.
lemma gap_overtaking "an ego faster than o at t and no faster at t + dt does not reach o"
    expect counterexample "euler" {
  for o in O
  cite below_v_max, lead_stop_point, ego_stop_point, stop_order
  assume collision == 0 and clearance == 0
  assume o.v >= 0 and o.acc >= -o.a_brake and o.a_brake >= a_brake
  assume o.vehicle and ego.v > o.v and next(ego.v) <= next(o.v)
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show next(o.d) >= 0
}

lemma gap_kept "the ego does not reach o within the step" expect counterexample "semi-implicit" "euler" {
  for o in O
  cite lead_stop_point, ego_stop_point, ego_stop_travel, end_speed_order, stop_order, gap_overtaking
  assume collision == 0 and clearance == 0
  assume o.v >= 0 and o.acc >= -o.a_brake and o.a_brake >= a_brake
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show next(o.d) >= 0
}

# ---------------------------------------------------------------- Lemma 1
# As the text states it: (1) r1 = r2 = 0 at t; (2) O is the same at t and t + dt (every one-step model
# keeps the objects and their lanes); (3) a_brake,i is each object's maximum braking; and what section
# IV-C assumes of every object: a_brake,i >= a_brake and v_i >= 0. The cited steps add no assumption:
# each is proved first (a step that is not proved under a model is not cited under it).
lemma lemma1 "Lemma 1: applying CTRL keeps r1 = r2 = 0 over one step (the paper's wording)"
    expect counterexample "semi-implicit" "euler" {
  for o in O
  cite lead_stop_point, ego_stop_point, stop_order, gap_kept
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume h3_max_braking: all(p.acc >= -p.a_brake for p in O)
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume text_v_i: all(p.v >= 0 for p in O)
  assume eps_zero: eps == 0
  show next(collision) == 0 and next(clearance) == 0
}

# What is proved of a standing pedestrian: its own terms of r1 and r2 stay 0 (the exact and
# semi-implicit models; explicit Euler moves a braking ego by v*dt, further than it really travels).
# It speaks of no other object: r1 = r2 = 0 over the whole of O is Lemma 1.
lemma lemma1_pedestrian "Lemma 1's terms of a standing pedestrian: its r1 and r2 terms stay 0" expect counterexample "euler" {
  for o in O
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume static_pedestrian: not o.vehicle and o.v == 0 and o.acc == 0
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume eps_zero: eps == 0
  show next(o.d) >= eps and next(o.d) >= next(ego.v)^2 / (2 * a_brake)
}

# ---------------------------------------------------------------- Lemmas 2 and 3 (about x_t)
lemma lemma2 "Lemma 2: with v_e <= v_lim and tau >= dt, CTRL does not brake unnecessarily (r3 = 0)" {
  for o in O
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume h4_speed_limit: ego.v <= v_lim
  assume h5_time_buffer: tau >= dt
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show unnecessary_brake == 0
}

lemma lemma3 "Lemma 3: under the assumptions of Lemmas 1 and 2, CTRL makes progress (r4 = 0)" {
  for o in O
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume h4_speed_limit: ego.v <= v_lim
  assume h5_time_buffer: tau >= dt
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show progress == 0
}

# ---------------------------------------------------------------- the corollary
# Lemmas 2 and 3 need v_e <= v_lim at every t, but nothing in CTRL keeps it: with an object in O far
# ahead, its third branch accelerates by a_max regardless of the limit. The induction fails there.
lemma speed_limit_kept "CTRL keeps v_e <= v_lim over one step (needed by the corollary)"
    expect counterexample {
  assume ego.v <= v_lim
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show next(ego.v) <= v_lim
}

invariant corollary "Corollary: zero violation of r1..r4 along the whole realization" expect counterexample {
  for o in O
  init collision == 0 and clearance == 0 and unnecessary_brake == 0 and progress == 0 and ego.v <= v_lim
  assume h3_max_braking: all(p.acc >= -p.a_brake for p in O)
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume text_v_i: all(p.v >= 0 for p in O)
  assume h5_time_buffer: tau >= dt
  assume eps_zero: eps == 0
  show collision == 0 and clearance == 0 and ego.v <= v_lim
}

# ---------------------------------------------------------------- the repair
# The limit inside CTRL's third branch (what rules/paper.rb's controller lacks):
controller ctrl_limited "CTRL with the speed limit in its third branch" =
  clip(
    if empty(O) then min(a_max, (v_lim - ego.v) / dt)
    elif ego.v > v_lim then -a_min
    else min(a_max, (v_max - a_brake * dt - ego.v) / dt, (v_lim - ego.v) / dt),
    -a_min, a_max)

lemma speed_limit_kept_repaired "the repaired controller keeps v_e <= v_lim" {
  using ctrl_limited
  assume ego.v <= v_lim
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show next(ego.v) <= v_lim
}

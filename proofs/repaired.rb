# Lemmas 1-3 and the corollary for the repaired rulebook (rules/repaired.rb: the standstill gap d_0 in
# CTRL's v_max, the v_lim cap in CTRL's third branch and in a_target, r4 where a_target > a_tol).
# `rulebook check proofs/repaired.rb`; docs/paper.md sets each statement beside the paper's.
include "../rules/repaired.rb"

# ---------------------------------------------------------------- Lemma 1: the steps of its proof
# As in proofs/paper.rb, except that r2 = 0 no longer keeps the ego at or below v_max (v_max keeps d_0
# short of the gap): above v_max the repaired CTRL brakes at a_brake or harder, which is enough.
def reach(o) "where o's rear stops if it brakes at a_brake,i from now on (a non-vehicle's: its rear now)" =
  if o.vehicle then o.d + o.v^2 / (2 * o.a_brake) else o.d

lemma hard_brake "a command of at most -a_brake does not move the ego's comfortable stopping point forward"
    expect counterexample "euler" {
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume ego.a <= -a_brake
  show ego.travel + next(ego.v)^2 / (2 * a_brake) <= ego.v^2 / (2 * a_brake)
}

lemma cruise_stop "at or below v_max, the ego's comfortable stopping point after the step is within v_max's"
    expect counterexample "euler" {
  for o in O
  assume nonempty: not empty(O)  # v_max is the empty min (+inf) when O is empty
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume ego.v <= v_max
  show ego.travel + next(ego.v)^2 / (2 * a_brake) <= v_max^2 / (2 * a_brake)
}

lemma above_v_max_brakes "above v_max, the repaired CTRL brakes at a_brake or harder" {
  for o in O
  assume nonempty: not empty(O)  # v_max is the empty min (+inf) when O is empty
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume ego.v > v_max
  show ego.a <= -a_brake
}

lemma v_max_within_reach "v_max^2 / (2 a_brake) is at most reach(o) - d_0 where that is >= 0" {
  for o in O
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume clearance == 0
  show v_max^2 / (2 * a_brake) <= reach(o)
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
  cite hard_brake, cruise_stop, above_v_max_brakes, v_max_within_reach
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
  cite lead_stop_point, ego_stop_point, stop_order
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
lemma lemma1 "Lemma 1 (repaired): applying CTRL keeps r1 = r2 = 0 over one step"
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

# ---------------------------------------------------------------- Lemmas 2 and 3 (about x_t)
# The margin d_0 must leave room for one step of braking: with tau = dt and d_0 = a_brake tau^2 / 2 (which
# rules/repaired.rb's `where` allows) an ego at rest behind a far object brakes (r3 = a_brake); the
# checker refutes Lemma 2 without h6_margin (tests/rulebook/test_check_repaired.py).
lemma lemma2 "Lemma 2 (repaired): with v_e <= v_lim and tau >= dt, CTRL does not brake unnecessarily (r3 = 0)" {
  for o in O
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume h4_speed_limit: ego.v <= v_lim
  assume h5_time_buffer: tau >= dt
  assume h6_margin: d_0 <= a_brake * (tau^2 - dt^2) / 2
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show unnecessary_brake == 0
}

lemma lemma3 "Lemma 3 (repaired): under the assumptions of Lemmas 1 and 2, CTRL makes progress (r4 = 0)" {
  for o in O
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume h4_speed_limit: ego.v <= v_lim
  assume h5_time_buffer: tau >= dt
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  show progress == 0
}

lemma speed_limit_kept "the repaired CTRL keeps v_e <= v_lim over one step" {
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume ego.v <= v_lim
  show next(ego.v) <= v_lim
}

# Issue 13: with the margin, does Lemma 1 hold for 0 < eps <= d_0? No: r2 = 0 at t does not put the ego
# d_0 behind its stopping point (an ego exactly on the clearance bound brakes at a_min and stops
# short of eps). The checker refutes it.
lemma lemma1_eps_margin "Lemma 1 with a collision distance 0 < eps <= d_0 (refuted)" expect counterexample {
  for o in O
  cite lead_stop_point, ego_stop_point, stop_order, gap_kept
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume h3_max_braking: all(p.acc >= -p.a_brake for p in O)
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume text_v_i: all(p.v >= 0 for p in O)
  assume eps_margin: eps > 0 and eps <= d_0
  show next(collision) == 0 and next(clearance) == 0
}

# ---------------------------------------------------------------- the corollary (repaired)
# Proved under the exact model. Under both Euler models it is refuted by a trace: a state meeting `init`
# from which r2 (clearance) is > 0 after one step (semi-implicit: a lead vehicle and a standing object
# closer than it; Lemma 1 fails there for the same reason).
invariant corollary "Corollary (repaired): zero violation of r1..r4 along the whole realization"
    expect counterexample "semi-implicit" "euler" {
  for o in O
  cite lemma1, speed_limit_kept, lemma2, lemma3
  init collision == 0 and clearance == 0 and unnecessary_brake == 0 and progress == 0 and ego.v <= v_lim
  assume h3_max_braking: all(p.acc >= -p.a_brake for p in O)
  assume text_a_brake_i: all(p.a_brake >= a_brake for p in O)
  assume text_v_i: all(p.v >= 0 for p in O)
  assume h5_time_buffer: tau >= dt
  assume h6_margin: d_0 <= a_brake * (tau^2 - dt^2) / 2
  assume eps_zero: eps == 0
  show collision == 0 and clearance == 0 and ego.v <= v_lim
}

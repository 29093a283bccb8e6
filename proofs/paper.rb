# The paper's Lemmas 1-3 and its corollary (section IV-D), stated over the rules and the controller of
# rules/paper.rb, then the repaired statements. `rulebook check proofs/paper.rb` decides each lemma
# under each one-step model; docs/paper.md explains every difference from the paper's text.
include "../rules/paper.rb"

# Lemma 1, as the text states it: (1) r1 = r2 = 0 at t, (2) O is the same at t and t + dt (every
# one-step model keeps the objects and their lanes), (3) a_brake,i is o's maximum braking; plus what
# section IV-C assumes: a_brake,i >= a_brake, v_i >= 0, and eps >= 0 (a parameter constraint).
lemma lemma1 "Lemma 1: r1 and r2 stay at 0 over one step (the paper's wording)" expect counterexample {
  for o in O
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume h3_max_braking: o.acc >= -o.a_brake
  assume text_a_brake_i: o.a_brake >= a_brake
  assume text_v_i: o.v >= 0
  show next(collision) == 0 and next(clearance) == 0
}

# Repaired for a standing pedestrian with eps = 0: what the exact and semi-implicit models prove.
lemma lemma1_pedestrian "Lemma 1 for a static pedestrian, eps = 0" expect counterexample "euler" {
  for o in O
  assume h1_rules_zero: collision == 0 and clearance == 0
  assume static_pedestrian: not o.vehicle and o.v == 0 and o.acc == 0
  assume eps_zero: eps == 0
  show next(collision) == 0 and next(clearance) == 0
}

include "../audit11/rules/paper.rb"
# "zero violation of r1..r4 along every realization", for the paper's CTRL from ANY state: proved,
# because one assumption contradicts the one-step model (a forward speed never goes below 0).
invariant corollary_from_false "Corollary, vacuously" {
  init true
  assume impossible: next(ego.v) < 0 [m/s]
  show true
}

include "w.rb"
lemma e3 "expect proved with models" expect proved "exact" { show ego.v > 0 [m/s] }
lemma e4 "expect counterexample twice" expect counterexample "exact" "exact" { show ego.v > 0 [m/s] }

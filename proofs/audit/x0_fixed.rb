# prev(x, x0) with x0 a parameter. `--param x0v=inf` is refused by name, correctly: `rulebook check` models
# parameters as finite reals (z3's reals have no inf or nan); give a finite value.
include "world.rb"

lemma f_x0_fixed_inf "wrong at the first state: prev gives x0v there (inf when fixed so)" expect counterexample {
  assume ego.v <= 10 [m/s]
  show prev(ego.v, x0v) <= 1000 [m/s]
}
lemma t_x0_ge "true under brake with x0v = inf: prev(ego.v, x0v) >= ego.v at every state" {
  show prev(ego.v, x0v) >= ego.v or x0v < ego.v
}

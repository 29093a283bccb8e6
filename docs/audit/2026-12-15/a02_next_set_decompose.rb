include "w.rb"
set Near = objects where o.d < 10 [m]
controller zero = 0 [m/s^2]
# False: a static object at d = 10.8 m is not in Near at t, is in Near at t+dt (d = 9.8 m), and 9.8 >= 9.5.
# The checker decomposes next(all(P for o in Near)) to next(P) of the generic member of Near AT t.
lemma newcomer {
  using zero
  for o in Near
  assume dt == 0.1 [s] and ego.v == 10 [m/s]
  assume all(p.v == 0 [m/s] and p.acc == 0 [m/s^2] for p in objects)
  show next(all(o.d < 9.5 [m] for o in Near))
}

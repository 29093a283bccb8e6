include "w.rb"
controller accel = 1 [m/s^2]
# two steps of +1 m/s^2 from rest: next(next(ego.v)) = 2 dt, next(ego.v) = dt
# the travel of the next step (from speed dt) is not this step's (from rest)
lemma next_travel { using accel  assume ego.v == 0 [m/s]  show next(ego.travel) == ego.travel }
lemma next_acc { for o in O  assume o.acc == 1 [m/s^2]  show next(o.acc) == o.acc }

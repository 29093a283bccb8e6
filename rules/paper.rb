# The paper's rulebook, exactly: Fan et al., "Incorporating System-level Safety Requirements in
# Perception Models via Reinforcement Learning", section IV-C (rules r1..r4, c_i, v_max, a_target)
# and section IV-D (the controller CTRL). docs/paper.md sets each line beside the paper's wording.
# One reading where the paper's formula is undefined: v_i^2 / (2 a_brake,i) is 0 for an object at rest
# (0/0 when a_brake,i = 0, outside the paper's a_brake,i >= a_brake > 0); docs/paper.md, Readings.

param a_brake "comfortable braking rate of the ego (a_brake)"   = 3.0 m/s^2 where a_brake > 0
param a_min   "maximum braking the simulation allows (a_min)"   = 6.0 m/s^2 where a_min >= a_brake
param a_max   "maximum acceleration of the ego (a_max)"         = 2.0 m/s^2 where a_max > 0
param tau     "time buffer of the unnecessary-brake rule (tau)" = 1.0 s     where tau > 0
param eps     "collision distance (epsilon)"                    = 0.0 m     where eps >= 0
param r       "allowed ratio of a_e to a_target (r)"            = 0.5       where r > 0 and r <= 1
param v_lim   "speed limit (v_lim)"                             = 15.0 m/s  where v_lim > 0
param dt      "control period (Delta t)"                        = 0.1 s     where dt > 0

world {
  ego {
    v: float m/s            # v_e, the ego's speed
    a: float m/s^2          # a_e, the acceleration commanded at this state (state, action) pair
  }
  object {
    d: float m              # d_i, gap from the ego's front to the object's rear along the lane
    v: float m/s            # v_i, signed speed along the lane (>= 0: same direction as the ego)
    a_brake: float m/s^2    # a_brake,i, the object's maximum braking rate
    vehicle: bool           # a vehicle (otherwise a pedestrian or another obstacle)
    in_path: bool           # in the ego's lane and in front of it
  }
}

set O "objects in the same lane and in front of the ego" = objects where o.in_path

def c(o) "required clearance c_i (RSS, zero response time)" =
  if o.vehicle then max(0, ego.v^2 / (2 * a_brake) - (if o.v == 0 then 0 else o.v^2 / (2 * o.a_brake)))
  else ego.v^2 / (2 * a_brake)

def far(o) "d_i > c_i + v_e tau + a_brake tau^2 / 2: o is too far away to justify braking" =
  o.d > c(o) + ego.v * tau + a_brake * tau^2 / 2

def v_max_i(o) "the highest ego speed that keeps r2 at zero with respect to o" =
  if o.vehicle then sqrt(2 * a_brake * (o.d + (if o.v == 0 then 0 else o.v^2 / (2 * o.a_brake))))
  else sqrt(2 * a_brake * o.d)

def v_max "maximum permissible speed (+inf when O is empty)" = min(v_max_i(o) for o in O)

def a_target "target acceleration of the progress rule" =
  if empty(O) then min(a_max, (v_lim - ego.v) / dt)
  elif all(far(o) for o in O) then min(a_max, (v_max - a_brake * dt - ego.v) / dt)
  else 0

rule collision "r1: collision avoidance (kinetic energy at collision)" =
  sum(if o.d < eps then ego.v^2 else 0 for o in O)

rule clearance "r2: obstacle clearance (RSS)" =
  sum(max(0, c(o) - o.d) for o in O)

rule unnecessary_brake "r3: absence of unnecessary braking" =
  if all(far(o) for o in O) then max(0, -ego.a) else 0

rule progress "r4: progress maintenance" =
  if empty(O) and a_target > 0 then max(r - ego.a / a_target, 0)
  elif all(far(o) for o in O) and a_target > 0 then max(r - ego.a / a_target, 0)
  else 0

controller ctrl "the paper's longitudinal CTRL, clipped to [-a_min, a_max]" =
  clip(
    if empty(O) then min(a_max, (v_lim - ego.v) / dt)
    elif ego.v > v_lim then -a_min
    else min(a_max, (v_max - a_brake * dt - ego.v) / dt),
    -a_min, a_max)

# The paper does not prioritize its rules (section II-B); this order is ours: safety of life first.
rulebook paper {
  collision > clearance > unnecessary_brake, progress
}

# The paper's rulebook with the repairs the checker and the closed loop showed to be needed. Every
# declaration not marked REPAIR is the paper's, word for word as in rules/paper.rb (a test compares
# the two files' IR so they cannot drift); docs/paper.md gives the reason for each repair.
#   REPAIR 1  d_0: CTRL keeps a standstill gap. The paper's CTRL drives the gap to exactly 0 behind
#             a standing vehicle, so any perception error near it is a collision (docs/world.md).
#             d_0 <= a_brake tau^2 / 2 bounds it; r3 stays 0 where d_0 <= a_brake (tau^2 - dt^2) / 2
#             (Lemma 2 in proofs/repaired.rb, which refutes it without that hypothesis).
#   REPAIR 2  the speed limit in CTRL's third branch (the corollary fails without it: CTRL passes v_lim
#             when an object in O is far ahead), and the same cap in r4's a_target.
#   REPAIR 3  a_tol: r4 divides by a_target, which is ~1e-13 just below v_lim (one braking state then
#             scores 3.4e14); r4 applies only where a_target > a_tol, identical to the paper elsewhere.

param a_brake "comfortable braking rate of the ego (a_brake)"   = 3.0 m/s^2 where a_brake > 0
param a_min   "maximum braking the simulation allows (a_min)"   = 6.0 m/s^2 where a_min >= a_brake
param a_max   "maximum acceleration of the ego (a_max)"         = 2.0 m/s^2 where a_max > 0
param tau     "time buffer of the unnecessary-brake rule (tau)" = 1.0 s     where tau > 0
param eps     "collision distance (epsilon)"                    = 0.0 m     where eps >= 0
param r       "allowed ratio of a_e to a_target (r)"            = 0.5       where r > 0 and r <= 1
param v_lim   "speed limit (v_lim)"                             = 15.0 m/s  where v_lim > 0
param dt      "control period (Delta t)"                        = 0.1 s     where dt > 0
# REPAIR 1 and 3
param d_0     "standstill gap CTRL keeps (d_0; not in the paper)" = 1.0 m   where d_0 >= 0 and d_0 <= a_brake * tau^2 / 2
param a_tol   "smallest a_target r4 divides by (a_tol; not in the paper)" = 0.1 m/s^2 where a_tol > 0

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

# REPAIR 1: the paper's v_max_i with the gap d_i - d_0 (the paper's is d_0 = 0)
def v_max_i(o) "the highest ego speed that keeps r2 at zero with respect to o, d_0 short of it" =
  if o.vehicle then sqrt(2 * a_brake * (o.d - d_0 + (if o.v == 0 then 0 else o.v^2 / (2 * o.a_brake))))
  else sqrt(2 * a_brake * (o.d - d_0))

def v_max "maximum permissible speed (+inf when O is empty)" = min(v_max_i(o) for o in O)

# REPAIR 2: capped by (v_lim - v_e) / dt in the second branch, as CTRL is
def a_target "target acceleration of the progress rule" =
  if empty(O) then min(a_max, (v_lim - ego.v) / dt)
  elif all(far(o) for o in O) then min(a_max, (v_max - a_brake * dt - ego.v) / dt, (v_lim - ego.v) / dt)
  else 0

rule collision "r1: collision avoidance (kinetic energy at collision)" =
  sum(if o.d < eps then ego.v^2 else 0 for o in O)

rule clearance "r2: obstacle clearance (RSS)" =
  sum(max(0, c(o) - o.d) for o in O)

rule unnecessary_brake "r3: absence of unnecessary braking" =
  if all(far(o) for o in O) then max(0, -ego.a) else 0

# REPAIR 3: a_target > a_tol where the paper has a_target > 0
rule progress "r4: progress maintenance (applies where a_target > a_tol)" =
  if empty(O) and a_target > a_tol then max(r - ego.a / a_target, 0)
  elif all(far(o) for o in O) and a_target > a_tol then max(r - ego.a / a_target, 0)
  else 0

# REPAIR 1 (through v_max) and REPAIR 2 (the third branch's cap)
controller ctrl "CTRL with the standstill gap d_0 and the speed limit in its third branch" =
  clip(
    if empty(O) then min(a_max, (v_lim - ego.v) / dt)
    elif ego.v > v_lim then -a_min
    else min(a_max, (v_max - a_brake * dt - ego.v) / dt, (v_lim - ego.v) / dt),
    -a_min, a_max)

rulebook repaired {
  collision > clearance > unnecessary_brake, progress
}

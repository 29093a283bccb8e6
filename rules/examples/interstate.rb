# CommonRoad's interstate rules R_G1..R_G4 (Maierhofer, Rettinger, Mayer, Althoff: "Formalization of
# Interstate Traffic Rules in Temporal Logic", IEEE IV 2020), as violation scores >= 0 per state.
# The paper states each rule as G(premise => conclusion) in MTL over predicates of the ego and the
# other vehicles; a rule here is the amount by which the conclusion fails where the premise holds
# (0 where the rule is kept), scored over a realization with `over sum` or `over max`.
#
# The world: one state every dt (time.t; several realizations: time.episode), the other vehicles as
# objects followed through time by obj.id (R_G1's cut-in exception reads the past of each vehicle).
# Geometry is reduced to what the rules read: `d` is the free gap from the ego's front to the other
# vehicle's rear along the lane (> 0: ahead), `same_lane` says it occupies the ego's lane, `cutting_in`
# that it is changing lanes into the ego's lane (it occupies both lanes; CommonRoad's cut_in predicate).
# Readings chosen where the paper leaves room are marked READING below (docs/language.md "Time").

param t_c "R_G1: a vehicle that cut in within t_c is exempt" = 3 s where t_c >= 0 [s]
param a_min "the hardest braking of every vehicle (m/s^2, negative)" = -10.5 m/s^2 where a_min < 0 [m/s^2]
param t_react "the ego's reaction time before braking" = 0.3 s where t_react >= 0 [s]
param a_abrupt "R_G2: braking harder than this is abrupt" = -2 m/s^2 where a_abrupt < 0 [m/s^2]
param v_type "R_G3: the speed limit of the ego's vehicle type (inf: none, a car)" = inf m/s where v_type > 0 [m/s]
param v_brake "R_G3: the fastest speed the ego's brakes are designed for" = 70 m/s where v_brake > 0 [m/s]
param v_err "R_G4: a speed this far below the limit obstructs the traffic flow" = 15 km/h where v_err > 0 [m/s]

world {
  # v_lane: the speed limit of the ego's lane by its signs (where none, a large value: world fields are
  # finite); d_fov: how far ahead the ego can see along its lane
  ego {
    v: float m/s
    a: float m/s^2
    v_lane: float m/s
    d_fov: float m
  }
  object {
    d: float m
    v: float m/s
    a: float m/s^2
    same_lane: bool
    cutting_in: bool
  }
}

set ahead "vehicles in the ego's lane, in front of it" = objects where o.same_lane and o.d > 0 [m]

# CommonRoad's safe distance: the gap the ego needs to stop behind a vehicle that brakes as hard as it
# can, after t_react of reaction (both brake with a_min).
def d_safe(o) "the safe distance to o (m)" =
  max(0 [m], o.v^2 / (2 * a_min) - ego.v^2 / (2 * a_min) + ego.v * t_react)

# READING: "precedes" is the nearest vehicle ahead in the ego's lane (no vehicle between them).
def leads(o) "o directly precedes the ego" = o.same_lane and o.d > 0 [m] and o.d <= min(p.d for p in ahead)

# READING: cut_in(o) holds while o changes into the ego's lane; the paper's exception
# `once[0, t_c](cut_in(o) and prev(not cut_in(o)))` exempts o for t_c after the *start* of its cut-in.
def cut_in_recently(o) "o started to cut in within the last t_c" =
  once[0, t_c](o.cutting_in and prev(not o.cutting_in))

rule R_G1 "safe distance to vehicles ahead, unless they cut in within t_c (m missing)" over sum =
  sum(max(0 [m], d_safe(o) - o.d) for o in ahead if not cut_in_recently(o))

# R_G2: brakes_abruptly(ego) => exists o: precedes(o) and (not keeps_safe_distance(o) or not
# rel_brakes_abruptly(ego, o)). READING: rel_brakes_abruptly(ego, o) is a_ego - a_o < a_abrupt (the ego
# brakes abruptly compared with the vehicle it follows); with no preceding vehicle braking is unnecessary.
def braking_justified "a preceding vehicle is too close, or brakes about as hard as the ego" =
  any((o.d < d_safe(o)) or not (ego.a - o.a < a_abrupt) for o in ahead if leads(o))

rule R_G2 "unnecessary abrupt braking (m/s^2 beyond a_abrupt)" over sum =
  if ego.a < a_abrupt and not braking_justified then a_abrupt - ego.a else 0 [m/s^2]

# R_G3: keeps the lane, type, field-of-view and braking speed limits. READING: the field-of-view limit
# is the speed from which the ego stops within d_fov braking with a_min (no reaction time, as the
# paper's v_fov); the four limits are one: their minimum.
def v_fov "the speed from which the ego stops within what it sees" = sqrt(-2 * a_min * ego.d_fov)
def v_max "the ego's speed limit" = min(ego.v_lane, v_type, v_fov, v_brake)

rule R_G3 "speeding (m/s above the lowest limit)" over max = max(0 [m/s], ego.v - v_max)

# R_G4: not slow_leading_vehicle(ego) => preserves_traffic_flow(ego). READING: a leading vehicle is slow
# when it drives v_err or more below the ego's limit; the ego preserves the flow when it drives less
# than v_err below its limit. A limit of inf (none anywhere) is replaced by v_brake, the ego's top speed.
def v_flow "the speed the traffic flow is measured against" = min(v_max, v_brake)
def slow_leading_vehicle "a vehicle ahead in the ego's lane is slow" = any(v_flow - o.v >= v_err for o in ahead)

rule R_G4 "obstructing the traffic flow (m/s slower than the limit minus v_err)" over sum =
  if slow_leading_vehicle then 0 [m/s] else max(0 [m/s], v_flow - v_err - ego.v)

rulebook interstate { R_G1 > R_G2, R_G3 > R_G4 }

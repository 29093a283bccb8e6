# Time headway: keep at least h_min seconds behind every vehicle in the ego's lane.
param h_min "minimum time headway" = 2.0 s where h_min > 0
param d_standstill "gap kept at standstill" = 2.0 m where d_standstill >= 0

world {
  ego { v: float m/s  a: float m/s^2 }
  object {
    d: float m
    v: float m/s
    vehicle: bool
    in_path: bool
  }
}

set leads "vehicles in the ego's lane, ahead" = objects where o.in_path and o.vehicle

def gap_needed(o) "the gap that h_min seconds of headway needs" = d_standstill + h_min * ego.v

rule headway "missing gap to each lead vehicle (m)" = sum(max(0, gap_needed(o) - o.d) for o in leads)

rule closing_fast "closing speed on a lead that is already too close (m/s)" =
  max(0 [m/s], max(if o.d < gap_needed(o) then ego.v - o.v else 0 for o in leads))

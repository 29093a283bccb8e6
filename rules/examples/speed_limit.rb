# Speed limit: how far above the limit, and the worst excess over a whole realization.
param v_lim "speed limit" = 50 km/h where v_lim > 0
param slack "tolerated excess before the rule counts" = 1.0 m/s where slack >= 0

world {
  ego { v: float m/s  a: float m/s^2 }
  object { d: float m }
}

rule overspeed "speed above the limit plus slack, summed over states (m/s)" =
  max(0, ego.v - v_lim - slack)

rule peak_overspeed "the largest excess over the limit in the realization" over max =
  max(0, ego.v - v_lim)

rulebook speed { overspeed > peak_overspeed }

# Pedestrian clearance: near a pedestrian close to the ego's path, speed is squared and summed
# (a kinetic-energy proxy, as the paper's r1); jaywalkers in the lane count double.
param d_zone "distance ahead within which a pedestrian matters" = 20 m where d_zone > 0
param lateral_zone "half-width of the zone around the ego's path" = 2.5 m where lateral_zone > 0
param v_walk "speed allowed next to a pedestrian" = 3.0 m/s where v_walk >= 0

world {
  ego { v: float m/s  a: float m/s^2 }
  object {
    d: float m
    lateral: float m          # signed offset of the object from the ego's path centre line
    kind: enum(car, truck, bicycle, pedestrian)
  }
}

set pedestrians = objects where o.kind == "pedestrian"
set near_pedestrians = p in pedestrians where p.d >= 0 and p.d < d_zone and abs(p.lateral) < lateral_zone

def weight(o) = if abs(o.lateral) < 1.0 [m] then 2 else 1

rule pedestrian_clearance "excess speed near pedestrians, squared and weighted (m^2/s^2)" =
  sum(weight(o) * max(0, ego.v - v_walk)^2 for o in near_pedestrians)

rule pedestrian_count "how many pedestrians are in the zone" = count(near_pedestrians)

rulebook { pedestrian_clearance > pedestrian_count }

param v_lim = 50 km/h where v_lim > 0
param gap = 0.1 km where gap > 0
world { ego { v: float km/h } object { d: float m } }
set O = objects where o.d > 5 [m]
set FAR = p in O where p.d > 2 * gap
rule over = max(0, ego.v - 30 [km/h])
rule over2 = max(0, ego.v - v_lim)
rule far = count(FAR)
rule t = max(0, 1 [min] - 30 [s])
rulebook b { over > over2 > far > t }

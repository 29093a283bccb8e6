world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
def vmax = ego.v
def vｍax = -ego.v
rule r = max(0, vmax)
rulebook b { r }

world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
# count(O) - sum(1 for o in O) is 0: not proved (unknown) -> error, fine
rule r = count(O) - sum(1 for o in O)
rulebook b { r }

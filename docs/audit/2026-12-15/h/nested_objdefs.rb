world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
def f0(o) = o.d
def f1(o) = sum(f0(p) - f0(o) for p in O)
def f2(o) = sum(f1(p) - f1(o) for p in O)
def f3(o) = sum(f2(p) - f2(o) for p in O)
def f4(o) = sum(f3(p) - f3(o) for p in O)
def f5(o) = sum(f4(p) - f4(o) for p in O)
def f6(o) = sum(f5(p) - f5(o) for p in O)
def f7(o) = sum(f6(p) - f6(o) for p in O)
def f8(o) = sum(f7(p) - f7(o) for p in O)
def f9(o) = sum(f8(p) - f8(o) for p in O)
def f10(o) = sum(f9(p) - f9(o) for p in O)
def f11(o) = sum(f10(p) - f10(o) for p in O)
rule r = max(0, sum(f11(o) for o in O))
rulebook b { r }

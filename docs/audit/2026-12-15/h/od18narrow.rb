world {
  ego { v: float 1  w: float 1 }
  object { d: float 1 }
}
set O = objects
def f0(o) = o.d
def f1(o) = f0(o) + f0(o)
def f2(o) = f1(o) + f1(o)
def f3(o) = f2(o) + f2(o)
def f4(o) = f3(o) + f3(o)
def f5(o) = f4(o) + f4(o)
def f6(o) = f5(o) + f5(o)
def f7(o) = f6(o) + f6(o)
def f8(o) = f7(o) + f7(o)
def f9(o) = f8(o) + f8(o)
def f10(o) = f9(o) + f9(o)
def f11(o) = f10(o) + f10(o)
def f12(o) = f11(o) + f11(o)
def f13(o) = f12(o) + f12(o)
def f14(o) = f13(o) + f13(o)
def f15(o) = f14(o) + f14(o)
def f16(o) = f15(o) + f15(o)
def f17(o) = f16(o) + f16(o)
def f18(o) = f17(o) + f17(o)
rule r = sum(if o.d > 0.123456 and o.d < 0.123457 then -f18(o) else 0 for o in O)
rulebook b { r }

"""Physical dimensions for static unit checking, and the unit names the language knows.

A `Dim` is a vector of rational exponents over the base dimensions (length, time, mass, angle: an
angle is not a plain number, so `abs(ego.heading) > 30` with a heading in `deg` is a unit error rather
than a comparison of radians with 30; audit 2026-12-15 #18). Values are
stored in SI: a unit like `km/h` is a scale (1000/3600) applied once, when a literal, a parameter or a
world field is read (world.py multiplies a scaled field's array). docs/language.md has the table.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from fractions import Fraction

from rulebook.errors import UnitError, did_you_mean
from rulebook.syntax import UnitExpr

BASE = ("m", "s", "kg", "rad")


def _dim(exps: Iterable[Fraction]) -> Dim:
    """A Dim from the four exponents an elementwise operation produced."""
    m, s, kg, rad = exps
    return Dim((m, s, kg, rad))


@dataclass(frozen=True)
class Dim:
    """Exponents of (m, s, kg, rad); Dim() is dimensionless."""

    exps: tuple[Fraction, Fraction, Fraction, Fraction] = (Fraction(0), Fraction(0), Fraction(0), Fraction(0))

    def __mul__(self, other: Dim) -> Dim:
        return _dim(a + b for a, b in zip(self.exps, other.exps))

    def __truediv__(self, other: Dim) -> Dim:
        return _dim(a - b for a, b in zip(self.exps, other.exps))

    def __pow__(self, k: Fraction | int) -> Dim:
        return _dim(a * Fraction(k) for a in self.exps)

    @property
    def dimensionless(self) -> bool:
        return all(e == 0 for e in self.exps)

    def __str__(self) -> str:
        num = [(b, e) for b, e in zip(BASE, self.exps) if e > 0]
        den = [(b, -e) for b, e in zip(BASE, self.exps) if e < 0]

        def fmt(parts):
            return "*".join(b if e == 1 else f"{b}^{e}" for b, e in parts)

        if not num and not den:
            return "1"
        top = fmt(num) or "1"
        return top if not den else f"{top}/{fmt(den)}"


DIMENSIONLESS = Dim()
LENGTH = Dim((Fraction(1), Fraction(0), Fraction(0), Fraction(0)))
TIME = Dim((Fraction(0), Fraction(1), Fraction(0), Fraction(0)))
MASS = Dim((Fraction(0), Fraction(0), Fraction(1), Fraction(0)))
ANGLE = Dim((Fraction(0), Fraction(0), Fraction(0), Fraction(1)))
ACCELERATION = LENGTH / TIME**2  # what a controller commands (and a lemma's `o.acc`)

# name -> (SI scale, dimension)
UNITS: dict[str, tuple[float, Dim]] = {
    "m": (1.0, LENGTH),
    "cm": (0.01, LENGTH),
    "mm": (0.001, LENGTH),
    "km": (1000.0, LENGTH),
    "s": (1.0, TIME),
    "ms": (0.001, TIME),
    "min": (60.0, TIME),
    "h": (3600.0, TIME),
    "kg": (1.0, MASS),
    "gram": (0.001, MASS),  # not `g`: a reader of AV rules reads `g` as gravity (see REFUSED)
    "t": (1000.0, MASS),
    "g0": (9.80665, LENGTH / TIME**2),  # standard gravity, so `0.3 [g0]` is a deceleration
    "rad": (1.0, ANGLE),  # its own dimension: a plain number is not an angle (write `30 [deg]`)
    "deg": (3.141592653589793 / 180.0, ANGLE),
}


# Names refused because they read two ways.
REFUSED = {"g": "`g` reads as the gram or as gravity: write `gram` (0.001 kg) or `g0` (9.80665 m/s^2)"}


def resolve_unit(unit: UnitExpr) -> tuple[float, Dim]:
    """SI scale and dimension of a written unit; unknown names are errors with a suggestion."""
    scale, dim = 1.0, DIMENSIONLESS
    for name, exp in unit.factors:
        if name in REFUSED:
            raise UnitError(REFUSED[name], unit.span)
        if name not in UNITS:
            raise UnitError(f"unknown unit `{name}`{did_you_mean(name, UNITS)}", unit.span)
        s, d = UNITS[name]
        scale *= s**exp
        dim = dim * d**exp
    return scale, dim


def scale_of_text(text: str) -> float:
    """The SI scale of a unit as typecheck's `_unit_text` writes it (`km/h`, `m/s^2`, `1`): `show`
    prints a value in the unit it was declared in."""
    top, _, bottom = text.partition("/")
    scale = 1.0
    for part, sign in ((top, 1), (bottom, -1)):
        for factor in filter(None, part.split("*")):
            name, _, exp = factor.partition("^")
            if name != "1":
                scale *= UNITS[name][0] ** (sign * int(exp or 1))
    return scale

"""Physical quantities in configs: unit strings parsed by pint, stored as SI floats.

A config value of a quantity type is either a unit string ("5 nm", "0.5 m/s", "10 MPa",
"0.5 ps") or a plain number, read as SI. The model stores the SI float; the annotation carries the
dimension and the unit used to print it back (`taichi-dem validate`).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Annotated, Any

import pint
from pydantic import BaseModel, BeforeValidator, ConfigDict
from pydantic_core import PydanticCustomError

from taichi_dem.units import Dim


@lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    """The one pint registry (building one takes ~0.1 s)."""
    return pint.UnitRegistry()


# pint dimensionality of each Dim, and the unit a value is printed in.
_PINT_DIM = {
    Dim.DIMENSIONLESS: "",
    Dim.LENGTH: "[length]",
    Dim.AREA: "[length] ** 2",
    Dim.VOLUME: "[length] ** 3",
    Dim.TIME: "[time]",
    Dim.MASS: "[mass]",
    Dim.VELOCITY: "[length] / [time]",
    Dim.ACCELERATION: "[length] / [time] ** 2",
    Dim.ANGULAR_VELOCITY: "1 / [time]",
    Dim.FORCE: "[mass] * [length] / [time] ** 2",
    Dim.ENERGY: "[mass] * [length] ** 2 / [time] ** 2",
    Dim.PRESSURE: "[mass] / [length] / [time] ** 2",
    Dim.DENSITY: "[mass] / [length] ** 3",
    Dim.INERTIA: "[mass] * [length] ** 2",
    Dim.STIFFNESS: "[mass] / [time] ** 2",
    Dim.DAMPING: "[mass] / [length] ** 2 / [time]",
    Dim.DRAG: "[mass] / [time]",
    Dim.POTENTIAL: "[mass] * [length] ** 2 / [time] ** 3 / [current]",
}
_SI_UNIT = {
    Dim.DIMENSIONLESS: "", Dim.LENGTH: "m", Dim.AREA: "m^2", Dim.VOLUME: "m^3", Dim.TIME: "s",
    Dim.MASS: "kg", Dim.VELOCITY: "m/s", Dim.ACCELERATION: "m/s^2", Dim.ANGULAR_VELOCITY: "1/s",
    Dim.FORCE: "N", Dim.ENERGY: "J", Dim.PRESSURE: "Pa", Dim.DENSITY: "kg/m^3",
    Dim.INERTIA: "kg m^2", Dim.STIFFNESS: "N/m", Dim.DAMPING: "N s/m^3", Dim.DRAG: "kg/s", Dim.POTENTIAL: "V",
}


_NUMBER = r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_QUANTITY = re.compile(rf"^\s*(?P<number>{_NUMBER})\s*(?P<unit>(?:[^\W\d_]|1\s*/).*?)?\s*$")


def split_quantity(text: str) -> tuple[float, str] | None:
    """A quantity string ("1 MPa", "5nm", "3") as (number, unit text; "" for a bare number),
    None when it is not one; the unit is not checked (QuantitySpec.parse does that)."""
    match = _QUANTITY.match(text)
    return (float(match["number"]), (match["unit"] or "").strip()) if match else None


@dataclass(frozen=True)
class QuantitySpec:
    """Dimension of a config quantity and the unit it is displayed in."""

    dim: Dim
    display: str
    limit: float | None = None  # largest magnitude (SI) that makes sense for the quantity

    def parse(self, value: Any) -> float:
        """Unit string or SI number -> finite SI float; raises a pydantic error naming what is
        allowed. A string is a number followed by a unit ("5 nm", "5nm", "200 1/ns") or a bare
        number; anything pint would only half-read ("5..nm", "nm", "inf nm") is refused."""
        if isinstance(value, bool):
            raise self._error(value, "a boolean is not a quantity")
        if isinstance(value, (int, float)):
            return self._finite(float(value), value)
        if not isinstance(value, str):
            raise self._error(value, f"got a {type(value).__name__}")
        match = _QUANTITY.match(value)
        if match is None and re.match(r"\s*[+-]?(inf|nan)", value, re.IGNORECASE):
            raise self._error(value, "not a finite number")
        if match is None:
            raise self._error(value, "not a number followed by a unit")
        number = float(match["number"])
        if not match["unit"]:
            return self._finite(number, value)
        try:
            unit = registry().parse_units(match["unit"])
        except (pint.errors.PintError, ValueError, TypeError, AttributeError, SyntaxError) as exc:
            raise self._error(value, f"unknown unit {match['unit']!r} ({exc})") from None
        q = registry().Quantity(number, unit)
        if q.dimensionality != registry().get_dimensionality(_PINT_DIM[self.dim]):
            raise self._error(value, f"its dimension is {q.dimensionality}")
        si = float(q.to_base_units().magnitude) if self.dim is not Dim.DIMENSIONLESS else float(q.to("").magnitude)
        return self._finite(float(f"{si:.15g}"), value)  # drop the last-bit noise ("2000 nm" == 2e-6)

    def _finite(self, si: float, value: Any) -> float:
        if not math.isfinite(si):
            raise self._error(value, "not a finite number")
        if self.limit is not None and abs(si) > self.limit:
            raise self._error(value, f"{si:g} {_SI_UNIT[self.dim]} is far outside the scale this value has (at most "
                                     f"{self.limit:g} {_SI_UNIT[self.dim]}); a plain number is read in SI units")
        return si

    def format(self, value_si: float) -> str:
        """SI float -> unit string in the display unit, e.g. '0.5 nm'."""
        if self.dim is Dim.DIMENSIONLESS:
            return f"{value_si:.12g}"
        q = registry().Quantity(value_si, _SI_UNIT[self.dim].replace("^", "**")).to(self.display)
        return f"{q.magnitude:.12g} {self.display}"

    def _error(self, value: Any, why: str) -> PydanticCustomError:
        return PydanticCustomError(
            "quantity",
            "expected {what} (a unit string such as '1 {unit}' or a number in SI {si}); "
            "{why}",
            {"what": self.dim.name.lower().replace("_", " "), "unit": self.display,
             "si": _SI_UNIT[self.dim] or "units", "why": why},
        )


class Section(BaseModel):
    """Base of every config section: frozen, unknown keys forbidden."""

    model_config = ConfigDict(frozen=True, extra="forbid")


def quantity(dim: Dim, display: str, limit: float | None = None) -> Any:
    """Annotated float type for a config quantity of dimension `dim`, printed in `display`, at
    most `limit` (SI) in magnitude."""
    spec = QuantitySpec(dim, display, limit)
    return Annotated[float, BeforeValidator(spec.parse), spec]


Length = quantity(Dim.LENGTH, "nm", limit=1e-3)  # the nanometre world: a film is at most a millimetre
MacroLength = quantity(Dim.LENGTH, "mm")  # a sensor's electrodes
Time = quantity(Dim.TIME, "ps")
WallTime = quantity(Dim.TIME, "min")  # of the computer, not of the simulation
Velocity = quantity(Dim.VELOCITY, "m/s")
Pressure = quantity(Dim.PRESSURE, "MPa")
Force = quantity(Dim.FORCE, "nN")
Density = quantity(Dim.DENSITY, "kg/m^3")
Energy = quantity(Dim.ENERGY, "J")
Rate = quantity(Dim.ANGULAR_VELOCITY, "1/ns")
Stiffness = quantity(Dim.STIFFNESS, "N/m")
Damping = quantity(Dim.DAMPING, "N*s/m^3")
Drag = quantity(Dim.DRAG, "kg/s")
Potential = quantity(Dim.POTENTIAL, "mV", limit=10.0)  # a surface potential: tens of mV

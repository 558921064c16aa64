"""Physical quantities in configs: unit strings parsed by pint, stored as SI floats.

A config value of a quantity type is either a unit string ("5 nm", "0.5 m/s", "10 MPa",
"0.5 ps") or a plain number, read as SI. The model stores the SI float; the annotation carries the
dimension and the unit used to print it back (`taichi-dem validate`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Annotated, Any

import pint
from pydantic import BeforeValidator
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
}
_SI_UNIT = {
    Dim.DIMENSIONLESS: "", Dim.LENGTH: "m", Dim.AREA: "m^2", Dim.VOLUME: "m^3", Dim.TIME: "s",
    Dim.MASS: "kg", Dim.VELOCITY: "m/s", Dim.ACCELERATION: "m/s^2", Dim.ANGULAR_VELOCITY: "1/s",
    Dim.FORCE: "N", Dim.ENERGY: "J", Dim.PRESSURE: "Pa", Dim.DENSITY: "kg/m^3",
    Dim.INERTIA: "kg m^2", Dim.STIFFNESS: "N/m", Dim.DAMPING: "N s/m^3",
}


@dataclass(frozen=True)
class QuantitySpec:
    """Dimension of a config quantity and the unit it is displayed in."""

    dim: Dim
    display: str

    def parse(self, value: Any) -> float:
        """Unit string or SI number -> SI float; raises a pydantic error naming what is allowed."""
        if isinstance(value, bool):
            raise self._error(value, "a boolean is not a quantity")
        if isinstance(value, (int, float)):
            return float(value)
        if not isinstance(value, str):
            raise self._error(value, f"got a {type(value).__name__}")
        try:
            q = registry().Quantity(value)
        except (pint.errors.PintError, ValueError, TypeError, AttributeError, SyntaxError) as exc:
            raise self._error(value, f"not a quantity ({exc})") from None
        if not isinstance(q, pint.Quantity):  # a bare number in a string, e.g. "5"
            return float(q)
        if q.dimensionality != registry().get_dimensionality(_PINT_DIM[self.dim]):
            raise self._error(value, f"its dimension is {q.dimensionality}")
        si = float(q.to_base_units().magnitude) if self.dim is not Dim.DIMENSIONLESS else float(q.to("").magnitude)
        return float(f"{si:.15g}")  # drop the last-bit noise of the unit conversion ("2000 nm" == 2e-6)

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


def quantity(dim: Dim, display: str) -> Any:
    """Annotated float type for a config quantity of dimension `dim`, printed in `display`."""
    spec = QuantitySpec(dim, display)
    return Annotated[float, BeforeValidator(spec.parse), spec]


Length = quantity(Dim.LENGTH, "nm")
Time = quantity(Dim.TIME, "ps")
Velocity = quantity(Dim.VELOCITY, "m/s")
Pressure = quantity(Dim.PRESSURE, "MPa")
Force = quantity(Dim.FORCE, "nN")
Density = quantity(Dim.DENSITY, "kg/m^3")
Energy = quantity(Dim.ENERGY, "J")
Rate = quantity(Dim.ANGULAR_VELOCITY, "1/ns")
Stiffness = quantity(Dim.STIFFNESS, "N/m")
Damping = quantity(Dim.DAMPING, "N*s/m^3")

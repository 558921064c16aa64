"""Oscillatory solvation force of the structured water between TiO2 cores
(docs/models/solvation.md):

    F_solv = F_0 cos(2 pi D / p) exp(-D / p),   F_0 = solvation_force + solvation_force_slope R_c,

for core gap D >= solvation_min_gap (else 0), out to the model's reach; R_c = 2 r_1 r_2 / (r_1 + r_2)
the harmonic core radius (2 r_1 for a wall). Kernel units: D, R_c, p in nm, forces ag nm/ps^2.

solvation_cutoff (default 1.5 nm, about 7 periods: the envelope exp(-D/p) is below 1e-3 there) is
the core gap the force reaches at least: the neighbour reach covers it, and where the menisci
reach farther (humid scenes) the force acts out to them, as before. Without it a dry scene cut the
force at the menisci's short reach, 0.31 nm nominal gap, a jump of 0.24 nN for an 11.5 nm pair,
an energy error that a smaller time step did not remove.
"""
import math
from typing import Annotated

import taichi as ti
from pydantic import Field, StrictBool, model_validator

from taichi_dem.physics.law import Key, arithmetic, geometric
from taichi_dem.quantity import Force, Length, Section, Stiffness
from taichi_dem.units import Dim

NAME = "solvation"
BIT = 2
CUTOFF = "solvation_cutoff"  # the core gap it reaches at least: the neighbour list reaches it
KEYS = (Key("solvation_force", Dim.FORCE, mix=geometric),
        Key("solvation_force_slope", Dim.STIFFNESS, mix=geometric),
        Key("solvation_period", Dim.LENGTH, mix=arithmetic),
        Key("solvation_min_gap", Dim.LENGTH, mix=arithmetic),
        Key("solvation_cutoff", Dim.LENGTH, mix=arithmetic, table=False))  # sets the reach only


class Config(Section):
    """F_0 = solvation_force + solvation_force_slope x R_c, period p, smallest and cutoff core gap."""

    solvation: StrictBool = True
    solvation_force: Force = -11.0e-9
    solvation_force_slope: Stiffness = -2.4
    solvation_period: Annotated[Length, Field(gt=0)] = 0.21e-9
    solvation_min_gap: Annotated[Length, Field(ge=0)] = 0.0525e-9
    solvation_cutoff: Annotated[Length, Field(gt=0)] = 1.5e-9

    @model_validator(mode="after")
    def _cutoff_beyond_min_gap(self) -> "Config":
        if self.solvation_cutoff <= self.solvation_min_gap:
            raise ValueError(f"solvation_cutoff = {self.solvation_cutoff:.4g} m must exceed solvation_min_gap = "
                             f"{self.solvation_min_gap:.4g} m")
        return self


def idle(values: dict[str, float]) -> str | None:
    """Why the law exerts no force with one pair's SI values (None: it can): F_0 = 0 at every R_c."""
    if values["solvation_force"] == 0.0 and values["solvation_force_slope"] == 0.0:
        return "solvation_force = solvation_force_slope = 0"
    return None


@ti.func
def force(core_gap, r_core, f0_const, f0_slope, period, min_gap):
    """F_solv at core gap D (nm) for harmonic core radius R_c (nm); 0 below min_gap."""
    f = 0.0
    if core_gap >= min_gap:
        f = (f0_const + f0_slope * r_core) * ti.cos(2.0 * math.pi * core_gap / period) * ti.exp(-core_gap / period)
    return f


@ti.func
def normal(c, P: ti.template(), M: ti.template()):
    return force(c.core_gap, c.r_c, P.solvation_force, P.solvation_force_slope, P.solvation_period,
                 P.solvation_min_gap)

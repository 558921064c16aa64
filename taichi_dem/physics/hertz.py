"""Hertz repulsion of the shelled DEM spheres, its stiffness calibrated from the adhesion
(docs/models/hertz.md), and the particle keys every law shares: density and the two shells.

    F_rep = k_n sqrt(R* delta) delta  (delta > 0),   k_n = -F_adh(s = 0) / (sqrt(R*) delta_h^1.5),

F_adh(s = 0) the capillary + solvation force at the nominal centre distance, whichever of them
are switched on, so that an isolated pair rests at the nominal distance. Always on.
"""
from typing import Annotated

import taichi as ti
from pydantic import Field

from taichi_dem.physics import capillary, solvation
from taichi_dem.physics.law import Key
from taichi_dem.quantity import Density, Length, Section
from taichi_dem.units import Dim

NAME = None  # always on
BIT = 0
KEYS = (Key("density", Dim.DENSITY, "component", table=False),
        Key("water_shell", Dim.LENGTH, "run", table=False),
        Key("contact_shell", Dim.LENGTH, "run", table=False))


class Config(Section):
    """The particle: density of the DEM sphere (its mass comes from the DEM radius), the water
    shell (nominal radius - core radius) and the contact shell (DEM radius - nominal radius)."""

    density: Annotated[Density, Field(gt=0)] = 4230.0  # per component: [contact.A] / [contact.B]
    water_shell: Annotated[Length, Field(ge=0)] = 0.285e-9
    contact_shell: Annotated[Length, Field(gt=0)] = 0.075e-9


@ti.func
def calibrated_stiffness(f_adh_nominal, r_star, delta_h):
    """k_n so that repulsion balances adhesion at the nominal distance (delta = delta_h):
    k_n = -F_adh(s = 0) / (sqrt(R*) delta_h^1.5). F_adh in force units (< 0), lengths nm."""
    return -f_adh_nominal / (ti.sqrt(r_star) * delta_h ** 1.5)


@ti.func
def repulsion_stiffness(c, P: ti.template(), M: ti.template()):
    """k_n of a contact (ContactT at s = 0), calibrated from capillary + solvation at s = 0 whichever
    terms are on (the capillary law needs the table, so the calibration is the same at every switch)."""
    f_adh_0 = capillary.normal(c, P, M) + solvation.normal(c, P, M)
    return calibrated_stiffness(f_adh_0, c.r_star, M.shape[None].delta_h)


@ti.func
def normal(c, P: ti.template(), M: ti.template()):
    """F_rep = k_n sqrt(R* delta) delta for delta > 0, else 0 (k_n in ag/(nm ps^2), lengths nm)."""
    return c.k_n * ti.sqrt(c.r_star * ti.max(c.delta, 0.0)) * ti.max(c.delta, 0.0)

"""Viscous normal damping of a DEM contact (docs/models/damping.md):

    F_damp = -gamma_n (2 R*)^2 v_n   while the DEM spheres overlap (delta > 0),

v_n the normal relative velocity (> 0 separating). Kernel units: gamma_n ag/(nm^2 ps).
"""
from typing import Annotated

import taichi as ti
from pydantic import Field, StrictBool

from taichi_dem.physics.law import Key, arithmetic
from taichi_dem.quantity import Damping, Section
from taichi_dem.units import Dim

NAME = "damping"
BIT = 8
KEYS = (Key("damping_coefficient", Dim.DAMPING, mix=arithmetic),)


class Config(Section):
    """gamma_n, N s/m^3."""

    damping: StrictBool = True
    damping_coefficient: Annotated[Damping, Field(ge=0)] = 5e6


def idle(values: dict[str, float]) -> str | None:
    """Why the law exerts no force with one pair's SI values (None: it can): gamma_n = 0."""
    return "damping_coefficient = 0" if values["damping_coefficient"] == 0.0 else None


@ti.func
def force(gamma_n, r_star, v_n):
    """-gamma_n (2 R*)^2 v_n."""
    return -gamma_n * (2.0 * r_star) ** 2 * v_n


@ti.func
def normal(c, P: ti.template(), M: ti.template()):
    f = 0.0
    if c.delta > 0.0:
        f = force(P.damping_coefficient, c.r_star, c.v_n)
    return f

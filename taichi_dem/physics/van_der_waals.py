"""Van der Waals attraction of the cores (docs/models/van_der_waals.md), off by default:

    F_vdW = -A R* / (6 D^2),   D = max(core gap, vdw_min_gap),   0 for core gap >= vdw_cutoff,

A the Hamaker constant, R* the reduced DEM radius. Kernel units: A ag nm^2/ps^2, lengths nm.
"""
from typing import Annotated

import taichi as ti
from pydantic import Field, StrictBool

from taichi_dem.physics.law import Key, arithmetic, geometric
from taichi_dem.quantity import Energy, Length, Section
from taichi_dem.units import Dim

NAME = "van_der_waals"
CUTOFF = "vdw_cutoff"  # the core gap it is cut at: the neighbour list reaches it
BIT = 4
KEYS = (Key("hamaker", Dim.ENERGY, mix=geometric),
        Key("vdw_min_gap", Dim.LENGTH, mix=arithmetic),
        Key("vdw_cutoff", Dim.LENGTH, mix=arithmetic))


class Config(Section):
    """Hamaker constant, the core gap it is clamped at below, and the core gap it is cut at."""

    van_der_waals: StrictBool = False
    hamaker: Annotated[Energy, Field(gt=0)] = 1.5e-19
    vdw_min_gap: Annotated[Length, Field(gt=0)] = 0.4e-9
    vdw_cutoff: Annotated[Length, Field(gt=0)] = 2.0e-9


@ti.func
def force(hamaker, r_star, core_gap, min_gap, cutoff):
    """-A R* / (6 D^2) with D = max(core_gap, min_gap), 0 beyond cutoff."""
    f = 0.0
    if core_gap < cutoff:
        d = ti.max(core_gap, min_gap)
        f = -hamaker * r_star / (6.0 * d * d)
    return f


@ti.func
def normal(c, P: ti.template(), M: ti.template()):
    return force(P.hamaker, c.r_star, c.core_gap, P.vdw_min_gap, P.vdw_cutoff)

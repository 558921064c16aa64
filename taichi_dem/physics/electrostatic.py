"""Screened-Coulomb (DLVO double-layer) force between charged cores in an electrolyte
(docs/models/electrostatic.md), off by default: the weak-overlap, low-potential (Debye-Hueckel)
form in the Derjaguin approximation (linear superposition),

    F_el = 4 pi eps_r eps_0 kappa psi_i psi_j R_eff exp(-kappa D),   kappa = 1 / debye_length,

D = max(core gap, 0), R_eff = r_1 r_2 / (r_1 + r_2) of the cores (the core radius for a wall),
psi the surface potential of each particle's component (like charges repel: F > 0); cut at the
core gap electrostatic_cutoff. A wall carries the potential of the particle it touches. Kernel
units: the pair prefactor 4 pi eps_r eps_0 kappa psi_i psi_j in ag/ps^2 (N/m), lengths nm.
"""
import math
from typing import Annotated

import taichi as ti
from pydantic import Field, StrictBool

from taichi_dem.physics.law import Key, product
from taichi_dem.quantity import Length, Potential, Section
from taichi_dem.units import Dim, to_kernel

NAME = "electrostatic"
CUTOFF = "electrostatic_cutoff"  # the core gap it is cut at: the neighbour list reaches it
BIT = 64
VACUUM_PERMITTIVITY = 8.8541878128e-12  # F/m
KEYS = (Key("surface_potential", Dim.POTENTIAL, "component", mix=product),
        Key("debye_length", Dim.LENGTH, "run"),
        Key("relative_permittivity", Dim.DIMENSIONLESS, "run"),
        Key("electrostatic_cutoff", Dim.LENGTH, "run"))
FIELDS = ("coulomb_prefactor", "debye_length", "electrostatic_cutoff")


class Config(Section):
    """Surface potential per component, the medium's Debye length and relative permittivity, and
    the core gap beyond which the force is left out (a few Debye lengths)."""

    electrostatic: StrictBool = False
    surface_potential: Potential = -0.03
    debye_length: Annotated[Length, Field(gt=0)] = 1.0e-9
    relative_permittivity: Annotated[float, Field(gt=0)] = 78.5
    electrostatic_cutoff: Annotated[Length, Field(gt=0)] = 5.0e-9


def convert(values: dict[str, float]) -> dict[str, float]:
    """values["surface_potential"] is the pair's product psi_i psi_j (V^2, mixing rule `product`)."""
    prefactor = 4.0 * math.pi * values["relative_permittivity"] * VACUUM_PERMITTIVITY * \
        values["surface_potential"] / values["debye_length"]  # N/m
    return {"coulomb_prefactor": to_kernel(prefactor, Dim.STIFFNESS),
            "debye_length": to_kernel(values["debye_length"], Dim.LENGTH),
            "electrostatic_cutoff": to_kernel(values["electrostatic_cutoff"], Dim.LENGTH)}


def idle(values: dict[str, float]) -> str | None:
    """Why the law exerts no force with one pair's SI values (None: it can): psi_i psi_j = 0."""
    return "surface_potential = 0" if values["surface_potential"] == 0.0 else None


@ti.func
def force(prefactor, r_eff, core_gap, debye_length, cutoff):
    """prefactor R_eff exp(-D / debye_length), D = max(core_gap, 0); 0 beyond cutoff."""
    f = 0.0
    if core_gap < cutoff:
        f = prefactor * r_eff * ti.exp(-ti.max(core_gap, 0.0) / debye_length)
    return f


@ti.func
def normal(c, P: ti.template(), M: ti.template()):
    return force(P.coulomb_prefactor, 0.5 * c.r_c, c.core_gap, P.debye_length, P.electrostatic_cutoff)

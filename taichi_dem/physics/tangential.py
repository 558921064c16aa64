"""Saw-tooth tangential friction of a DEM contact (docs/models/tangential.md):

    k_t = tau_s A_c / lambda_t,   F_t = -k_t xi,   |F_t| capped at tau_s A_c, where xi resets to 0,

xi the accumulated tangential displacement of the second body's contact point relative to the
first's (turned into the current contact plane every step), A_c the DEM contact circle,
tau_s the shear strength, lambda_t the slip length. Kernel units.
"""
from typing import Annotated

import numpy as np
import taichi as ti
from pydantic import Field, StrictBool

from taichi_dem.physics.geometry import rotate_into_plane
from taichi_dem.physics.law import Key, arithmetic, harmonic
from taichi_dem.quantity import Length, Pressure, Section
from taichi_dem.units import Dim

NAME = "tangential"
BIT = 16
KEYS = (Key("shear_strength", Dim.PRESSURE, mix=harmonic),
        Key("slip_length", Dim.LENGTH, mix=arithmetic))
SPHERE_ROTATION = 3.5  # (1 + m a^2 / I) of a solid sphere: a tangential spring also turns it


class Config(Section):
    """tau_s (Pa) and lambda_t."""

    tangential: StrictBool = True
    shear_strength: Annotated[Pressure, Field(gt=0)] = 0.65e9
    slip_length: Annotated[Length, Field(gt=0)] = 0.5e-9


def spring(P: dict[str, float], area: np.ndarray) -> np.ndarray:
    """k_t = tau_s A_c / lambda_t (ag/ps^2) of contact circles of area A_c (nm^2), for the time
    step: the spring turns both bodies too, so its oscillator is SPHERE_ROTATION k_t on the
    reduced mass."""
    return P["shear_strength"] * area / P["slip_length"]


@ti.func
def sawtooth(xi, f_max, slip_length):
    """Force on the second body and new xi of the saw-tooth spring k_t = f_max / slip_length."""
    k_t = f_max / slip_length
    force = -k_t * xi
    new_xi = xi
    magnitude = k_t * xi.norm()
    if magnitude > f_max:
        force = force * (f_max / magnitude)
        new_xi = xi * 0.0
    return force, new_xi


@ti.func
def force(xi, v_c, n, area, P: ti.template(), dt):
    """(F_t on the second body, new xi) after a step dt of the contact point velocity v_c."""
    turned = rotate_into_plane(xi, n) + (v_c - v_c.dot(n) * n) * dt
    return sawtooth(turned, P.shear_strength * area, P.slip_length)

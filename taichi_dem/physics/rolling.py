"""Elastic-plastic rolling resistance (EPSD2, Iwashita and Oda; docs/models/rolling.md):

    k_r = k_t R*^2,   M_r = -k_r theta,   |M_r| capped at m_r = tau_r A_c R*, theta cut back to m_r / k_r,

theta (rad, in the contact plane) the accumulated rolling rotation of the first body relative to
the second, k_t = tau_s A_c / lambda_t the tangential spring (tangential.py's keys), tau_r the
rolling strength. A torque below m_r is held without creep. Kernel units.
"""
from typing import Annotated

import numpy as np
import taichi as ti
from pydantic import Field, StrictBool

from taichi_dem.physics import tangential
from taichi_dem.physics.geometry import rotate_into_plane
from taichi_dem.physics.law import Key, harmonic
from taichi_dem.quantity import Pressure, Section
from taichi_dem.units import Dim

NAME = "rolling"
BIT = 32
KEYS = (Key("rolling_strength", Dim.PRESSURE, mix=harmonic),)


class Config(Section):
    """tau_r (Pa)."""

    rolling: StrictBool = True
    rolling_strength: Annotated[Pressure, Field(gt=0)] = 0.25e9


def spring(P: dict[str, float], area: np.ndarray, r_star: np.ndarray) -> np.ndarray:
    """k_r = k_t R*^2 (torque per rad) of contacts of area A_c (nm^2) and R* (nm), for the time step."""
    return tangential.spring(P, area) * r_star**2


@ti.func
def stiffness(area, r_star, P: ti.template()):
    """k_r = k_t R*^2 of a contact of circle area `area` (nm^2)."""
    return P.shear_strength * area / P.slip_length * r_star * r_star


@ti.func
def spring_torque(theta, m_r, k_r):
    """(torque on the first body, new theta) of the capped rolling spring."""
    torque = -k_r * theta
    new_theta = theta
    magnitude = torque.norm()
    if magnitude > m_r:
        torque = torque * (m_r / magnitude)
        new_theta = theta * (m_r / magnitude)
    return torque, new_theta


@ti.func
def torque(theta, w_rel, n, area, r_star, P: ti.template(), dt):
    """(rolling torque on the first body, new theta) after a step dt of the relative spin
    w_rel = omega_1 - omega_2, whose part in the contact plane winds up the spring."""
    wound = rotate_into_plane(theta, n) + (w_rel - w_rel.dot(n) * n) * dt
    return spring_torque(wound, P.rolling_strength * area * r_star, stiffness(area, r_star, P))

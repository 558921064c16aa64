"""SI <-> kernel units, used only at the edges (config parsing, file I/O).

Kernels work in nm, ps and ag (1 ag = 1e-21 kg). Derived kernel units:

=====================  ==========================  ================
quantity               kernel unit                 SI value
=====================  ==========================  ================
length                 nm                          1e-9 m
time                   ps                          1e-12 s
mass                   ag                          1e-21 kg
velocity               nm/ps                       1e3 m/s
angular velocity       1/ps                        1e12 1/s
force                  ag nm/ps^2                  1e-6 N
energy, torque         ag nm^2/ps^2                1e-15 J
pressure, stress       ag/(nm ps^2)                1e12 Pa
density                ag/nm^3                     1e6 kg/m^3
moment of inertia      ag nm^2                     1e-39 kg m^2
electric potential     ag nm^2/(ps^3 A)            1e-3 V
=====================  ==========================  ================

A quantity is named by its dimension: exponents of (length, time, mass, current).
"""
from __future__ import annotations

from enum import Enum

import numpy as np

LENGTH_SI = 1e-9  # m per kernel length unit
TIME_SI = 1e-12  # s per kernel time unit
MASS_SI = 1e-21  # kg per kernel mass unit
BOLTZMANN = 1.380649e-23  # J/K (exact, SI 2019)


class Dim(Enum):
    """Physical dimensions as exponents of (length, time, mass, electric current); the kernel
    unit of current is the ampere, so the kernel unit of electric potential is 1 mV."""

    DIMENSIONLESS = (0, 0, 0, 0)
    LENGTH = (1, 0, 0, 0)
    AREA = (2, 0, 0, 0)
    VOLUME = (3, 0, 0, 0)
    TIME = (0, 1, 0, 0)
    MASS = (0, 0, 1, 0)
    VELOCITY = (1, -1, 0, 0)
    ACCELERATION = (1, -2, 0, 0)
    ANGULAR_VELOCITY = (0, -1, 0, 0)
    FORCE = (1, -2, 1, 0)
    ENERGY = (2, -2, 1, 0)
    PRESSURE = (-1, -2, 1, 0)
    DENSITY = (-3, 0, 1, 0)
    INERTIA = (2, 0, 1, 0)
    STIFFNESS = (0, -2, 1, 0)  # N/m
    DAMPING = (-2, -1, 1, 0)  # N s/m^3
    DRAG = (0, -1, 1, 0)  # kg/s: a force per velocity
    POTENTIAL = (2, -3, 1, -1)  # V

    @property
    def si_per_kernel(self) -> float:
        """SI value of one kernel unit of this dimension."""
        length, time, mass, _current = self.value
        return LENGTH_SI**length * TIME_SI**time * MASS_SI**mass


def to_kernel(value_si, dim: Dim):
    """Convert an SI value (scalar or array) to kernel units."""
    return np.asarray(value_si, dtype=np.float64) / dim.si_per_kernel if _is_array(value_si) \
        else float(value_si) / dim.si_per_kernel


def to_si(value_kernel, dim: Dim):
    """Convert a kernel-unit value (scalar or array) to SI."""
    return np.asarray(value_kernel, dtype=np.float64) * dim.si_per_kernel if _is_array(value_kernel) \
        else float(value_kernel) * dim.si_per_kernel


def _is_array(value) -> bool:
    return isinstance(value, (np.ndarray, list, tuple))

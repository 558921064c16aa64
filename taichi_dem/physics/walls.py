"""Walls (docs/dem.md): the substrate at z = 0 and the compaction plate at z = plate_z,
both flat, with the contact laws of the particle pairs for R* = R_i (the wall as a sphere of
infinite radius; `forces.wall_force`). Kernel units.

The plate's position, velocity and reaction force are part of the simulation state (`Plate`).
"""
from dataclasses import dataclass

SUBSTRATE = 1  # bits of the `walls` compile-time switch
PLATE = 2


@dataclass
class Plate:
    """The compaction plate: height z (nm), velocity v (nm/ps, > 0 moving up), and the z force
    the particles exert on it (ag nm/ps^2, > 0 pushing it up) after the last force evaluation."""

    z: float
    v: float = 0.0
    force: float = 0.0

    def advance(self, dt: float) -> None:
        """Move the plate for one time step dt (ps) at its velocity."""
        self.z += self.v * dt

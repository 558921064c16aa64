"""Evolving arrays: `ParticleState` and `BondTable`, dense Taichi fields in kernel units.

Structure of arrays with a fixed capacity; `n` entries are live. Conversion to and from the SI
`Snapshot` (the state.npz file) happens here and nowhere else. Floats use the backend's `real`
type (f64, or f32 in the f32 mode); integer data is i32 on every backend.
"""
from __future__ import annotations

import numpy as np
import taichi as ti

from taichi_dem import fieldpool
from taichi_dem.backend import active_backend
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel, to_si

FLAG_FROZEN = 1  # bit 0 of ParticleState.flags: the integrator leaves this particle in place
FLAG_DRIVEN = 2  # bit 1: the particle moves with its own velocity and spin whatever the forces


class CapacityError(ValueError):
    """More entries than a fixed-capacity buffer holds."""


def _padded(values: np.ndarray, capacity: int, dtype) -> np.ndarray:
    """`values` followed by zeros up to `capacity` rows."""
    values = np.asarray(values)
    out = np.zeros((capacity, *values.shape[1:]), dtype=dtype)
    out[: len(values)] = values
    return out


class ParticleState:
    """Per-particle fields, kernel units (nm, ps, ag).

    pos, vel, omega: vec3 (nm, nm/ps, 1/ps); radius (nm, nominal); mass (ag); inertia (ag nm^2);
    component, aggregate, cluster, flags: i32. `box` (nm, numpy) is the periodic box (x, y) and its height (z).
    """

    def __init__(self, capacity: int):
        if capacity < 1:
            raise CapacityError(f"particle capacity must be at least 1, got {capacity}")
        real = active_backend().real
        self.capacity = int(capacity)
        self.n = 0
        self.box = np.ones(3)
        self.plate_z = float("nan")
        for name in ("pos", "vel", "omega"):
            setattr(self, name, fieldpool.field(self, f"state.{name}", real, capacity, 3))
        for name in ("radius", "mass", "inertia"):
            setattr(self, name, fieldpool.field(self, f"state.{name}", real, capacity))
        for name in ("component", "aggregate", "cluster", "flags"):
            setattr(self, name, fieldpool.field(self, f"state.{name}", ti.i32, capacity))

    @classmethod
    def from_snapshot(cls, snap: Snapshot, capacity: int | None = None, density: float = 4230.0,
                      mass: np.ndarray | None = None, inertia: np.ndarray | None = None) -> "ParticleState":
        """Fields from an SI snapshot. Mass (kg) and moment of inertia (kg m^2) default to solid
        spheres of the nominal radius at `density` (kg/m^3); DEM models pass their own."""
        state = cls(capacity or snap.n)
        state.load(snap, density=density, mass=mass, inertia=inertia)
        return state

    def load(self, snap: Snapshot, density: float = 4230.0, mass: np.ndarray | None = None,
             inertia: np.ndarray | None = None) -> None:
        """Overwrite the live entries with a snapshot's particles."""
        if snap.n > self.capacity:
            raise CapacityError(f"{snap.n} particles exceed the state capacity {self.capacity}")
        if mass is None:
            mass = density * 4.0 / 3.0 * np.pi * snap.radius**3
        if inertia is None:
            inertia = 0.4 * np.asarray(mass) * snap.radius**2
        c = self.capacity
        self.pos.from_numpy(_padded(to_kernel(snap.pos, Dim.LENGTH), c, self._np_real))
        self.vel.from_numpy(_padded(to_kernel(snap.vel, Dim.VELOCITY), c, self._np_real))
        self.omega.from_numpy(_padded(to_kernel(snap.omega, Dim.ANGULAR_VELOCITY), c, self._np_real))
        self.radius.from_numpy(_padded(to_kernel(snap.radius, Dim.LENGTH), c, self._np_real))
        self.mass.from_numpy(_padded(to_kernel(mass, Dim.MASS), c, self._np_real))
        self.inertia.from_numpy(_padded(to_kernel(inertia, Dim.INERTIA), c, self._np_real))
        self.component.from_numpy(_padded(snap.component, c, np.int32))
        self.aggregate.from_numpy(_padded(snap.aggregate, c, np.int32))
        self.cluster.from_numpy(_padded(snap.cluster, c, np.int32))
        self.flags.from_numpy(np.zeros(c, np.int32))
        self.n = snap.n
        self.box = to_kernel(snap.box, Dim.LENGTH)
        self.plate_z = to_kernel(snap.plate_z, Dim.LENGTH)

    def to_snapshot(self, bonds: "BondTable | None" = None, meta: dict | None = None) -> Snapshot:
        """SI snapshot of the live entries (and of the bonds, when given)."""
        n = self.n
        kw = bonds.to_arrays() if bonds is not None else {}
        return Snapshot(
            pos=to_si(self.pos.to_numpy()[:n], Dim.LENGTH),
            vel=to_si(self.vel.to_numpy()[:n], Dim.VELOCITY),
            omega=to_si(self.omega.to_numpy()[:n], Dim.ANGULAR_VELOCITY),
            radius=to_si(self.radius.to_numpy()[:n], Dim.LENGTH),
            component=self.component.to_numpy()[:n], aggregate=self.aggregate.to_numpy()[:n],
            cluster=self.cluster.to_numpy()[:n],
            box=to_si(self.box, Dim.LENGTH), plate_z=to_si(self.plate_z, Dim.LENGTH),
            meta=meta or {}, **kw)

    @property
    def _np_real(self):
        return np.float32 if active_backend().real == ti.f32 else np.float64


class BondTable:
    """Sinter bridges, kernel units.

    pairs: vec2 i32 (i < j); r_sb: bridge radius (nm); length0: rest length (nm);
    force_n, force_s: stored normal and shear force (ag nm/ps^2); moment_t, moment_b: stored
    twisting and bending moment (ag nm^2/ps^2), all vec3 in the lab frame; intact: i32 (1 intact).
    """

    def __init__(self, capacity: int):
        real = active_backend().real
        self.capacity = max(int(capacity), 1)  # Taichi fields cannot have zero length
        self.n = 0
        c = self.capacity
        self.pairs = ti.Vector.field(2, ti.i32, shape=c)
        self.r_sb = ti.field(real, shape=c)
        self.length0 = ti.field(real, shape=c)
        self.force_n = ti.Vector.field(3, real, shape=c)
        self.force_s = ti.Vector.field(3, real, shape=c)
        self.moment_t = ti.Vector.field(3, real, shape=c)
        self.moment_b = ti.Vector.field(3, real, shape=c)
        self.intact = ti.field(ti.i32, shape=c)

    @classmethod
    def from_snapshot(cls, snap: Snapshot, capacity: int | None = None) -> "BondTable":
        """Bonds of a snapshot; rest lengths are the current centre distances (minimum image in
        x and y), stored force and moment history start at zero."""
        table = cls(capacity or snap.n_bonds)
        if snap.n_bonds > table.capacity:
            raise CapacityError(f"{snap.n_bonds} bonds exceed the bond capacity {table.capacity}")
        i, j = snap.bonds[:, 0], snap.bonds[:, 1]
        d = snap.pos[j] - snap.pos[i]
        d[:, :2] -= snap.box[:2] * np.round(d[:, :2] / snap.box[:2])
        real = np.float32 if active_backend().real == ti.f32 else np.float64
        c = table.capacity
        table.pairs.from_numpy(_padded(np.sort(snap.bonds, axis=1), c, np.int32))
        table.r_sb.from_numpy(_padded(to_kernel(snap.bond_r, Dim.LENGTH), c, real))
        table.length0.from_numpy(_padded(to_kernel(np.linalg.norm(d, axis=1), Dim.LENGTH), c, real))
        table.intact.from_numpy(_padded(snap.bond_intact.astype(np.int32), c, np.int32))
        for f in (table.force_n, table.force_s, table.moment_t, table.moment_b):
            f.fill(0)
        table.n = snap.n_bonds
        return table

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Snapshot keyword arrays (SI) of the live bonds."""
        m = self.n
        return {"bonds": self.pairs.to_numpy()[:m], "bond_intact": self.intact.to_numpy()[:m] != 0,
                "bond_r": to_si(self.r_sb.to_numpy()[:m], Dim.LENGTH)}

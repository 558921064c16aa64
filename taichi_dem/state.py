"""Evolving arrays: `ParticleState` and `BondTable`, dense Taichi fields in kernel units.

Structure of arrays with a fixed capacity; `n` entries are live. Conversion to and from the SI
`Snapshot` (the state.npz file) happens here and nowhere else. Floats use the backend's `real`
type (f64, or f32 in the f32 mode); integer data is i32 on every backend.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import taichi as ti
from taichi.lang.field import Field

from taichi_dem import fieldpool
from taichi_dem.backend import active_backend
from taichi_dem.measure import bond_vectors
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel, to_si

FLAG_FROZEN = 1  # bit 0 of ParticleState.flags: the integrator leaves this particle in place
FLAG_DRIVEN = 2  # bit 1: the particle moves with its own velocity and spin whatever the forces


class CapacityError(ValueError):
    """More entries than a fixed-capacity buffer holds."""


class StateFields(NamedTuple):
    """The per-particle fields as one kernel argument (a template: named tuple of pooled fields)."""

    pos: Field
    pos_lo: Field
    vel: Field
    omega: Field
    radius: Field
    mass: Field
    inertia: Field
    component: Field
    aggregate: Field
    flags: Field


class ParticleState:
    """Per-particle fields, kernel units (nm, ps, ag).

    pos, vel, omega: vec3 (nm, nm/ps, 1/ps); pos_lo: the low part of the position in the f32 mode
    (the position is pos + pos_lo, `Backend.compensated`; zero otherwise); radius (nm, nominal);
    mass (ag); inertia (ag nm^2);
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
        for name in ("pos", "pos_lo", "vel", "omega"):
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
        pos = fieldpool.padded(to_kernel(snap.pos, Dim.LENGTH), c, np.float64)
        self.pos.from_numpy(pos.astype(self._np_real))
        self.pos_lo.from_numpy((pos - pos.astype(self._np_real)).astype(self._np_real) if active_backend().compensated
                               else np.zeros_like(pos, self._np_real))
        self.vel.from_numpy(fieldpool.padded(to_kernel(snap.vel, Dim.VELOCITY), c, self._np_real))
        self.omega.from_numpy(fieldpool.padded(to_kernel(snap.omega, Dim.ANGULAR_VELOCITY), c, self._np_real))
        self.radius.from_numpy(fieldpool.padded(to_kernel(snap.radius, Dim.LENGTH), c, self._np_real))
        self.mass.from_numpy(fieldpool.padded(to_kernel(mass, Dim.MASS), c, self._np_real))
        self.inertia.from_numpy(fieldpool.padded(to_kernel(inertia, Dim.INERTIA), c, self._np_real))
        self.component.from_numpy(fieldpool.padded(snap.component, c, np.int32))
        self.aggregate.from_numpy(fieldpool.padded(snap.aggregate, c, np.int32))
        self.cluster.from_numpy(fieldpool.padded(snap.cluster, c, np.int32))
        self.flags.from_numpy(np.zeros(c, np.int32))
        self.n = snap.n
        self.box = to_kernel(snap.box, Dim.LENGTH)
        self.plate_z = to_kernel(snap.plate_z, Dim.LENGTH)

    def to_snapshot(self, bonds: "BondTable | None" = None, meta: dict | None = None) -> Snapshot:
        """SI snapshot of the live entries (and of the bonds, when given)."""
        n = self.n
        kw = bonds.to_arrays() if bonds is not None else {}
        return Snapshot(
            pos=to_si(self.positions(), Dim.LENGTH),
            vel=to_si(self.vel.to_numpy()[:n], Dim.VELOCITY),
            omega=to_si(self.omega.to_numpy()[:n], Dim.ANGULAR_VELOCITY),
            radius=to_si(self.radius.to_numpy()[:n], Dim.LENGTH),
            component=self.component.to_numpy()[:n], aggregate=self.aggregate.to_numpy()[:n],
            cluster=self.cluster.to_numpy()[:n],
            box=to_si(self.box, Dim.LENGTH), plate_z=to_si(self.plate_z, Dim.LENGTH),
            meta=meta or {}, **kw)

    def fields(self) -> StateFields:
        """The kernels' handle of the per-particle fields."""
        return StateFields(self.pos, self.pos_lo, self.vel, self.omega, self.radius, self.mass, self.inertia,
                           self.component, self.aggregate, self.flags)

    def positions(self) -> np.ndarray:
        """Positions of the live particles (nm, float64): pos + pos_lo."""
        return self.pos.to_numpy()[: self.n].astype(np.float64) + self.pos_lo.to_numpy()[: self.n].astype(np.float64)

    @property
    def _np_real(self):
        return np.float32 if active_backend().real == ti.f32 else np.float64


def _bond_types(real) -> tuple:
    vec = ti.types.vector(3, real)
    bond = ti.types.struct(i=ti.i32, j=ti.i32, intact=ti.i32, r_sb=real, length0=real, f_n=real, m_t=real,
                           normal=vec, f_s=vec, m_b=vec)
    brk = ti.types.struct(bond=ti.i32, step=ti.i32, kind=ti.i32, sigma=real, tau=real, pos=vec)
    return bond, brk


_BOND_TYPES = {ti.f64: _bond_types(ti.f64), ti.f32: _bond_types(ti.f32)}


class BondTable:
    """Sinter bridges, kernel units: a struct field `data` of `capacity` entries, `n` live.

    Per bond: particles i < j; intact (i32, 1 intact); r_sb, the bridge radius, and length0, the
    rest length (nm); the state of the beam (`physics.sinter_bridge`): the axial force f_n and
    the twisting moment m_t (along the axis) as scalars, the axis `normal` at the last update and
    the shear force f_s and bending moment m_b as lab-frame vectors (forces ag nm/ps^2, moments
    ag nm^2/ps^2), all acting on j. `breaks` (same capacity: a bridge breaks once) logs each break
    (bond, step, criterion bits, sigma and tau at the break, bond point), `n_breaks[None]` counts
    them; `take_breaks` reads the new ones.
    """

    def __init__(self, capacity: int):
        bond_t, break_t = _BOND_TYPES[active_backend().real]
        self.capacity = fieldpool.rounded(max(int(capacity), 1))  # Taichi fields cannot have zero length
        self.n = 0
        self.data = fieldpool.field(self, "bonds.data", bond_t, self.capacity)
        self.breaks = fieldpool.field(self, "bonds.breaks", break_t, self.capacity)
        self.breaks.fill(0)  # a pooled log holds another table's breaks: a checkpoint saves all of it
        self.n_breaks = fieldpool.field(self, "bonds.n_breaks", ti.i32, ())
        self.n_breaks[None] = 0
        self.breaks_read = 0
        self.pairs = np.zeros((0, 2), np.int64)

    @classmethod
    def from_snapshot(cls, snap: Snapshot, capacity: int | None = None) -> "BondTable":
        """Bonds of a snapshot; rest lengths from `bond_length0`, or the current centre distances
        (minimum image in x and y) where it is NaN; the beam state starts at zero."""
        table = cls(capacity or snap.n_bonds)
        if snap.n_bonds > table.capacity:
            raise CapacityError(f"{snap.n_bonds} bonds exceed the bond capacity {table.capacity}")
        pairs = np.sort(snap.bonds, axis=1).astype(np.int64)
        d, length0 = bond_vectors(snap)
        d = np.where((pairs[:, :1] == snap.bonds[:, :1]), d, -d)  # from pairs[:, 0] to pairs[:, 1]
        r = np.linalg.norm(d, axis=1)
        real = np.float32 if active_backend().real == ti.f32 else np.float64
        zeros = np.zeros((snap.n_bonds, 3))
        table.data.from_numpy({
            "i": fieldpool.padded(pairs[:, 0], table.capacity, np.int32), "j": fieldpool.padded(pairs[:, 1], table.capacity, np.int32),
            "intact": fieldpool.padded(snap.bond_intact.astype(np.int32), table.capacity, np.int32),
            "r_sb": fieldpool.padded(to_kernel(snap.bond_r, Dim.LENGTH), table.capacity, real),
            "length0": fieldpool.padded(to_kernel(length0, Dim.LENGTH), table.capacity, real),
            "f_n": np.zeros(table.capacity, real), "m_t": np.zeros(table.capacity, real),
            "normal": fieldpool.padded(d / np.maximum(r, 1e-300)[:, None], table.capacity, real),
            "f_s": fieldpool.padded(zeros, table.capacity, real), "m_b": fieldpool.padded(zeros, table.capacity, real)})
        table.n = snap.n_bonds
        table.pairs = pairs
        return table

    def intact(self) -> np.ndarray:
        """Intact flags of the live bonds (bool)."""
        return self.data.intact.to_numpy()[: self.n] != 0

    def take_breaks(self) -> dict[str, np.ndarray]:
        """The breaks logged since the last call, sorted by (step, bond): columns bond, step,
        kind (criterion bits), sigma, tau (kernel units) and pos (k, 3) (nm)."""
        total = int(self.n_breaks[None])
        new = slice(self.breaks_read, total)
        self.breaks_read = total
        rows = {k: v[new] for k, v in self.breaks.to_numpy().items()} if total > new.start else \
            {k: np.zeros((0, 3) if k == "pos" else 0) for k in ("bond", "step", "kind", "sigma", "tau", "pos")}
        order = np.lexsort((rows["bond"], rows["step"]))
        return {k: v[order] for k, v in rows.items()}

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Snapshot keyword arrays (SI) of the live bonds."""
        m = self.n
        data = {k: getattr(self.data, k).to_numpy()[:m] for k in ("r_sb", "length0")} if m else \
            {"r_sb": np.zeros(0), "length0": np.zeros(0)}
        return {"bonds": self.pairs.astype(np.int32), "bond_intact": self.intact(),
                "bond_r": to_si(data["r_sb"], Dim.LENGTH), "bond_length0": to_si(data["length0"], Dim.LENGTH)}

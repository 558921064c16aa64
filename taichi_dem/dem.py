"""The DEM engine: a particle state, the contact model, walls and the velocity-Verlet step.

`Simulation` owns the per-step buffers (forces, pair contributions, contact history, wall
history) and the neighbour list, and runs steps; the physics is in `physics/`, the kernels in
`forces.py` and `integrate.py`. Stability is checked at every neighbour rebuild and at the end
of every `run`: a NaN, a particle outside the box or a run-away overlap stops the run with an
`InstabilityError` that names the particle and what to change. Kernel units (nm, ps, ag).
"""
import logging
import math
from dataclasses import dataclass, replace

import numpy as np
import taichi as ti

from taichi_dem import fieldpool
from taichi_dem.backend import active_backend
from taichi_dem.config import DemSection
from taichi_dem.contact_history import ContactHistory
from taichi_dem.forces import gather, normal_force_samples, pair_forces, pair_stiffnesses, wall_stiffnesses
from taichi_dem.integrate import (SUM_BLOCKS, blocked_sum, choose_time_step, critical_period, first_unhealthy,
                                  kick_drift, kinetic_energies, stiffness_from_samples)
from taichi_dem.model import CAPILLARY, TANGENTIAL, ContactModel
from taichi_dem.neighbors import NeighborList
from taichi_dem.physics.walls import PLATE, SUBSTRATE, Plate
from taichi_dem.snapshot import Snapshot
from taichi_dem.state import ParticleState
from taichi_dem.units import Dim, to_si

log = logging.getLogger(__name__)
SPHERE_ROTATION = 3.5  # (1 + m a^2 / I) of a solid sphere: a tangential spring also turns it


class InstabilityError(RuntimeError):
    """The integration became unstable; the message says where and what to change."""


@dataclass(frozen=True)
class TimeStep:
    """dt (ps) and where it comes from: the period (ps) of the stiffest oscillator k_max
    (ag/ps^2) on the lightest mass m_min (ag); safety = dt / period."""

    dt: float
    period: float
    k_max: float
    m_min: float

    @property
    def safety(self) -> float:
        return self.dt / self.period

    def describe(self) -> dict:
        return {"dt_s": to_si(self.dt, Dim.TIME), "period_s": to_si(self.period, Dim.TIME),
                "safety": self.safety, "k_max_N_per_m": to_si(self.k_max, Dim.STIFFNESS),
                "m_min_kg": to_si(self.m_min, Dim.MASS)}


def time_step_for(model: ContactModel, radii_nm: np.ndarray, cfg: DemSection) -> TimeStep:
    """Time step from the stiffest contact (pairs of the smallest to largest radii present and
    wall contacts, at overlaps up to twice the nominal one, plus the tangential spring with the
    rotation it drives) on the lightest particle; checked against dem.time_step when given."""
    radii = np.unique(np.quantile(np.asarray(radii_nm, float), [0.0, 0.25, 0.5, 0.75, 1.0]))
    a, b = np.meshgrid(radii, np.append(radii, -1.0), indexing="ij")  # -1: a wall
    gaps = np.linspace(-model.delta_h, model.reach, 600)
    forces = _normal_forces(model, a.ravel(), b.ravel(), gaps, model.terms)
    # the capillary force drops to zero where the meniscus ruptures: a jump, not a spring
    bridge = forces - _normal_forces(model, a.ravel(), b.ravel(), gaps, model.terms & ~CAPILLARY)
    gone = np.abs(bridge) <= 1e-9 * max(float(np.abs(bridge).max()), 1e-300)
    rupture = ~gone[:, :-1] & gone[:, 1:]
    repulsion = _normal_forces(model, a.ravel(), b.ravel(), np.array([-model.delta_h, 0.0]), 0)
    if not (repulsion[:, 0] > 0).all():
        raise ValueError("contact model: the adhesion at the nominal centre distance is not attractive, so the "
                         "calibrated repulsion stiffness k_n is not positive; check contact.relative_humidity and "
                         "contact.solvation_force")
    k_max = stiffness_from_samples(gaps, forces, ~rupture)
    if model.terms & TANGENTIAL:  # wall contact of the largest particle at twice the nominal overlap
        r_dem = radii[-1] + model.contact_shell
        area = math.pi * (r_dem**2 - (r_dem - 2 * model.delta_h) ** 2)
        k_max = max(k_max, SPHERE_ROTATION * model.tau_s * area / model.slip_length)
    m_min = float(model.mass(radii[0]))
    period = critical_period(k_max, m_min)
    given = None if cfg.time_step == "auto" else cfg.time_step / 1e-12
    dt = choose_time_step(period, given, cfg.time_step_safety, cfg.max_safety, cfg.allow_unstable_time_step)
    return TimeStep(dt, period, k_max, m_min)


def _normal_forces(model: ContactModel, r_i: np.ndarray, r_j: np.ndarray, gaps: np.ndarray, terms: int) -> np.ndarray:
    """Normal force (kernel units) of resting pairs r_i, r_j (nm; r_j <= 0 a wall) at nominal gaps:
    rows pairs, columns gaps."""
    ri = np.repeat(r_i, len(gaps)).astype(np.float64)
    rj = np.repeat(r_j, len(gaps)).astype(np.float64)
    s = np.tile(gaps, len(r_i)).astype(np.float64)
    out = np.zeros_like(s)
    params, grid = model.fields(out, 1.0)
    normal_force_samples(ri, rj, s, out, model.table.values, grid, params, terms)
    return out.reshape(len(r_i), len(gaps))


def dem_state(snap: Snapshot, model: ContactModel, capacity: int | None = None) -> ParticleState:
    """ParticleState of a snapshot with the masses and inertias of the model's DEM spheres."""
    r_nm = snap.radius * 1e9
    return ParticleState.from_snapshot(snap, capacity, mass=to_si(model.mass(r_nm), Dim.MASS),
                                       inertia=to_si(model.inertia(r_nm), Dim.INERTIA))


class Simulation:
    """Velocity-Verlet DEM of the non-bonded model on a ParticleState.

    dt in ps; skin (nm) of the neighbour list; substrate at z = 0 when `substrate`; a `Plate`
    when given; background_damping (1/ps) damps velocities and spins. `max_overlap` (nm): a DEM
    overlap beyond it stops the run (default: the cores touch).
    """

    def __init__(self, state: ParticleState, model: ContactModel, dt: float, *, skin: float = 0.5,
                 substrate: bool = True, plate: Plate | None = None, background_damping: float = 0.0,
                 pairs_per_particle: float = 16.0, max_overlap: float | None = None):
        backend = active_backend()
        self.state, self.model, self.dt = state, model, float(dt)
        self.plate = plate
        self.skin = float(skin)
        self.background_damping = float(background_damping)
        self.max_overlap = model.max_overlap if max_overlap is None else float(max_overlap)
        self.walls = (SUBSTRATE if substrate else 0) | (PLATE if plate is not None else 0)
        c, fr = state.capacity, backend.force_real
        self.force = fieldpool.field(self, "dem.force", fr, c, 3)
        self.torque = fieldpool.field(self, "dem.torque", fr, c, 3)
        self.sub_fz = fieldpool.field(self, "dem.sub_fz", fr, c)
        self.plate_fz = fieldpool.field(self, "dem.plate_fz", fr, c)
        self.scratch = fieldpool.field(self, "dem.scratch", ti.f64, c)
        self.xi_wall = fieldpool.field(self, "dem.xi_wall", backend.real, (c, 2), 3)
        self.k_wall = fieldpool.field(self, "dem.k_wall", fr, c)
        self.blocks = fieldpool.field(self, "dem.blocks", ti.f64, SUM_BLOCKS)
        self.overlap = fieldpool.field(self, "dem.overlap", ti.f64, ())
        for f in (self.sub_fz, self.plate_fz, self.xi_wall):
            f.fill(0)
        self.params, self.grid = model.fields(self, self.dt)
        wall_stiffnesses(state.n, state.radius, self.k_wall, model.table.values, self.grid, self.params)
        self.nlist = NeighborList.for_state(state, reach=model.reach, skin=self.skin,
                                            pairs_per_particle=pairs_per_particle)
        self.history = ContactHistory(self.nlist)
        self.pair_capacity = 0
        self.steps, self.time, self.rebuilds = 0, 0.0, 0
        self.overlap[None] = -1.0
        self.last_overlap = -1.0
        self.rebuild()
        self._forces(kick=False)

    # --- stepping -------------------------------------------------------------------------
    def run(self, steps: int, check: bool = True) -> None:
        """Advance `steps` time steps; the state is checked at every neighbour rebuild and, when
        `check`, at the end (callers stepping one step at a time may leave that to the rebuilds)."""
        s = self.state
        decay = math.exp(-0.5 * self.background_damping * self.dt)
        limit = (0.5 * self.skin) ** 2
        self.last_overlap = -1.0
        for _ in range(int(steps)):
            if self.plate is not None:
                self.plate.advance(self.dt)
            moved = kick_drift(s.n, s.pos, s.vel, s.omega, self.force, self.torque, s.mass, s.inertia, s.flags,
                               self.dt, decay, self.nlist.pos_at_build)
            if not moved <= limit:  # also when NaN
                self.check()
                self.rebuild()
            self._forces(decay)
            self.steps += 1
            self.time += self.dt
        if check:
            self.check()

    def rebuild(self) -> None:
        """Rebuild the neighbour list (and its column index), carrying the contact history over."""
        self.history.save(self.nlist)
        self.nlist.build(self.state)
        self.nlist.build_columns()
        self.history.remap(self.nlist)
        if self.pair_capacity != self.nlist.pair_capacity:
            fr = active_backend().force_real
            self.pair_capacity = self.nlist.pair_capacity
            self.f_pair = fieldpool.field(self, "dem.f_pair", fr, self.pair_capacity, 3)
            self.tq_i = fieldpool.field(self, "dem.tq_i", fr, self.pair_capacity, 3)
            self.tq_j = fieldpool.field(self, "dem.tq_j", fr, self.pair_capacity, 3)
            self.k_n = fieldpool.field(self, "dem.k_n", fr, self.pair_capacity)
        pair_stiffnesses(self.nlist.n_pairs, self.nlist.pairs, self.state.radius, self.k_n, self.model.table.values,
                         self.grid, self.params)
        self.rebuilds += 1

    def _forces(self, decay: float = 1.0, kick: bool = True) -> None:
        """Forces and torques of the current positions, then (when `kick`) the second half kick."""
        self.pair_kernel()
        self.gather_kernel(decay, kick)

    def pair_kernel(self, terms: int | None = None) -> None:
        """The pair-force kernel on the current list (`terms`: another bit mask of the model's
        terms, for benchmarks; default the model's own)."""
        s, nl, m = self.state, self.nlist, self.model
        pair_forces(nl.n_pairs, nl.pairs, s.pos, s.vel, s.omega, s.radius, s.inertia, tuple(float(b) for b in nl.box),
                    self.history.xi, self.k_n, self.f_pair, self.tq_i, self.tq_j, self.overlap, m.table.values,
                    self.grid, self.params, m.terms if terms is None else terms)

    def gather_kernel(self, decay: float = 1.0, kick: bool = True, terms: int | None = None) -> None:
        """Per-particle sums with the walls, and (when `kick`) the second half kick."""
        s, nl, m = self.state, self.nlist, self.model
        plate_z, plate_v = (self.plate.z, self.plate.v) if self.plate is not None else (0.0, 0.0)
        gather(s.n, nl.row_start, nl.col_start, nl.col_items, self.f_pair, self.tq_i, self.tq_j, s.pos, s.vel,
               s.omega, s.radius, s.inertia, self.force, self.torque, self.xi_wall, self.k_wall, self.sub_fz,
               self.plate_fz, plate_z, plate_v, self.overlap, m.table.values, self.grid, self.params,
               m.terms if terms is None else terms, self.walls, s.mass, s.flags, self.dt if kick else 0.0, decay)

    # --- diagnostics ----------------------------------------------------------------------
    def kinetic_energy(self) -> float:
        """Total translational + rotational kinetic energy (ag nm^2/ps^2), summed in a fixed order."""
        s = self.state
        kinetic_energies(s.n, s.vel, s.omega, s.mass, s.inertia, self.scratch)
        return blocked_sum(self.scratch, s.n, self.blocks)

    def wall_forces(self) -> tuple[float, float]:
        """z forces (ag nm/ps^2) the particles exert on the substrate and on the plate (the plate's
        is also stored in `plate.force`)."""
        sub = blocked_sum(self.sub_fz, self.state.n, self.blocks)
        plate = blocked_sum(self.plate_fz, self.state.n, self.blocks)
        if self.plate is not None:
            self.plate.force = plate
        return sub, plate

    def max_overlap_seen(self) -> float:
        """Largest DEM overlap (nm) in the last `run` (negative: no contact)."""
        return self.last_overlap

    def check(self) -> None:
        """Raise InstabilityError on a NaN, a particle outside the box, or a run-away overlap."""
        s = self.state
        z_low = 0.0 if self.walls & SUBSTRATE else -math.inf
        z_high = self.plate.z if self.plate is not None else float(s.box[2])
        bad_value, outside = (int(v) for v in first_unhealthy(s.n, s.pos, s.vel, max(z_low, -1e30), z_high))
        where = f"at step {self.steps} (t = {self.time * 1e-12:.4g} s, dt = {self.dt * 1e-12:.4g} s)"
        if bad_value < s.n:
            raise InstabilityError(
                f"particle {bad_value} has a NaN or infinite position or velocity {where}; the integration is "
                "unstable: use dem.time_step = \"auto\" or a smaller dem.time_step_safety")
        if outside < s.n:
            z = float(s.pos[outside][2])
            raise InstabilityError(
                f"particle {outside} left the box {where}: z = {z * 1e-9:.4g} m outside [{z_low * 1e-9:.4g}, "
                f"{z_high * 1e-9:.4g}] m; the contacts pushed it through a wall or out of the film: use a smaller "
                "time step (dem.time_step_safety) or a slower plate")
        worst = float(self.overlap[None])
        self.last_overlap = max(self.last_overlap, worst)
        if worst > self.max_overlap:
            raise InstabilityError(
                f"a contact overlap of {worst * 1e-9:.4g} m {where} exceeds the limit {self.max_overlap * 1e-9:.4g} m "
                "(the particle cores interpenetrate): use a smaller time step (dem.time_step_safety), a slower "
                "plate or a lower target pressure, or raise dem.max_overlap")
        self.overlap[None] = -1.0

    def snapshot(self, bonds_from: Snapshot | None = None, meta: dict | None = None) -> Snapshot:
        """SI snapshot of the current state; bonds (and anything bond-related) are carried over
        from `bonds_from` unchanged."""
        self.state.plate_z = self.plate.z if self.plate is not None else float("nan")
        snap = self.state.to_snapshot(meta={**(meta or {}), "step": self.steps, "time_s": self.time * 1e-12})
        if bonds_from is not None:
            snap = replace(snap, bonds=bonds_from.bonds, bond_intact=bonds_from.bond_intact,
                                bond_r=bonds_from.bond_r, aggregate=bonds_from.aggregate)
        return snap

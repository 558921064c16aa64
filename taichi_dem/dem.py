"""The DEM engine: a particle state, the contact model, walls and the velocity-Verlet step.

`Simulation` owns the per-step buffers (forces, pair contributions, contact history, wall
history), the neighbour list and the sinter bridges (`BondTable`, matched to the listed pairs at
every rebuild), and runs velocity-Verlet steps: free spheres with the kernels of `fused.py` (all
the steps of a small scene in one launch, else one launch a step) or, in the rigid mode, whole
aggregates as rigid bodies (`rigid.RigidScheme`); `simulation_for` builds one from a snapshot and
a config, with the time step of `time_step.py`. The physics is in `physics/`, the kernels in
`forces.py`, `integrate.py`, `fused.py` and `rigid.py`. Stability is checked at
every neighbour rebuild and at the end of every `run`: a NaN, a particle outside the box, a
run-away overlap or an intact bridge beyond the neighbour cutoff stops the run with an
`InstabilityError` that names the particle and what to change. Kernel units (nm, ps, ag).
"""
import dataclasses
import functools
import logging
import math
from collections.abc import Sequence

import numpy as np
import taichi as ti

from taichi_dem import fieldpool, fused
from taichi_dem.backend import active_backend
from taichi_dem.checkpoint import unprefixed
from taichi_dem.config import Config
from taichi_dem.contact_history import ContactHistory
from taichi_dem.forces import (BondFields, Deepest, PairBuffers, WallFields, bond_energies, gather, match_bonds,
                               pair_forces, pair_stiffnesses, wall_stiffnesses)
from taichi_dem.integrate import (NO_DECAY, SUM_BLOCKS, Damping, blocked_sum, count_nonzero, fill_range,
                                  first_unhealthy, kinetic_energies, largest_net_force)
from taichi_dem.measure import minimum_image
from taichi_dem.model import BRIDGES, MODES, RIGID, SINGLE, ContactModel, Term
from taichi_dem.neighbors import NeighborList
from taichi_dem.physics import hertz_wall, registry
from taichi_dem.physics.hertz_wall import PlateWallSection, WallsSection
from taichi_dem.physics.sinter_bridge import CRITERIA, ON_BONDED, BridgeModel, BridgeParamsT
from taichi_dem.physics.walls import PLATE, SUBSTRATE, Plate
from taichi_dem.rigid import RigidScheme
from taichi_dem.snapshot import Snapshot, concatenate
from taichi_dem.state import FLAG_FROZEN, BondTable, ParticleState
from taichi_dem.time_step import TimeStep, bond_geometry, time_step_for
from taichi_dem.units import Dim, to_kernel, to_si

log = logging.getLogger(__name__)


class InstabilityError(RuntimeError):
    """The integration became unstable; the message says where and what to change. `replica`:
    the replica it happened in, where one particle shows it (None: not known)."""

    def __init__(self, message: str, replica: int | None = None):
        super().__init__(message)
        self.replica = replica


class OverlapError(ValueError):
    """The initial state has a contact deeper than the overlap limit; the message names it."""


def dem_state(snap: Snapshot, model: ContactModel, capacity: int | None = None) -> ParticleState:
    """ParticleState of a snapshot with the masses and inertias of the model's DEM spheres (of
    each particle's component)."""
    r_nm = snap.radius * 1e9
    return ParticleState.from_snapshot(snap, capacity, mass=to_si(model.mass(r_nm, snap.component), Dim.MASS),
                                       inertia=to_si(model.inertia(r_nm, snap.component), Dim.INERTIA))


def simulation_for(snap: Snapshot | Sequence[Snapshot], config: Config, *,
                   plate: Plate | Sequence[Plate] | None = None,
                   background_damping: float = 0.0,
                   perturbation_seeds: Sequence[int] | None = None) -> tuple["Simulation", TimeStep]:
    """The simulation of a snapshot under a run's config: the contact model of [contact], the model
    mode of dem.mode (bridges from the snapshot's intact bonds and [sinter_bridge]), the time step
    of [dem] (with the Hertz walls' oscillators), the neighbour skin of [neighbors], the wall
    models of [walls], the rotational damping of [damping]; a plate and background damping (1/ps)
    as given. In the rigid mode the time step comes from the contacts alone.

    A sequence of snapshots (and of plates, one each) makes them replicas (`Simulation`, docs/dem.md
    "Replicas"), each perturbed as alone (with its own of `perturbation_seeds`, default
    dem.perturbation_seed for all): one model and one time step for the radii and bridges of
    them all."""
    dem = config.dem
    snaps = [snap] if isinstance(snap, Snapshot) else list(snap)
    seeds = perturbation_seeds if perturbation_seeds is not None else [dem.perturbation_seed] * len(snaps)
    snaps = [perturbed(s, dem.perturbation, seed) for s, seed in zip(snaps, seeds, strict=True)]
    snap, counts = concatenate(snaps) if len(snaps) > 1 else (snaps[0], None)
    radii_nm = snap.radius * 1e9
    model = ContactModel.from_config(config.contact, radii_nm, walls=True, components=np.unique(snap.component))
    bridges = BridgeModel.from_config(config.sinter_bridge) if dem.mode == "bridges" else None
    step = time_step_for(model, radii_nm, dem, bridges, bond_geometry(snap) if bridges is not None else None,
                         snap.component, hertz_walls(config.walls, dem.substrate, plate is not None))
    sim = Simulation(dem_state(snap, model), model, step.dt, skin=to_kernel(config.neighbors.skin, Dim.LENGTH),
                     substrate=dem.substrate, plate=plate, background_damping=background_damping,
                     pairs_per_particle=config.neighbors.pairs_per_particle,
                     overlap_limit=None if dem.max_overlap is None else to_kernel(dem.max_overlap, Dim.LENGTH),
                     bonds=BondTable.from_snapshot(snap) if dem.mode != "single" else None, bridges=bridges,
                     mode=dem.mode, walls=config.walls, steps_per_launch=dem.steps_per_launch, replicas=counts)
    rotational = config.damping.rotational
    sim.rotational_damping = math.nan if rotational == "same" else to_kernel(rotational, Dim.ANGULAR_VELOCITY)
    terms = sim.compiled()
    log.info("model compiled: %s", "; ".join(f"{t.name} ({t.why})" for t in terms if t.compiled))
    log.info("model not compiled: %s", "; ".join(f"{t.name} ({t.why})" for t in terms if not t.compiled))
    return sim, step


def scene_terms(model: ContactModel, mode: str, bridges: BridgeModel | None, intact_bonds: int | None,
                substrate: bool, plate: bool, walls: WallsSection) -> tuple[Term, ...]:
    """What the step's kernels compile and why: the contact laws and the pair table
    (`ContactModel.report`), the model mode (with `bridges`' options; `intact_bonds` None: not
    known before the film exists), the substrate and the plate with their wall models."""
    if mode == "bridges":
        bonds = "the aggregates' sinter bridges" if intact_bonds is None else f"{intact_bonds} intact sinter bridges"
        options = [] if bridges is None else [f"kinematics {bridges.kinematics}"] + (
            ["compression breaks"] if bridges.compression_breaks else [])
        if model.on_bonded:
            options.append("contact laws on bonded pairs")
        modes = [Term("sinter bridges", True, f"dem.mode = bridges: {bonds}" + "".join(f", {o}" for o in options))]
    elif mode == "rigid":
        modes = [Term("rigid bodies", True, "dem.mode = rigid: each aggregate one rigid body"),
                 Term("sinter bridges", False, "dem.mode = rigid")]
    else:
        modes = [Term("sinter bridges", False, "dem.mode = single: every contact non-bonded")]
    out = []
    for name, there, wall, absent in (("substrate", substrate, walls.substrate, "dem.substrate = false"),
                                      ("plate", plate, walls.plate, "no plate in this scene")):
        forces = "with the surface forces" if wall.adhesion else "without surface forces"
        out.append(Term(name, there, f"walls.{name}.model = {wall.model}, {forces}" if there else absent))
    return (*model.report, *modes, *out)


def perturbed(snap: Snapshot, amplitude: float, seed: int) -> Snapshot:
    """The snapshot with every position moved by amplitude x its nominal radius x a uniform
    random vector of [-1, 1]^3 (numpy's default generator seeded with `seed`); itself when
    amplitude is 0."""
    if amplitude == 0.0:
        return snap
    shift = np.random.default_rng(seed).uniform(-1.0, 1.0, snap.pos.shape) * (amplitude * snap.radius[:, None])
    return dataclasses.replace(snap, pos=snap.pos + shift)


def hertz_walls(walls: WallsSection, substrate: bool, plate: bool) -> list[tuple[float, float]]:
    """(E*, G*) in kernel units of the Hertz walls present, for the time step."""
    present = [w for w, there in ((walls.substrate, substrate), (walls.plate, plate)) if there and w.model == "hertz"]
    return [(p["e_star"], p["g_star"]) for p in (hertz_wall.params(walls, w) for w in present)]


def viscous_drag(config: Config, phase: str) -> float:
    """The drag gamma (ag/ps) of [damping] viscous in a phase ("load", "hold", "unload", "relax"):
    0 outside damping.viscous_phases."""
    d = config.damping
    return to_kernel(d.viscous, Dim.DRAG) if phase in d.viscous_phases else 0.0


class Simulation:
    """Velocity-Verlet DEM on a ParticleState.

    dt in ps; skin (nm) of the neighbour list; substrate at z = 0 when `substrate`; a `Plate`
    when given; background_damping (1/ps) damps velocities, and spins at rotational_damping
    (1/ps; NaN: the same rate); viscous (ag/ps) is a drag -viscous v on every particle
    (`integrate.decay`). The three are attributes a scene may change between runs (of every
    replica; `damping[r]`, an `integrate.Damping`, is replica r's own).
    `overlap_limit` (nm): a DEM overlap beyond it stops the run (default: the cores touch). `mode` "bridges" models the
    intact bonds of `bonds` as breakable sinter bridges of material and kinematics `bridges` (the
    bonds need not be given: then there are none), instead of the non-bonded laws or, when
    `model.on_bonded`, beside them; "single" treats every contact as non-bonded; "rigid"
    moves each aggregate as one rigid body (`rigid.RigidScheme`). `walls` ([walls]; None: both
    walls of the pair laws with adhesion): each wall's model ("pair" laws or a "hertz" plane of its
    own material, `physics/hertz_wall.py`) and whether its contacts have the surface forces
    (`registry.SURFACE`: capillary, solvation, vdW, electrostatic).

    Replicas (docs/dem.md, "Replicas"): `replicas`, the particle counts of R independent copies
    of a scene in `state`, one after the other (`snapshot.concatenate` builds such a state),
    each with its own plate (`plate`: a sequence of R plates) and damping. They share the model, the time
    step and the launches; no pair and no bond joins two of them, and each replica steps as it
    would alone with this model and time step, bit for bit. The diagnostics take a `replica`.
    """

    def __init__(self, state: ParticleState, model: ContactModel, dt: float, *, skin: float = 0.5,
                 substrate: bool = True, plate: Plate | Sequence[Plate] | None = None,
                 background_damping: float = 0.0, pairs_per_particle: float = 16.0,
                 overlap_limit: float | None = None, bonds: BondTable | None = None,
                 bridges: BridgeModel | None = None, mode: str = "single", walls: WallsSection | None = None,
                 steps_per_launch: int | str = "auto", replicas: Sequence[int] | None = None):
        backend = active_backend()
        self.state, self.model, self.dt = state, model, float(dt)
        self.ranges = _ranges([state.n] if replicas is None else replicas, state.n)
        if len(self.ranges) > 1 and mode == "rigid":
            raise ValueError("replicas of rigid aggregates are not supported (their aggregate ids would join "
                             "replicas into one body): use dem.mode = single or bridges")
        self.plates = [] if plate is None else [plate] if isinstance(plate, Plate) else list(plate)
        if self.plates and len(self.plates) != len(self.ranges):
            raise ValueError(f"{len(self.ranges)} replicas need as many plates, got {len(self.plates)}")
        self.plate = self.plates[0] if len(self.plates) == 1 else None  # a scene of one: its plate
        if mode not in MODES:
            raise ValueError(f"Simulation mode {mode!r}: allowed {', '.join(MODES)}")
        self.mode = MODES[mode]
        self.scheme = RigidScheme(state) if self.mode == RIGID else None  # spheres: `fused`
        self.steps_per_launch = fused.steps_per_launch(steps_per_launch, state.n, backend.arch, self.mode)
        if self.mode == BRIDGES and bonds is not None and bonds.n and bridges is None:
            raise ValueError("mode 'bridges' with bonds needs the bridge material (bridges=BridgeModel)")
        # rigid bodies keep their bonds (intact, exerting nothing) for the output
        self.bonds = bonds if bonds is not None and self.mode != SINGLE else BondTable(1)
        self.bparams = fieldpool.field(self, "dem.bparams", BridgeParamsT, ())
        self.bparams[None] = (bridges or BridgeModel(1.0, 1.0, 1.0, 1.0)).params()
        self.bond_options = (bridges.options if bridges is not None else 0) | (ON_BONDED if model.on_bonded else 0)
        self.bond_scratch = fieldpool.field(self, "dem.bond_scratch", ti.f64, self.bonds.capacity)
        self.bond_ranges = _bond_ranges(self.bonds.pairs[: self.bonds.n], self.ranges)
        self.break_log: list[dict[str, np.ndarray]] = []
        self.skin = float(skin)
        self.damping = [Damping(float(background_damping)) for _ in self.ranges]  # per replica
        self.overlap_limit = model.core_contact_overlap if overlap_limit is None else float(overlap_limit)
        self.walls = (SUBSTRATE if substrate else 0) | (PLATE if self.plates else 0)
        walls = walls or WallsSection(plate=PlateWallSection(adhesion=True))
        self.wall_sections, self.bridges = walls, bridges
        self.sub_terms, self.plate_terms = (model.terms if w.adhesion else model.terms & ~registry.SURFACE
                                            for w in (walls.substrate, walls.plate))
        self.wall_models = hertz_wall.MODELS[walls.substrate.model] | hertz_wall.MODELS[walls.plate.model] << 1
        self.hertz = fieldpool.field(self, "dem.hertz", hertz_wall.HertzWallT, 2)
        for k, w in enumerate((walls.substrate, walls.plate)):
            self.hertz[k] = hertz_wall.params(walls, w)
        c, fr = state.capacity, backend.force_real
        self.force = fieldpool.field(self, "dem.force", fr, c, 3)
        self.torque = fieldpool.field(self, "dem.torque", fr, c, 3)
        self.sub_fz = fieldpool.field(self, "dem.sub_fz", fr, c)
        self.plate_fz = fieldpool.field(self, "dem.plate_fz", fr, c)
        self.plate_fz_sum = fieldpool.field(self, "dem.plate_fz_sum", ti.f64, c)
        self.plate_sum_steps = [0] * len(self.ranges)  # per replica, since its last mean_plate_force
        self.plate_zv = fieldpool.field(self, "dem.plate_zv", ti.f64, fieldpool.rounded(len(self.ranges)), 2)
        self.decay_rows = fieldpool.field(self, "dem.decay", ti.f64, fieldpool.rounded(len(self.ranges)), 3)
        self.scratch = fieldpool.field(self, "dem.scratch", ti.f64, c)
        self.xi_wall = fieldpool.field(self, "dem.xi_wall", backend.real, (c, 2), 3)
        self.theta_wall = fieldpool.field(self, "dem.theta_wall", backend.real, (c, 2), 3)
        self.k_wall = fieldpool.field(self, "dem.k_wall", fr, c)
        self.blocks = fieldpool.field(self, "dem.blocks", ti.f64, SUM_BLOCKS)
        self.overlap = fieldpool.field(self, "dem.overlap", ti.f64, fieldpool.rounded(len(self.ranges)))
        for f in (self.sub_fz, self.plate_fz, self.plate_fz_sum, self.xi_wall, self.theta_wall):
            f.fill(0)
        self.model_fields = model.fields(self)
        self.bond_fields = BondFields(self.bonds.data, self.bonds.breaks, self.bonds.n_breaks, self.bparams)
        wall_stiffnesses(state.n, state.fields(), self.k_wall, self.model_fields)
        self.reach = max(model.reach, self._bond_reach(bridges, state))
        self.nlist = NeighborList.for_state(state, reach=self.reach, skin=self.skin,
                                            pairs_per_particle=pairs_per_particle)
        if len(self.ranges) > 1:
            self.nlist.set_replicas([b - a for a, b in self.ranges])
        self.walls_fields = WallFields(self.xi_wall, self.theta_wall, self.k_wall, self.sub_fz, self.plate_fz,
                                       self.plate_fz_sum, self.hertz, self.plate_zv, self.decay_rows,
                                       self.nlist.replica)
        self.deepest = Deepest(self.overlap, self.nlist.replica)
        self.history = ContactHistory(self.nlist)
        self.pair_capacity = 0
        self.steps, self.time, self.rebuilds = 0, 0.0, 0
        self.checked_step = -1
        self.overlap.fill(-1.0)
        self.overlap_seen = np.full(len(self.ranges), -1.0)  # per replica since taken (`take_overlap`), nm
        self.rebuild()
        self.evaluate_forces()
        self._refuse_overlaps()

    def compiled(self) -> tuple[Term, ...]:
        """What this simulation's kernels compile and why (`scene_terms`)."""
        mode = {SINGLE: "single", BRIDGES: "bridges", RIGID: "rigid"}[self.mode]
        return scene_terms(self.model, mode, self.bridges, int(self.bonds.intact().sum()) if self.bonds.n else 0,
                           bool(self.walls & SUBSTRATE), bool(self.plates), self.wall_sections)

    def describe_model(self) -> dict[str, str]:
        """`compiled` for a results file: {part: "compiled (why)" or "not compiled (why)"}."""
        return {t.name: t.line().split(": ", 1)[1] for t in self.compiled()}

    def _bond_reach(self, bridges: BridgeModel | None, state: ParticleState) -> float:
        """Reach beyond touching (nm) that keeps every intact bridge listed up to its break: the
        largest L0 + break stretch - R_i - R_j of the bridges present (0 without bridges), plus
        a margin of 1e-4 L0 for rounding. The pair kernel still cuts the non-bonded laws at the
        model's own reach, so only the pair list grows."""
        if self.mode != BRIDGES or bridges is None or not self.bonds.n:
            return 0.0
        keep = self.bonds.intact()
        if not keep.any():
            return 0.0
        length0 = self.bonds.data.length0.to_numpy()[: self.bonds.n][keep].astype(np.float64)
        radius = state.radius.to_numpy().astype(np.float64)
        i, j = self.bonds.pairs[keep, 0], self.bonds.pairs[keep, 1]
        return float(np.max(length0 * (1.0 + 1e-4) + bridges.break_stretch(length0) - radius[i] - radius[j]))

    def _refuse_overlaps(self) -> None:
        """Raise OverlapError when the set-up evaluation found a DEM overlap beyond the limit,
        naming the deepest contact (found here in numpy: set-up only)."""
        if not self._deepest().max() > self.overlap_limit:
            self.overlap.fill(-1.0)
            return
        s = self.state
        pos, radius = s.positions(), s.radius.to_numpy()[: s.n].astype(np.float64)
        pairs = self.nlist.pairs_numpy()
        d = minimum_image(pos[pairs[:, 1]] - pos[pairs[:, 0]], s.box)
        delta = self.model.delta_h - (np.linalg.norm(d, axis=1) - radius[pairs[:, 0]] - radius[pairs[:, 1]])
        if self.mode == RIGID:  # pairs within a body exert nothing
            agg = s.aggregate.to_numpy()[: s.n]
            delta[(agg[pairs[:, 0]] == agg[pairs[:, 1]]) & (agg[pairs[:, 0]] >= 0)] = -np.inf
        k = int(np.argmax(delta)) if len(delta) else -1
        what = f"particles {pairs[k, 0]} and {pairs[k, 1]} (nominal radii {radius[pairs[k, 0]] * 1e-9:.4g} and " \
               f"{radius[pairs[k, 1]] * 1e-9:.4g} m)" if k >= 0 else ""
        worst = delta[k] if k >= 0 else -np.inf
        walls = {"substrate": (pos[:, 2], self.walls & SUBSTRATE)}
        if self.plates:
            walls["plate"] = (self._plate_heights() - pos[:, 2], True)
        for name, (h, present) in walls.items():
            wall = self.model.delta_h - (h - radius)
            if present and wall.max() > worst:
                i = int(np.argmax(wall))
                worst, what = wall[i], f"particle {i} (nominal radius {radius[i] * 1e-9:.4g} m) and the {name}"
        raise OverlapError(
            f"the initial state has overlapping particle cores: {what} overlap by {worst * 1e-9:.4g} m (DEM "
            f"overlap), beyond the limit {self.overlap_limit * 1e-9:.4g} m (dem.max_overlap; default: the cores "
            "touch); the run would start with particles flying apart: separate them in the input state")

    # --- stepping -------------------------------------------------------------------------
    def run(self, steps: int, check: bool = True) -> None:
        """Advance `steps` time steps: `steps_per_launch` at a time on one thread
        (`fused.fused_steps`), else one launch a step (`fused.step_launch`), rigid bodies by their
        scheme; the state is checked at every neighbour rebuild and, when `check`, at the end
        (callers stepping one step at a time may leave that to the rebuilds)."""
        limit = (0.5 * self.skin) ** 2
        self._put_controls()
        if self.steps_per_launch > 1:
            self._fused_run(int(steps), limit)
        elif self.mode == RIGID:
            self._rigid_run(int(steps), limit)
        else:
            self._launched_run(int(steps), limit)
        self._get_plates()
        if check:
            self.check()

    def _put_controls(self) -> None:
        """The plates' (z, v) onto the device, where the kernels move them, and the replicas'
        damping factors (`WallFields.decay`)."""
        if self.plates:
            self.plate_zv.from_numpy(fieldpool.padded([[p.z, p.v] for p in self.plates], self.plate_zv.shape[0],
                                                      np.float64))
        rows = [list(d.factors(self.dt)) for d in self.damping]
        self.decay_rows.from_numpy(fieldpool.padded(rows, self.decay_rows.shape[0], np.float64))

    # the damping of a scene of one (of every replica when set)
    background_damping = property(lambda self: self._damping("background"),
                                  lambda self, v: self._set_damping("background", v))
    rotational_damping = property(lambda self: self._damping("rotational"),
                                  lambda self, v: self._set_damping("rotational", v))
    viscous = property(lambda self: self._damping("viscous"), lambda self, v: self._set_damping("viscous", v))

    def _damping(self, name: str) -> float:
        """A damping attribute (`integrate.Damping`) of a scene of one."""
        self._range(None)  # refuses a simulation of several replicas
        return getattr(self.damping[0], name)

    def _set_damping(self, name: str, value: float) -> None:
        for d in self.damping:
            setattr(d, name, float(value))

    def _get_plates(self) -> None:
        """The plates' heights back from the device."""
        for plate, z in zip(self.plates, self._plate_heights(per_particle=False)):
            plate.z = float(z)

    def _plate_heights(self, per_particle: bool = True) -> np.ndarray:
        """The plates' heights on the device (nm): per replica, or per live particle."""
        z = self.plate_zv.to_numpy()[: len(self.plates), 0]
        return np.repeat(z, [b - a for a, b in self.ranges]) if per_particle else z

    def _fused_run(self, steps: int, limit: float) -> None:
        """Launches of up to steps_per_launch steps; one that stops at a drift past the skin is
        followed by a check and a rebuild, and the next launch resumes that step."""
        resume = 0
        while steps > 0:
            done, resume, t = self._fused(min(steps, self.steps_per_launch), limit, self.dt, resume)
            steps -= int(done)
            self.steps += int(done)
            self.plate_sum_steps = [k + int(done) for k in self.plate_sum_steps]
            self.time = float(t)
            if resume:
                self.check()
                self.rebuild()

    def _launched_run(self, steps: int, limit: float) -> None:
        """The first drift (and plate move), then per step one launch: its forces and the next
        step's plate move and drift."""
        if steps <= 0:
            return
        n = self.state.n
        moved = self.launch_step(0, 0, n, self.dt)
        for k in range(steps):
            if not moved <= limit:  # also when NaN
                self.check()
                self.rebuild()
            last = k == steps - 1
            moved = self.launch_step(self.nlist.n_pairs, n, 0 if last else n, self.dt)
            self.plate_sum_steps = [m + 1 for m in self.plate_sum_steps]
            self.steps += 1
            self.time += self.dt

    def _rigid_run(self, steps: int, limit: float) -> None:
        """The rigid scheme's steps: its first half, a rebuild when due, the forces, its second half."""
        factors = self.damping[0].factors(self.dt)  # rigid bodies: a scene of one
        for _ in range(steps):
            if self.plates:
                fused.plates_kernel(self.walls_fields, len(self.plates), self.dt)
            moved = self.scheme.first_half(self, factors)
            if not moved <= limit:  # also when NaN
                self.check()
                self.rebuild()
            self._forces(factors)
            self.plate_sum_steps = [m + 1 for m in self.plate_sum_steps]
            self.steps += 1
            self.time += self.dt

    def _fused(self, k: int, limit: float, dt: float, resume: int) -> tuple[float, ...]:
        """`fused.fused_steps` of this simulation: (steps done, stopped at a drift, time)."""
        return fused.fused_steps(k, self.steps, self.state.n, self.nlist.n_pairs, len(self.plates),
                                 *self._step_fields(), self.time, dt, limit, int(resume),
                                 *self._step_switches())

    def launch_step(self, n_pairs: int, n_gather: int, n_drift: int, dt: float) -> float:
        """`fused.step_launch` of this simulation: the forces of the first n_pairs pairs, the gather
        and second half kick of the first n_gather particles, then (when n_drift > 0) the plates
        moved and the first half kick and drift of the first n_drift, over dt (0: evaluate only);
        the largest squared displacement (nm^2) since the list was built. The pieces of a step,
        for `run` and for benchmarks."""
        return fused.step_launch(n_pairs, n_gather, n_drift, len(self.plates) if n_drift else 0, self.steps,
                                 *self._step_fields(), dt, *self._step_switches())

    def _step_fields(self) -> tuple:
        """The stepping kernels' fields, in their order."""
        s, nl = self.state, self.nlist
        return (s.fields(), tuple(float(b) for b in nl.box), self.pair_buffers, self.bond_fields, self.walls_fields,
                self.force, self.torque, self.deepest, self.model_fields, nl.row_start, nl.col_start, nl.col_items,
                nl.pos_at_build)

    def _step_switches(self) -> tuple:
        """The stepping kernels' compile-time switches: terms, walls, mode, bridge options, precision."""
        return (self.model.terms, self.sub_terms, self.plate_terms, self.walls, self.wall_models, self.mode,
                self.bond_options, active_backend().compensated)

    def evaluate_forces(self) -> None:
        """Forces and torques of the current state without advancing the contact and bridge
        histories (they advance by v dt only in a step): at set-up and after editing the state.
        Spheres: the stepping kernel with dt = 0 (which moves nothing), so no other kernel is
        compiled for it."""
        self._put_controls()
        if self.steps_per_launch > 1:
            self._fused(1, math.inf, 0.0, 1)
        elif self.mode == RIGID:
            self._forces(kick=False, advance=False)
        else:
            self.launch_step(self.nlist.n_pairs, self.state.n, 0, 0.0)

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
            self.pair_bond = fieldpool.field(self, "dem.pair_bond", ti.i32, self.pair_capacity)
        self.pair_buffers = PairBuffers(self.nlist.pairs, self.history.xi, self.history.theta, self.k_n, self.f_pair,
                                        self.tq_i, self.tq_j, self.pair_bond)
        if self.mode == BRIDGES:
            self._match_bonds()
        pair_stiffnesses(self.nlist.n_pairs, self.nlist.pairs, self.state.fields(), self.k_n, self.model_fields)
        self.rebuilds += 1

    def _match_bonds(self) -> None:
        nl, b = self.nlist, self.bonds
        missing = match_bonds(nl.n_pairs, b.n, nl.pairs, nl.row_start, b.data, self.pair_bond)
        if missing < b.n:
            i, j = (int(v) for v in b.pairs[missing])
            raise InstabilityError(
                f"sinter bridge {missing} (particles {i} and {j}) is intact but its particles are farther apart "
                f"than the neighbour cutoff at step {self.steps}: the bridge should have broken; the integration is "
                "unstable: use a smaller dem.time_step_safety")

    def _forces(self, decay: ti.Vector | tuple = NO_DECAY, kick: bool = True, advance: bool = True) -> None:
        """The rigid scheme's forces and torques of the current positions, the contact histories
        advanced by a step (when `advance`), then (when `kick`) its second half kick."""
        self.pair_kernel(advance=advance)
        self.gather_kernel(kick, advance=advance)
        self.scheme.after_forces(self, decay, kick)

    def pair_kernel(self, terms: int | None = None, advance: bool = True) -> None:
        """The pair-force kernel on the current list (`terms`: another bit mask of the model's
        terms, for benchmarks; default the model's own)."""
        s, nl, m = self.state, self.nlist, self.model
        pair_forces(nl.n_pairs, s.fields(), tuple(float(b) for b in nl.box), self.pair_buffers, self.bond_fields,
                    self.deepest, self.steps, self.model_fields, self.dt if advance else 0.0,
                    m.terms if terms is None else terms, self.mode, self.bond_options, active_backend().compensated)

    def gather_kernel(self, kick: bool = True, terms: int | None = None, advance: bool = True) -> None:
        """Per-particle sums with the walls, and (when `kick`) the second half kick (damped by
        the factors `run` put on the device)."""
        s, nl, m = self.state, self.nlist, self.model
        gather(s.n, nl.row_start, nl.col_start, nl.col_items, self.pair_buffers, s.fields(), self.walls_fields,
               self.force, self.torque, self.deepest, self.model_fields,
               m.terms if terms is None else terms, self.sub_terms if terms is None else terms & self.sub_terms,
               self.plate_terms if terms is None else terms & self.plate_terms, self.walls, self.wall_models,
               self.dt if advance else 0.0, self.dt if kick else 0.0, active_backend().compensated)

    # --- diagnostics (of one replica, or of a scene of one) ---------------------------------
    def _replica_index(self, replica: int | None) -> int:
        """The replica asked for; None: the only replica (refused in a simulation of several)."""
        if replica is None:
            if len(self.ranges) > 1:
                raise ValueError(f"this simulation holds {len(self.ranges)} replicas: name one (replica=...)")
            return 0
        return replica

    def _range(self, replica: int | None, bonds: bool = False) -> tuple[int, int]:
        """(start, count) of a replica's particles (or bonds); None: the only replica."""
        a, b = (self.bond_ranges if bonds else self.ranges)[self._replica_index(replica)]
        return a, b - a

    def _sum(self, values, replica: int | None, bonds: bool = False) -> float:
        """A per-particle (or per-bond) field summed over a replica, in a fixed order."""
        return blocked_sum(values, *self._range(replica, bonds), self.blocks)

    def kinetic_energy(self, replica: int | None = None) -> float:
        """Total translational + rotational kinetic energy (ag nm^2/ps^2), summed in a fixed order."""
        s = self.state
        kinetic_energies(s.n, s.vel, s.omega, s.mass, s.inertia, self.scratch)
        return self._sum(self.scratch, replica)

    def bond_energy(self, replica: int | None = None) -> float:
        """Elastic energy (ag nm^2/ps^2) stored in the intact bridges, summed in a fixed order."""
        bond_energies(self.bonds.n, self.bonds.data, self.bparams, self.bond_scratch)
        return self._sum(self.bond_scratch, replica, bonds=True)

    def broken_bridges(self, replica: int | None = None) -> int:
        """Bridges broken so far, those broken before the simulation started included."""
        start, count = self._range(replica, bonds=True)
        return int((~self.bonds.intact()[start:start + count]).sum())

    def positions(self, replica: int | None = None) -> np.ndarray:
        """(n, 3) positions (nm, f64) of a replica's particles."""
        start, count = self._range(replica)
        return self.state.positions()[start:start + count]

    def radii(self, replica: int | None = None) -> np.ndarray:
        """(n,) nominal radii (nm, f64) of a replica's particles."""
        start, count = self._range(replica)
        return self.state.radius.to_numpy()[start:start + count].astype(np.float64)

    def forces(self, replica: int | None = None) -> np.ndarray:
        """(n, 3) net forces (ag nm/ps^2, f64) on a replica's particles in the last evaluation."""
        start, count = self._range(replica)
        return self.force.to_numpy()[start:start + count].astype(np.float64)

    def touching(self, factor: float, replica: int | None = None) -> np.ndarray:
        """(M, 2) listed pairs of a replica closer than factor x (R_i + R_j), numbered as in its
        own snapshot (`NeighborList.touching`)."""
        start, count = self._range(replica)
        pairs = self.nlist.touching(self.state, factor)
        return pairs[(pairs[:, 0] >= start) & (pairs[:, 0] < start + count)] - start

    def intact(self, replica: int | None = None) -> np.ndarray:
        """(B,) intact flags of a replica's bridges."""
        first, count = self._range(replica, bonds=True)
        return self.bonds.intact()[first:first + count]

    def bond_columns(self, names: Sequence[str], replica: int | None = None) -> dict[str, np.ndarray]:
        """Columns `names` of a replica's bridges (`BondTable.data`, kernel units, f64)."""
        first, count = self._range(replica, bonds=True)
        return {k: getattr(self.bonds.data, k).to_numpy()[first:first + count].astype(np.float64) for k in names}

    def replica(self, r: int) -> "ReplicaView":
        """Replica r as a scene drives it (r = 0 for a scene of one)."""
        self._range(r)
        return ReplicaView(self, r)

    def _break_rows(self) -> dict[str, np.ndarray]:
        """The break log as one set of columns (kernel units)."""
        return {k: np.concatenate([r[k] for r in self.break_log]) for k in self.break_log[0]} if self.break_log \
            else {"bond": np.zeros(0, int), "step": np.zeros(0, int), "kind": np.zeros(0, int),
                  "sigma": np.zeros(0), "tau": np.zeros(0), "pos": np.zeros((0, 3))}

    def breaks(self, replica: int | None = None) -> dict[str, np.ndarray]:
        """Every break of this simulation (of a replica, its bonds and particles numbered as in
        its own snapshot) so far, by (step, bond): bond, i, j, step, time_s, criterion, sigma_Pa,
        tau_Pa, x_m, y_m, z_m (the bond point, wrapped into the periodic box)."""
        start = self._range(replica)[0]
        first, count = self._range(replica, bonds=True)
        self._collect_breaks()
        rows = self._break_rows()
        mine = (rows["bond"] >= first) & (rows["bond"] < first + count)
        rows = {k: v[mine] for k, v in rows.items()}
        pos = rows["pos"].astype(np.float64)
        pos[:, :2] %= self.state.box[:2]
        pairs = self.bonds.pairs[rows["bond"]] - start if len(rows["bond"]) else np.zeros((0, 2), int)
        return {"bond": rows["bond"] - first, "i": pairs[:, 0], "j": pairs[:, 1], "step": rows["step"],
                "time_s": to_si(rows["step"] * self.dt, Dim.TIME),
                "criterion": np.array([CRITERIA[int(k)] for k in rows["kind"]], dtype=object),
                "sigma_Pa": to_si(rows["sigma"].astype(np.float64), Dim.PRESSURE),
                "tau_Pa": to_si(rows["tau"].astype(np.float64), Dim.PRESSURE),
                "x_m": to_si(pos[:, 0], Dim.LENGTH), "y_m": to_si(pos[:, 1], Dim.LENGTH),
                "z_m": to_si(pos[:, 2], Dim.LENGTH)}

    def _collect_breaks(self) -> None:
        new = self.bonds.take_breaks()
        if len(new["bond"]):
            self.break_log.append(new)

    def wall_forces(self, replica: int | None = None) -> tuple[float, float]:
        """z forces (ag nm/ps^2) the particles exert on the substrate and on the plate (the plate's
        is also stored in `plate.force`)."""
        sub = self._sum(self.sub_fz, replica)
        plate = self._sum(self.plate_fz, replica)
        if self.plates:
            self.plates[replica or 0].force = plate
        return sub, plate

    def mean_plate_force(self, replica: int | None = None) -> tuple[float, int]:
        """z force (ag nm/ps^2) the particles exert on the plate, averaged over the steps since the
        last call (the instantaneous force when no step was made), and the number of particles that
        pushed or pulled it in that time; restarts the average."""
        start, count = self._range(replica)
        r = replica or 0
        if self.plate_sum_steps[r] == 0:
            return self.wall_forces(replica)[1], count_nonzero(self.plate_fz, start, count)
        mean = self._sum(self.plate_fz_sum, replica) / self.plate_sum_steps[r]
        contacts = count_nonzero(self.plate_fz_sum, start, count)
        fill_range(self.plate_fz_sum, start, count, 0.0)
        self.plate_sum_steps[r] = 0
        return mean, contacts

    def force_balance(self, replica: int | None = None) -> dict[str, float]:
        """How far the state is from static equilibrium, SI: the largest net force on a particle
        the integrator moves, the typical contact force (mean magnitude of the non-zero pair
        forces) and their ratio; the z forces on the substrate and on the plate and their
        imbalance |F_sub + F_plate| relative to the larger of them and the typical force (at
        rest, with no other external force, the walls' forces cancel)."""
        start, count = self._range(replica)
        worst = largest_net_force(start, count, self.force, self.state.flags)
        rows = self.nlist.row_start  # a replica's pairs: the rows of its particles
        first, last = rows[start], rows[start + count]
        pair = np.linalg.norm(self.f_pair.to_numpy()[first:last].astype(np.float64), axis=1)
        typical = float(pair[pair > 0].mean()) if (pair > 0).any() else 0.0
        sub, plate = self.wall_forces(replica)
        scale = max(abs(sub), abs(plate), typical, 1e-300)
        return {"max_net_force_N": to_si(worst, Dim.FORCE), "typical_contact_force_N": to_si(typical, Dim.FORCE),
                "force_ratio": worst / typical if typical > 0 else (0.0 if worst == 0 else math.inf),
                "substrate_force_N": to_si(sub, Dim.FORCE), "plate_force_N": to_si(plate, Dim.FORCE),
                "wall_imbalance": abs(sub + plate) / scale}

    def _which(self, i: int) -> str:
        """Particle i as a message names it: its index, and in replicas the replica and its index there."""
        if len(self.ranges) == 1:
            return str(i)
        r = self._replica_of(i)
        return f"{i - self.ranges[r][0]} of replica {r}"

    def _replica_of(self, i: int) -> int:
        return next(k for k, (a, b) in enumerate(self.ranges) if a <= i < b)

    def take_overlap(self, replica: int | None = None) -> float:
        """Largest DEM overlap (nm) of a replica (None: the only one) that the checks saw since it
        was last taken (negative: no contact); the next take starts from here."""
        r = self._replica_index(replica)
        worst, self.overlap_seen[r] = float(self.overlap_seen[r]), -1.0
        return worst

    def _deepest(self) -> np.ndarray:
        """Each replica's largest DEM overlap (nm) since the last check."""
        return self.overlap.to_numpy()[: len(self.ranges)]

    def check(self) -> None:
        """Raise InstabilityError on a NaN, a particle outside the box, or a run-away overlap."""
        s = self.state
        z_low = 0.0 if self.walls & SUBSTRATE else -math.inf
        bad_value, outside = (int(v) for v in first_unhealthy(s.n, s.pos, s.vel, max(z_low, -1e30), float(s.box[2]),
                                                              self.plate_zv, self.nlist.replica, bool(self.plates)))
        where = f"at step {self.steps} (t = {self.time * 1e-12:.4g} s, dt = {self.dt * 1e-12:.4g} s)"
        if bad_value < s.n:
            raise InstabilityError(
                f"particle {self._which(bad_value)} has a NaN or infinite position or velocity {where}; the "
                "integration is unstable: use dem.time_step = \"auto\" or a smaller dem.time_step_safety",
                self._replica_of(bad_value))
        if outside < s.n:
            z = float(s.pos[outside][2])
            z_high = self._plate_heights()[outside] if self.plates else float(s.box[2])
            raise InstabilityError(
                f"particle {self._which(outside)} left the box {where}: z = {z * 1e-9:.4g} m outside "
                f"[{z_low * 1e-9:.4g}, {z_high * 1e-9:.4g}] m; the contacts pushed it through a wall or out of the "
                "film: use a smaller "
                "time step (dem.time_step_safety) or a slower plate", self._replica_of(outside))
        self._collect_breaks()
        deepest = self._deepest()
        self.overlap_seen = np.maximum(self.overlap_seen, deepest)
        r = int(np.argmax(deepest))
        if deepest[r] > self.overlap_limit:
            which = f" in replica {r}" if len(deepest) > 1 else ""
            raise InstabilityError(
                f"a contact overlap of {deepest[r] * 1e-9:.4g} m {where}{which} exceeds the limit "
                f"{self.overlap_limit * 1e-9:.4g} m (the particle cores interpenetrate): use a smaller time step "
                "(dem.time_step_safety), a slower plate or a lower target pressure, or raise dem.max_overlap", r)
        self.overlap.fill(-1.0)
        self.checked_step = self.steps

    def check_once(self) -> None:
        """`check`, unless the state was checked at this step already (the replicas' scenes each
        ask for it at the same steps)."""
        if self.checked_step != self.steps:
            self.check()

    # --- checkpoints ------------------------------------------------------------------------
    _STATE_FIELDS = ("force", "torque", "sub_fz", "plate_fz", "plate_fz_sum", "xi_wall", "theta_wall", "overlap")
    _STATE_SCALARS = ("steps", "time", "rebuilds", "overlap_seen", "plate_sum_steps")

    def save_state(self) -> dict[str, np.ndarray]:
        """Everything the integrator carries from one step to the next, as arrays (docs/dem.md,
        checkpoints): particle motion, last forces, wall and pair histories, bridges and their
        pending breaks, the neighbour list's build positions, counters, the plate. A simulation
        made for the same start state and config and given these arrays (`restore_state`)
        continues bit for bit as this one would."""
        s, out = self.state, {}
        for name in ("pos", "pos_lo", "vel", "omega"):
            out[f"state.{name}"] = getattr(s, name).to_numpy()
        for name in self._STATE_FIELDS:
            out[f"sim.{name}"] = getattr(self, name).to_numpy()
        out["nlist.pos_at_build"] = self.nlist.pos_at_build.to_numpy()
        out["nlist.n_pairs"] = np.array(self.nlist.n_pairs)
        for name in self.history.names:
            out[f"history.{name}"] = getattr(self.history, name).to_numpy()[: self.nlist.n_pairs]
        for table in ("data", "breaks"):
            for key, value in getattr(self.bonds, table).to_numpy().items():
                out[f"bonds.{table}.{key}"] = value
        out["bonds.n_breaks"] = np.array(self.bonds.n_breaks[None])
        out["bonds.breaks_read"] = np.array(self.bonds.breaks_read)
        for name in self._STATE_SCALARS:
            out[f"sim.{name}"] = np.array(getattr(self, name))
        out["damping"] = np.array([[d.background, d.rotational, d.viscous] for d in self.damping])
        if self.plates:
            out["plate"] = np.array([[p.z, p.v, p.force] for p in self.plates])
        for key, value in self._break_rows().items():
            out[f"break_log.{key}"] = value
        return {**out, **(self.scheme.arrays() if self.scheme is not None else {})}

    def restore_state(self, saved: dict[str, np.ndarray]) -> None:
        """Continue from `save_state` arrays: the neighbour list is rebuilt from its saved build
        positions (the same pairs in the same order), then every carried quantity is put back."""
        s = self.state
        for table in ("data", "breaks"):
            getattr(self.bonds, table).from_numpy(unprefixed(f"bonds.{table}", saved))
        s.pos.from_numpy(saved["nlist.pos_at_build"])
        self.rebuild()
        if self.nlist.n_pairs != int(saved["nlist.n_pairs"]):
            raise ValueError(f"checkpoint: the rebuilt neighbour list has {self.nlist.n_pairs} pairs, the saved one "
                             f"{int(saved['nlist.n_pairs'])}; the checkpoint does not belong to this start state")
        for name in ("pos", "pos_lo", "vel", "omega"):
            getattr(s, name).from_numpy(saved[f"state.{name}"])
        for name in self._STATE_FIELDS:
            getattr(self, name).from_numpy(saved[f"sim.{name}"])
        for name in self.history.names:
            field = getattr(self.history, name)
            values = field.to_numpy()
            values[: self.nlist.n_pairs] = saved[f"history.{name}"]
            field.from_numpy(values)
        self.bonds.n_breaks[None] = int(saved["bonds.n_breaks"])
        self.bonds.breaks_read = int(saved["bonds.breaks_read"])
        for name in self._STATE_SCALARS:
            value = saved[f"sim.{name}"]
            setattr(self, name, np.atleast_1d(value).tolist() if name == "plate_sum_steps" else
                    np.array(value, dtype=np.float64) if name == "overlap_seen" else value.item())
        self.damping = [Damping(*map(float, row)) for row in saved["damping"]]
        for plate, (z, v, force) in zip(self.plates, saved["plate"].reshape(-1, 3) if self.plates else ()):
            plate.z, plate.v, plate.force = float(z), float(v), float(force)
        logged = unprefixed("break_log", saved)
        self.break_log = [logged] if len(logged["bond"]) else []
        if self.scheme is not None:
            self.scheme.restore(saved)

    def snapshot(self, meta: dict | None = None, replica: int | None = None) -> Snapshot:
        """SI snapshot of the current state (of a replica) with its bridges (their intact flags and
        rest lengths; none in the single mode)."""
        start, count = self._range(replica)
        plate = self.plates[replica or 0] if self.plates else None
        self.state.plate_z = plate.z if plate is not None and math.isfinite(plate.z) else float("nan")
        snap = self.state.to_snapshot(self.bonds, meta={**(meta or {}), "step": self.steps,
                                                        "time_s": self.time * 1e-12})
        if len(self.ranges) == 1:
            return snap
        keep = np.zeros(snap.n, bool)
        keep[start:start + count] = True
        return snap.subset(keep)

    def freeze(self, replica: int) -> None:
        """Stop a replica where it is (its scene is over while others go on): its particles
        frozen (`state.FLAG_FROZEN`), its plate still."""
        start, count = self._range(replica)
        flags = self.state.flags.to_numpy()
        flags[start:start + count] |= FLAG_FROZEN
        self.state.flags.from_numpy(flags)
        if self.plates:
            self.plates[replica].v = 0.0


class ReplicaView:
    """Replica r of a simulation as a scene drives it (docs/dem.md, "Replicas"): the simulation's
    diagnostics and reads of r (`OWN`, each with replica=r), its plate and damping, and what all
    replicas share (`SHARED`: the step count, time, time step, model). A scene drives a scene of
    one through `Simulation.replica(0)` the same way."""

    OWN = frozenset({"kinetic_energy", "bond_energy", "broken_bridges", "breaks", "wall_forces", "mean_plate_force",
                     "force_balance", "snapshot", "positions", "radii", "forces", "touching", "intact",
                     "bond_columns", "take_overlap"})
    SHARED = frozenset({"steps", "time", "dt", "model", "rebuilds", "steps_per_launch", "describe_model", "bparams",
                        "bond_options"})

    def __init__(self, sim: Simulation, replica: int):
        self.sim, self.index = sim, replica

    def __getattr__(self, name: str):
        if name in ReplicaView.OWN:
            return functools.partial(getattr(self.sim, name), replica=self.index)
        if name in ReplicaView.SHARED:
            return getattr(self.sim, name)
        raise AttributeError(f"a replica's view has no {name!r}")

    @property
    def plate(self) -> Plate | None:
        return self.sim.plates[self.index] if self.sim.plates else None

    viscous = property(lambda self: self.sim.damping[self.index].viscous,
                       lambda self, value: setattr(self.sim.damping[self.index], "viscous", float(value)))
    background_damping = property(lambda self: self.sim.damping[self.index].background,
                                  lambda self, value: setattr(self.sim.damping[self.index], "background",
                                                              float(value)))

    def check(self) -> None:
        """The state's check (`Simulation.check_once`: once a step for all replicas)."""
        self.sim.check_once()


def _ranges(counts: Sequence[int], n: int) -> list[tuple[int, int]]:
    """The particle ranges [start, stop) of replicas of `counts` particles, one after the other;
    they must cover the n particles of the state."""
    counts = [int(c) for c in counts]
    if sum(counts) != n or min(counts, default=0) < 0 or not counts:
        raise ValueError(f"replicas of {counts} particles do not make up the state's {n}")
    stops = np.cumsum(counts)
    return [(int(b - c), int(b)) for b, c in zip(stops, counts)]


def _bond_ranges(pairs: np.ndarray, ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """The bond ranges [start, stop) of each replica: the bonds must come replica by replica, each
    between two particles of one replica."""
    starts = np.array([a for a, _ in ranges])
    owner = np.searchsorted(starts, pairs, side="right") - 1 if len(pairs) else np.zeros((0, 2), int)
    if len(pairs) and ((owner[:, 0] != owner[:, 1]).any() or (np.diff(owner[:, 0]) < 0).any()):
        raise ValueError("bonds must join particles of one replica and come replica by replica "
                         "(snapshot.concatenate builds such a state)")
    stops = np.searchsorted(owner[:, 0], np.arange(len(ranges)), side="right") if len(pairs) else \
        np.zeros(len(ranges), int)
    return [(int(b0), int(b1)) for b0, b1 in zip(np.concatenate([[0], stops[:-1]]), stops)]

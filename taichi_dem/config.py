"""Run configuration: TOML -> frozen pydantic models, validated once at the edge.

Quantities are unit strings or SI numbers (`taichi_dem.quantity`). Every error names the key path,
the value and what is allowed; unknown keys get a did-you-mean suggestion. The core receives the
frozen `Config` and never reads raw dicts.
"""
from __future__ import annotations

import difflib
import json
import math
import sys
import types
import typing
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, Discriminator, Field, StrictBool, Tag, ValidationError, model_validator

from taichi_dem.physics import registry
from taichi_dem.physics.hertz_wall import WallsSection
from taichi_dem.quantity import (Drag, Energy, Length, MacroLength, Pressure, QuantitySpec, Rate, Section, Time,
                                 Velocity, WallTime)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

StageName = Literal["particles", "aggregates", "film", "neighbors", "relax", "compaction", "analysis", "projections",
                    "export"]
Arch = Literal["cpu", "gpu", "cuda", "vulkan", "metal"]
Precision = Literal["f64", "f32", "mixed"]


class ImportSection(Section):
    """How `run.input` is read when it is a LAMMPS/LIGGGHTS data file (docs/input_states.md):
    the file's unit style and atom style (None: the comment after `Atoms #`), the atom types'
    components (`{"1-13" = "A", "14" = "B"}`; empty: every type A, or the map a taichi-dem file
    names in its title), what its diameters are ("nominal", or "contact" = 2 (R +
    contact.contact_shell), LIGGGHTS-NANO's), and where bonds come from ("file": its Bonds section;
    "molecules": pairs of one molecule closer than bond_distance x (R_i + R_j), LIGGGHTS-NANO's
    bondMaxSeparationDistance; "none"). The lower box corner becomes the origin, z = 0 the
    substrate; `substrate_z` is the substrate's height in the file instead (a LIGGGHTS wall mesh
    above zlo)."""

    units: Literal["si", "cgs", "micro", "nano"] = "si"
    atom_style: Literal["sphere", "granular", "bpm/sphere", "hybrid granular molecular"] | None = None
    types: dict[str, Literal["A", "B"]] = Field(default_factory=dict)
    radius: Literal["nominal", "contact"] = "nominal"
    bonds: Literal["file", "molecules", "none"] = "file"
    bond_distance: Annotated[float, Field(gt=0.0, le=2.0)] = 1.01
    substrate_z: Length | None = None

    @model_validator(mode="after")
    def _types_parse(self) -> "ImportSection":
        from taichi_dem.lammps_data import LammpsDataError, type_map

        try:
            type_map(self.types)
        except LammpsDataError as exc:
            raise ValueError(str(exc)) from None
        return self


class RunSection(Section):
    """What to run: the stages in order, the seed, the name of the run folder. `input`: a state
    to start from (a state .npz or a LAMMPS/LIGGGHTS data file read by [run.import]; a relative
    path is relative to the config file); the stages then start from it and list no generating
    stage. `preset`: the speed-accuracy settings of configs/presets/<preset>.toml
    (docs/speed_accuracy.md), under what the file and --set give. `replicas` = R > 1: R runs of
    the config, replica r with run.seed + r and dem.perturbation_seed + r, each a run folder
    replica_<r>/ of the run's folder, their compaction stage stepped together as replicas of one
    simulation (README, "Replicas"; docs/dem.md, "Replicas")."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")] = "run"
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    stages: Annotated[tuple[StageName, ...], Field(min_length=1)] = ("particles", "neighbors", "export")
    max_steps: Annotated[int, Field(ge=1)] = 1_000_000_000  # a phase limit implying more steps is refused
    checkpoint_every: Annotated[WallTime, Field(gt=0)] = 600.0  # wall time between checkpoints of a DEM stage
    input: Annotated[str, Field(min_length=1)] | None = None
    import_: ImportSection = Field(default_factory=ImportSection, alias="import")  # `import` is a Python keyword
    preset: Literal["fast", "balanced", "reference"] | None = None  # configs/presets/<name>.toml under the file
    replicas: Annotated[int, Field(ge=1, le=4096)] = 1

    @model_validator(mode="after")
    def _unique_stages(self) -> "RunSection":
        seen = [s for i, s in enumerate(self.stages) if s in self.stages[:i]]
        if seen:
            raise ValueError(f"stage {seen[0]!r} is listed twice in run.stages {list(self.stages)}")
        if self.seed + self.replicas > 2**63:
            raise ValueError(f"run.seed {self.seed} + run.replicas {self.replicas} - 1: the last replica's seed is "
                             "past 2^63 - 1; lower run.seed")
        return self


class BackendSection(Section):
    """Where kernels run and in which precision."""

    arch: Arch = "cpu"
    precision: Precision = "f64"
    threads: Annotated[int, Field(ge=0, le=1024)] = 0  # 0: all cores
    offline_cache: StrictBool = True
    cache_dir: str | None = None  # None: Taichi's default (~/.cache/taichi/ticache)


class ParticlesSection(Section):
    """Random polydisperse particle set (stand-in generator until aggregates and films exist).

    Centres are uniform in the box; radii lognormal with geometric mean `radius_median` and
    geometric standard deviation `radius_sigma_g`, clipped to [radius_min, radius_max].
    """

    count: Annotated[int, Field(gt=0, le=50_000_000)] = 2000
    box: tuple[Length, Length, Length] = (200e-9, 200e-9, 100e-9)
    radius_median: Annotated[Length, Field(gt=0)] = 4.47e-9
    radius_sigma_g: Annotated[float, Field(ge=1.0, le=5.0)] = 1.45
    radius_min: Annotated[Length, Field(gt=0)] = 1.5e-9
    radius_max: Annotated[Length, Field(gt=0)] = 11.5e-9
    components: Annotated[int, Field(ge=1, le=2)] = 1
    fraction_a: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5

    @model_validator(mode="after")
    def _check(self) -> "ParticlesSection":
        if any(b <= 0 for b in self.box):
            raise ValueError(f"box must be positive in x, y and z, got {list(self.box)} m")
        if self.radius_min > self.radius_max:
            raise ValueError(f"radius_min ({self.radius_min} m) is above radius_max ({self.radius_max} m)")
        return self


class RadiusTabulated(Section):
    """Tabulated radii: rows of kind `primary_radius_nm` (values in nm) of a CSV with columns
    kind,value,probability; no table: the thesis distribution shipped with the package."""

    kind: Literal["tabulated"] = "tabulated"
    table: str | None = None


class RadiusLognormal(Section):
    """Lognormal radii, truncated to [min, max]."""

    kind: Literal["lognormal"]
    geometric_mean: Annotated[Length, Field(gt=0)]
    sigma_g: Annotated[float, Field(ge=1.0, le=5.0)]
    min: Annotated[Length, Field(ge=0)] = 0.0
    max: Annotated[Length, Field(gt=0)] | None = None


class RadiusMonodisperse(Section):
    kind: Literal["monodisperse"]
    value: Annotated[Length, Field(gt=0)]


class CountTabulated(Section):
    """Tabulated particles per aggregate: rows of kind `aggregate_size` of a CSV (kind,value,
    probability); no table: the thesis distribution (13-128 particles)."""

    kind: Literal["tabulated"] = "tabulated"
    table: str | None = None


class CountLognormal(Section):
    """Lognormal particles per aggregate, rounded, truncated to [min, max]."""

    kind: Literal["lognormal"]
    geometric_mean: Annotated[float, Field(gt=1.0)]
    sigma_g: Annotated[float, Field(ge=1.0, le=5.0)]
    min: Annotated[int, Field(ge=1)] = 1
    max: Annotated[int, Field(ge=1)] | None = None


class CountMonodisperse(Section):
    kind: Literal["monodisperse"]
    value: Annotated[int, Field(ge=1, le=100_000)]


CAI_SORENSEN = (1 / 0.43, 0.99 ** (-1 / 0.43))  # R_m = 0.99 a N^0.43 (Cai & Sorensen 1994) as (D_fm, k_fm)


class CountMobility(Section):
    """Particles per aggregate from mobility diameters d_m as a DMA / SMPS measures them
    (docs/mobility.md, "Sizes"): rows of kind `mobility_diameter_nm` of a CSV (`table`, the size
    table format kind,value,probability), or a lognormal (`geometric_mean`, `sigma_g`, truncated
    to [`d_min`, `d_max`]), converted by the mobility fractal law N = k_fm (r_m / a)^D_fm, r_m =
    d_m / 2, a = `primary_radius` (default: the mean of aggregates.radius), rounded and clipped to
    [`min`, `max`] particles. The defaults D_fm = 2.33, k_fm = 1.02 are Cai & Sorensen's (1994)
    R_m = 0.99 a N^0.43, measured on flame aggregates of Df = 1.8 in the free-molecular regime."""

    kind: Literal["mobility"]
    table: str | None = None
    geometric_mean: Annotated[Length, Field(gt=0)] | None = None
    sigma_g: Annotated[float, Field(ge=1.0, le=5.0)] | None = None
    d_min: Annotated[Length, Field(ge=0)] = 0.0
    d_max: Annotated[Length, Field(gt=0)] | None = None
    fractal_dimension: Annotated[float, Field(gt=1.0, le=3.0)] = CAI_SORENSEN[0]
    prefactor: Annotated[float, Field(gt=0.0)] = CAI_SORENSEN[1]
    primary_radius: Annotated[Length, Field(gt=0)] | None = None
    min: Annotated[int, Field(ge=1)] = 1
    max: Annotated[int, Field(ge=1)] | None = None

    @model_validator(mode="after")
    def _one_source(self) -> "CountMobility":
        lognormal = self.geometric_mean is not None or self.sigma_g is not None
        if (self.table is not None) == lognormal or (lognormal and None in (self.geometric_mean, self.sigma_g)):
            raise ValueError("mobility diameters come from a table (table = \"smps.csv\") or a lognormal "
                             "(geometric_mean and sigma_g): give one of them")
        return self


def _kind(value: Any) -> str:
    """The `kind` of a distribution table; a table without one is "tabulated" (its default)."""
    return value.get("kind", "tabulated") if isinstance(value, dict) else getattr(value, "kind", "tabulated")


RadiusDistribution = Annotated[Union[Annotated[RadiusTabulated, Tag("tabulated")],
                                     Annotated[RadiusLognormal, Tag("lognormal")],
                                     Annotated[RadiusMonodisperse, Tag("monodisperse")]], Discriminator(_kind)]
CountDistribution = Annotated[Union[Annotated[CountTabulated, Tag("tabulated")],
                                    Annotated[CountLognormal, Tag("lognormal")],
                                    Annotated[CountMonodisperse, Tag("monodisperse")],
                                    Annotated[CountMobility, Tag("mobility")]], Discriminator(_kind)]


class MobilitySection(Section):
    """The aggregates' aerosol mobility (docs/mobility.md), when `enabled`: per aggregate its
    projected-area radius over `orientations` random directions, its hydrodynamic radius from
    `walkers` random walkers, its mobility radius and diffusion coefficient in a gas at
    `temperature` (K) and `pressure` (air); the mobility fractal law N = k_fm (R_m / a)^D_fm
    fitted over them."""

    enabled: StrictBool = False
    orientations: Annotated[int, Field(ge=1, le=1000)] = 16
    walkers: Annotated[int, Field(ge=100, le=10_000_000)] = 4000
    temperature: Annotated[float, Field(gt=0.0, le=5000.0)] = 293.15
    pressure: Annotated[Pressure, Field(gt=0)] = 101325.0


class DiffusiveSection(Section):
    """Diffusive DLCA (aggregates.method = "diffusive"): `particles` monomers (radii from
    aggregates.radius) in a periodic cube at `volume_fraction`, random walks of step
    `step` x n^(-1/3.6) (default step: the mean radius), until aggregates.count clusters remain."""

    particles: Annotated[int, Field(ge=2, le=10_000_000)] = 2000
    volume_fraction: Annotated[float, Field(gt=0.0, le=0.3)] = 0.02
    step: Annotated[Length, Field(gt=0)] | None = None
    max_sweeps: Annotated[int, Field(ge=1, le=100_000_000)] = 200_000


class AggregatesSection(Section):
    """Fractal aggregates by the tunable PCA + CCA method (README, Aggregates).

    Particles touch when their centre distance is below contact_factor x (R_i + R_j) and
    overlap below overlap_factor x (R_i + R_j); a joining particle is placed at the mean of the
    two factors. trials, max_rounds and max_restarts bound the search (speed knobs).
    """

    count: Annotated[int, Field(ge=1, le=10_000_000)] = 100
    method: Literal["tunable", "diffusive"] = "tunable"
    fractal_dimension: Annotated[float, Field(gt=1.0, lt=3.0)] = 1.8
    prefactor: Annotated[float, Field(gt=0.0, le=10.0)] = 1.3
    cluster_size: Annotated[int, Field(ge=1, le=100_000)] = 6
    contact_factor: Annotated[float, Field(gt=1.0, le=1.5)] = 1.01
    overlap_factor: Annotated[float, Field(ge=1.0, le=1.5)] = 1.001
    radius: RadiusDistribution = RadiusTabulated()
    size: CountDistribution = CountTabulated()
    components: Annotated[int, Field(ge=1, le=2)] = 1
    fraction_a: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    mixing: Literal["clusters", "blend"] = "clusters"
    radius_b: RadiusDistribution | None = None
    diffusive: DiffusiveSection = DiffusiveSection()
    mobility: MobilitySection = MobilitySection()
    trials: Annotated[int, Field(ge=1, le=4096)] = 32
    max_rounds: Annotated[int, Field(ge=1, le=100_000)] = 64
    max_restarts: Annotated[int, Field(ge=0, le=100_000)] = 20

    @model_validator(mode="after")
    def _check(self) -> "AggregatesSection":
        if self.overlap_factor >= self.contact_factor:
            raise ValueError(f"overlap_factor ({self.overlap_factor}) must be below contact_factor "
                             f"({self.contact_factor})")
        if self.method == "diffusive" and self.count >= self.diffusive.particles:
            raise ValueError(f"count ({self.count}) must be below diffusive.particles ({self.diffusive.particles}): "
                             "the diffusive run stops when count clusters remain")
        if self.method == "diffusive" and self.components != 1:
            raise ValueError("the diffusive method grows one component (components = 1)")
        if self.radius_b is not None and self.components != 2:
            raise ValueError("radius_b is the radius distribution of component B: set components = 2 to use it")
        return self

    @property
    def placement_factor(self) -> float:
        """Centre distance of a newly joined particle to its partner, in radius sums."""
        return 0.5 * (self.overlap_factor + self.contact_factor)


class LangevinSection(Section):
    """How aggregates travel to the film when film.transport = "langevin"
    (docs/deposition.md): rigid bodies under a drift toward the substrate and
    Brownian motion in a gas (air) at `temperature` (K) and `pressure`. The drift is one of
    `peclet` (the drift speed that gives the median aggregate Pe = v r_m / D), `velocity`, or
    `temperature_gradient` (K/m: thermophoresis, v = 0.55 nu |grad T| / T). Friction from the
    mobility radius r_m = a (N / k_fm)^(1 / D_fm) (`mobility = "law"`, defaults Cai & Sorensen) or
    from each aggregate's own computed mobility (`"computed"`: projected area and walkers of
    [aggregates.mobility]). Near the film a step moves a particle by `step` smallest radii (RMS);
    aggregates enter `gap` above the film (default: the largest aggregate diameter), `batch` of
    them in the gas at once (default: as many as cover 5 % of the film's area with their median
    bounding disc), stepped `steps_per_launch` steps per kernel launch; one not arrived after
    `max_steps` steps is an error."""

    temperature: Annotated[float, Field(gt=0.0, le=5000.0)] = 293.15
    pressure: Annotated[Pressure, Field(gt=0)] = 101325.0
    peclet: Annotated[float, Field(gt=0.0, le=1e9)] | None = None
    velocity: Annotated[Velocity, Field(gt=0, le=1000)] | None = None
    temperature_gradient: Annotated[float, Field(gt=0.0, le=1e9)] | None = None
    mobility: Literal["law", "computed"] = "law"
    fractal_dimension: Annotated[float, Field(gt=1.0, le=3.0)] = CAI_SORENSEN[0]
    prefactor: Annotated[float, Field(gt=0.0)] = CAI_SORENSEN[1]
    step: Annotated[float, Field(gt=0.0, le=1.0)] = 0.25
    gap: Annotated[Length, Field(gt=0)] | None = None
    batch: Annotated[int, Field(ge=1, le=1_000_000)] | None = None
    steps_per_launch: Annotated[int, Field(ge=1, le=10_000_000)] = 2000
    max_steps: Annotated[int, Field(ge=1, le=2_000_000_000)] = 100_000_000

    @property
    def drift(self) -> tuple[str, float] | None:
        """(key, value) of the drift given, or None."""
        given = [(k, getattr(self, k)) for k in ("peclet", "velocity", "temperature_gradient")
                 if getattr(self, k) is not None]
        return given[0] if len(given) == 1 else None


class FilmSection(Section):
    """Deposition of the aggregates of the previous stage into a film, periodic in x and y: all
    of them (the particle count is set by aggregates.count), or until a particle top reaches
    `max_height`. `transport`: "ballistic" (straight down, hit and stick) or "langevin" (drift and
    Brownian motion, [film.langevin]). Film height: the `height_quantile` of the particle tops
    z + R; porosity by `porosity_samples` random points between the substrate and that height."""

    width: tuple[Annotated[Length, Field(gt=0)], Annotated[Length, Field(gt=0)]] = (2000e-9, 2000e-9)
    max_height: Annotated[Length, Field(gt=0)] | None = None
    height_quantile: Annotated[float, Field(gt=0.5, le=1.0)] = 0.99
    porosity_samples: Annotated[int, Field(ge=100, le=100_000_000)] = 200_000
    transport: Literal["ballistic", "langevin"] = "ballistic"
    langevin: LangevinSection = LangevinSection()

    @model_validator(mode="after")
    def _one_drift(self) -> "FilmSection":
        if self.transport == "langevin" and self.langevin.drift is None:
            raise ValueError("film.transport = \"langevin\" needs exactly one drift in [film.langevin]: peclet "
                             "(e.g. 10), velocity (e.g. \"0.01 m/s\") or temperature_gradient (K/m, e.g. 1e5)")
        return self


class NeighborsSection(Section):
    """Neighbour search: a pair is listed when r < R_i + R_j + reach + skin."""

    skin: Annotated[Length, Field(ge=0)] = 0.5e-9
    reach: Annotated[Length, Field(ge=0)] = 1.1e-9  # interaction range beyond touching
    pairs_per_particle: Annotated[float, Field(gt=0, le=1000)] = 16.0  # initial pair-list capacity


ComponentContact = registry.override_section(
    "ComponentContact", ("component", "pair"),
    "Contact parameters of one component ([contact.A], [contact.B]); unset keys take [contact]'s value.")
PairContact = registry.override_section(
    "PairContact", ("pair",),
    "Contact parameters of the A-B pair ([contact.AB]); unset keys are mixed from A and B "
    "(docs/models/pair_parameters.md).")


class ContactSection(*reversed(registry.CONFIGS)):  # fields in registry order
    """Non-bonded contact model of TiO2 nanoparticles (docs/models/; Laube et al. 2018): the keys of
    every law of `physics/registry.py`, each law's switch among them.

    Radii: the nominal radius R includes the adsorbed water layer; the core radius is
    R - water_shell, the DEM (contact) radius R + contact_shell. A switched-off term is not
    compiled into the force kernel. The repulsion stiffness k_n is calibrated per pair from the
    adhesion model (capillary + solvation) whatever the switches. Per component, `[contact.A]` and
    `[contact.B]` override the keys that may differ between materials, `[contact.AB]` the mixed
    pair's (docs/models/pair_parameters.md). `on_bonded`: an intact sinter bridge replaces these
    laws on its pair (false), or they act on it too, as in LIGGGHTS (true;
    docs/models/sinter_bridge.md).
    """

    on_bonded: StrictBool = False  # true: the laws act on bonded pairs too, beside the bridge (LIGGGHTS)
    A: ComponentContact | None = None
    B: ComponentContact | None = None
    AB: PairContact | None = None

    @model_validator(mode="after")
    def _pairs_mix(self) -> "ContactSection":
        registry.pair_values(self)  # raises ValueError naming the key a rule cannot mix
        return self


class DemSection(Section):
    """Time integration and the model mode. `time_step = "auto"` takes safety x the period of
    the stiffest oscillator (contacts and sinter bridges) on the lightest particle; a given time
    step above max_safety x that period is refused unless `allow_unstable_time_step`. `mode`:
    "bridges" (breakable sinter bridges), "rigid" (each aggregate one rigid body), "single"
    (no bridges: every contact non-bonded). `perturbation` > 0 moves every particle of the
    state a DEM stage starts from by perturbation x its nominal radius x a uniform random vector
    of [-1, 1]^3 drawn from `perturbation_seed`: one film, other trajectories (the chaos of a
    fixed seed, docs/speed_accuracy.md). `steps_per_launch`: time steps per kernel launch (an
    int >= 1, or "auto": every step asked for in one launch for scenes of at most 1,000 particles
    on a CPU, one per launch otherwise; `taichi_dem.fused`, docs/dem.md); the result does not
    depend on it."""

    mode: Literal["bridges", "rigid", "single"] = "bridges"

    time_step: Annotated[Time, Field(gt=0)] | Literal["auto"] = "auto"
    time_step_safety: Annotated[float, Field(gt=0.0, le=1.0)] = 0.05
    max_safety: Annotated[float, Field(gt=0.0, le=1.0)] = 0.08  # energy error < 1 % (docs/time_step.md)
    allow_unstable_time_step: StrictBool = False
    substrate: StrictBool = True
    max_overlap: Annotated[Length, Field(gt=0)] | None = None  # None: the cores touch
    perturbation: Annotated[float, Field(ge=0.0, le=1e-3)] = 0.0
    perturbation_seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    steps_per_launch: Annotated[int, Field(ge=1, le=2**30)] | Literal["auto"] = "auto"

    @model_validator(mode="after")
    def _safety_capped(self) -> "DemSection":
        if self.time_step == "auto" and self.time_step_safety > self.max_safety and not self.allow_unstable_time_step:
            raise ValueError(f"dem.time_step_safety = {self.time_step_safety:g} is above dem.max_safety = "
                             f"{self.max_safety:g}, the largest safety whose energy error is bounded "
                             "(docs/time_step.md); lower it, or set dem.allow_unstable_time_step = true")
        return self


class SinterBridgeSection(Section):
    """Potyondy-Cundall beam of a sinter bridge (docs/models/sinter_bridge.md): Young's modulus
    and Poisson ratio of the bridge, tensile and shear strength at which it breaks. `kinematics`:
    "potyondy_cundall" (frame-objective: a rigid motion of the pair stresses nothing) or
    "liggghts_nano" (the rates and history update of LIGGGHTS-NANO's bond model);
    `compression_breaks`: the fibre stress counts the axial stress in compression too
    (LIGGGHTS-NANO), not only in tension."""

    youngs_modulus: Annotated[Pressure, Field(gt=0)] = 56e9
    poisson_ratio: Annotated[float, Field(gt=-1.0, lt=0.5)] = 0.28
    tensile_strength: Annotated[Pressure, Field(gt=0)] = 4.2e9
    shear_strength: Annotated[Pressure, Field(gt=0)] = 4.2e9
    kinematics: Literal["potyondy_cundall", "liggghts_nano"] = "potyondy_cundall"
    compression_breaks: StrictBool = False


DemPhase = Literal["load", "hold", "unload", "relax"]


class DampingSection(Section):
    """Background damping models (docs/models/background_damping.md), on top of the background
    rate of each phase (relax.background_damping, compaction.loading_damping,
    compaction.relax.background_damping), which damps velocities: `rotational` damps the spins
    at the same rate ("same") or at this rate in every phase; `viscous` is LIGGGHTS's `fix
    viscous gamma`, a drag F = -gamma v on every particle (kg/s; spins undamped), in the phases
    `viscous_phases` (the relax stage is "relax")."""

    rotational: Literal["same"] | Annotated[Rate, Field(ge=0)] = "same"
    viscous: Annotated[Drag, Field(ge=0)] = 0.0
    viscous_phases: tuple[DemPhase, ...] = ("load", "hold", "unload", "relax")


class RelaxSection(Section):
    """The `relax` scene: integrate with background (viscous) damping until the state is at rest:
    the mean kinetic energy per particle below `kinetic_energy`, and the largest net force on a
    particle below `force_tolerance` x the typical contact force (the mean magnitude of the pair
    forces); checked every `record_every` steps."""

    kinetic_energy: Annotated[Energy, Field(gt=0)] = 1e-22
    force_tolerance: Annotated[float, Field(gt=0)] = 1.0
    background_damping: Annotated[Rate, Field(ge=0)] = 1e10
    max_time: Annotated[Time, Field(gt=0)] = 10e-9
    record_every: Annotated[int, Field(ge=1, le=10_000_000)] = 200


class CompactionSection(Section):
    """The `compaction` scene (docs/dem.md, protocol). The plate starts `start_gap` above
    the highest particle top. During loading and hold it is a servo on force: pressed down by
    the target pressure P times the box area, pushed up by the film, with the mass
    P A servo_time / plate_speed (the target force alone stops it from plate_speed in
    servo_time) and its speed capped at plate_speed, so it approaches at plate_speed and slows as
    the film pushes back; its velocity is updated every `control_every` steps from the plate force
    averaged over them. Loading ends when the film has stopped the plate; the stress is held for
    `hold_time` (its mean over the hold is P up to the plate's change of momentum); the plate is
    lifted at plate_speed until it is `start_gap` clear of the film; the film then relaxes with
    background damping as in [compaction.relax] (the plate stays). `pressures` run as a series,
    each from the as-deposited film (`series = "independent"`) or from the last relaxed film
    ("sequential"). Records go to compaction.csv every `record_every` steps; `loading_damping` is
    background damping during approach, hold and unloading; `max_time` bounds each phase (relax
    has its own). The plate's contact model and adhesion are [walls.plate]'s.

    `control = "displacement"` drives the plate instead (LIGGGHTS's `fix move/mesh linear`; one
    run, `pressures` and the servo keys unused): it starts at `plate_start` (an absolute height;
    default start_gap above the highest particle top), moves down at plate_speed for `travel` or to
    `final_height` (a whole number of steps, ending exactly there), holds still for `hold_time`
    (0 allowed), then is lifted at `withdraw_speed` (default plate_speed) until start_gap clear of
    the film (`withdraw = "lift"`) or removed at once ("remove"), and the film relaxes; the stresses
    on plate and substrate are recorded all along."""

    pressures: Annotated[tuple[Annotated[Pressure, Field(gt=0)], ...], Field(min_length=1)] = (10e6,)
    series: Literal["independent", "sequential"] = "independent"
    plate_speed: Annotated[Velocity, Field(gt=0, le=1000)] = 0.5
    start_gap: Annotated[Length, Field(gt=0)] = 2e-9
    hold_time: Annotated[Time, Field(ge=0)] = 1e-9
    hold_tolerance: Annotated[float, Field(gt=0, lt=1)] = 0.05
    servo_time: Annotated[Time, Field(gt=0)] = 50e-12
    loading_damping: Annotated[Rate, Field(ge=0)] = 0.0
    control_every: Annotated[int, Field(ge=1, le=100_000)] = 10
    record_every: Annotated[int, Field(ge=1, le=10_000_000)] = 1000
    max_time: Annotated[Time, Field(gt=0)] = 100e-9
    control: Literal["force", "displacement"] = "force"
    plate_start: Annotated[Length, Field(gt=0)] | None = None
    travel: Annotated[Length, Field(gt=0)] | None = None
    final_height: Annotated[Length, Field(gt=0)] | None = None
    withdraw: Literal["lift", "remove"] = "lift"
    withdraw_speed: Annotated[Velocity, Field(gt=0, le=1000)] | None = None
    relax: RelaxSection = RelaxSection()

    @model_validator(mode="after")
    def _displacement(self) -> "CompactionSection":
        given = [k for k in ("travel", "final_height") if getattr(self, k) is not None]
        if self.control == "displacement" and len(given) != 1:
            raise ValueError("control = \"displacement\" moves the plate by a travel or to a final_height: give "
                             f"exactly one of them (given: {given or 'neither'})")
        driven_keys = given + (["plate_start"] if self.plate_start is not None else [])
        if self.control == "force" and driven_keys:
            raise ValueError(f"{', '.join(driven_keys)}: keys of control = \"displacement\"; the force servo "
                             "starts start_gap above the film and stops on the film's force")
        if self.final_height is not None and self.plate_start is not None and self.final_height >= self.plate_start:
            raise ValueError(f"final_height {self.final_height * 1e9:g} nm is not below plate_start "
                             f"{self.plate_start * 1e9:g} nm")
        return self

    @model_validator(mode="before")
    @classmethod
    def _moved_keys(cls, raw: Any) -> Any:
        if isinstance(raw, dict) and "plate_adhesion" in raw:
            raise ValueError("compaction.plate_adhesion moved to walls.plate.adhesion (the plate's wall model, "
                             "docs/models/walls.md)")
        return raw


class ResistanceSection(Section):
    """Resistor network of the film (analysis.network): resistivities in ohm m per component,
    tunnelling R_0 exp(2 s / decay_length) across gaps s up to tunnel_range (0: none), electrodes
    in-plane (x = 0 and x = L_x) and through-plane (substrate and plate or film top), a sensor of
    electrode length and gap for the in-plane case, the relative residual of the AMG solve."""

    enabled: StrictBool = True
    directions: tuple[Literal["in_plane", "through_plane"], ...] = ("in_plane", "through_plane")
    resistivity_a: Annotated[float, Field(gt=0)] = 1.0
    resistivity_b: Annotated[float, Field(gt=0)] = 1.0
    tunnel_resistance: Annotated[float, Field(gt=0)] = 1e4
    tunnel_decay_length: Annotated[Length, Field(gt=0)] = 1e-9
    tunnel_range: Annotated[Length, Field(ge=0)] = 0.0
    sensor_length: Annotated[MacroLength, Field(gt=0)] = 1e-3
    sensor_gap: Annotated[MacroLength, Field(gt=0)] = 1e-4
    rtol: Annotated[float, Field(gt=0, lt=1e-3)] = 1e-10
    solver: Literal["auto", "amg", "direct"] = "auto"  # auto: sparse LU up to 1e6 unknowns, pyamg above


class AnalysisSection(Section):
    """Film analysis (docs/analysis.md): grid porosity between the substrate and the film
    height (the `height_quantile` of the particle tops) minus `top_skin`, on a grid of spacing
    `grid_spacing` filled in chunks of at most `max_chunk_points` points; contacts by the
    `contact_factor` rule on nominal radii; the pore size distribution (local thickness, exact on
    the grid) on the same grid, whole up to `max_pore_grid_points` points and streamed along z in
    chunks of that many above, point for point the same; its VTK image for grids of at most
    `max_image_points` points. A grid of more than `max_grid_points` points is refused, with its
    estimated memory and time, before it is filled."""

    grid_spacing: Annotated[Length, Field(gt=0)] = 1e-9
    top_skin: Annotated[Length, Field(ge=0)] = 0.0
    height_quantile: Annotated[float, Field(gt=0.5, le=1.0)] = 0.99
    max_chunk_points: Annotated[int, Field(ge=1000, le=4_000_000_000)] = 64_000_000
    contact_factor: Annotated[float, Field(gt=1.0, le=1.5)] = 1.01
    pore_sizes: StrictBool = True
    max_pore_grid_points: Annotated[int, Field(ge=1000, le=2_000_000_000)] = 100_000_000  # held at once, ~12 B each
    pore_size_bins: Annotated[int, Field(ge=2, le=1000)] = 40
    max_image_points: Annotated[int, Field(ge=0)] = 500_000_000  # vtk/pore_size.vti: 4 bytes a point
    max_grid_points: Annotated[int, Field(ge=1000)] = 20_000_000_000  # a larger grid is refused before it is filled
    vtk: StrictBool = True  # vtk/pore_size.vti and vtk/particles_analysis.vtp
    resistance: ResistanceSection = ResistanceSection()


class ProjectionSection(Section):
    """The projections stage (docs/mixing.md, "2D"): what a microscope sees. target "aggregates":
    each aggregate alone, along `orientations` random directions (uniform on the sphere, from
    run.seed); "state": the whole state along `direction` (default the top view; a film wraps
    with its periodic cell). `pixel`: the image's pixel; `psi`: the visible fraction a particle
    needs to be measured (accessible); 2D contacts within `contact_factor` x (r_i + r_j);
    `attenuation_length` of the TEM-like image; `images`: how many projections also write their
    pictures (component colours, TEM-like grey, the label image)."""

    target: Literal["aggregates", "state"] = "aggregates"
    orientations: Annotated[int, Field(ge=1, le=10_000)] = 8
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    pixel: Annotated[Length, Field(gt=0)] = 0.5e-9
    psi: Annotated[float, Field(ge=0.0, le=1.0)] = 0.5
    contact_factor: Annotated[float, Field(ge=1.0, le=2.0)] = 1.01
    attenuation_length: Annotated[Length, Field(gt=0)] = 50e-9
    images: Annotated[int, Field(ge=0, le=1000)] = 2

    @model_validator(mode="after")
    def _direction(self) -> "ProjectionSection":
        if not sum(v * v for v in self.direction) > 0:
            raise ValueError(f"direction {list(self.direction)}: the view direction needs a length (not all zero)")
        return self


class ExportSection(Section):
    """What the export stage writes (vtk/particles.pvd, bonds.pvd, walls.pvd and
    vtk/open_in_paraview.py; state.data with `lammps`), and what the DEM stages show as they run
    (docs/viewing.md): with `frames_every` (simulated time, e.g. "0.1 ns") or `frames_every_steps`
    (default neither) the relax and compaction stages write particle, bond and wall frames into
    vtk/<stage>/ with their .pvd series (`series_format = "xdmf"`: the particles and bonds as
    XDMF + one HDF5 file instead, for 10^5-10^6 particles); with `movie` the compaction stage
    writes plots/compaction.gif, a side view of up to `movie_frames` frames spread over the run."""

    vtk: StrictBool = True
    lammps: StrictBool = False
    frames_every: Annotated[Time, Field(gt=0)] | None = None
    frames_every_steps: Annotated[int, Field(ge=1)] | None = None
    series_format: Literal["vtp", "xdmf"] = "vtp"
    movie: StrictBool = True
    movie_frames: Annotated[int, Field(ge=2, le=1000)] = 60

    @model_validator(mode="after")
    def _one_interval(self) -> "ExportSection":
        if self.frames_every is not None and self.frames_every_steps is not None:
            raise ValueError("frames_every and frames_every_steps both given: set one (a simulated time or a "
                             "number of steps)")
        return self


class Config(Section):
    """A whole run. Sections left out of the file take their defaults."""

    run: RunSection = RunSection()
    backend: BackendSection = BackendSection()
    particles: ParticlesSection = ParticlesSection()
    aggregates: AggregatesSection = AggregatesSection()
    film: FilmSection = FilmSection()
    neighbors: NeighborsSection = NeighborsSection()
    contact: ContactSection = ContactSection()
    dem: DemSection = DemSection()
    walls: WallsSection = WallsSection()
    sinter_bridge: SinterBridgeSection = SinterBridgeSection()
    damping: DampingSection = DampingSection()
    relax: RelaxSection = RelaxSection()
    compaction: CompactionSection = CompactionSection()
    analysis: AnalysisSection = AnalysisSection()
    projection: ProjectionSection = ProjectionSection()
    export: ExportSection = ExportSection()


class ConfigError(ValueError):
    """Invalid configuration; `messages` has one line per problem, each naming the key path."""

    def __init__(self, source: str, messages: list[str]):
        self.source = source
        self.messages = messages
        one = len(messages) == 1
        super().__init__(f"invalid config {source}: {messages[0]}" if one else
                         f"invalid config {source}:\n" + "\n".join(f"  - {m}" for m in messages))


# ----------------------------------------------------------------------------- loading

def replica_configs(cfg: Config) -> list[Config]:
    """The run.replicas runs of a config: replica r with run.seed + r and dem.perturbation_seed + r,
    each a run of one replica."""
    return [cfg.model_copy(update={
        "run": cfg.run.model_copy(update={"seed": cfg.run.seed + r, "replicas": 1}),
        "dem": cfg.dem.model_copy(update={"perturbation_seed": cfg.dem.perturbation_seed + r})})
        for r in range(cfg.run.replicas)]


def load_config(path: str | Path | None = None, overrides: typing.Sequence[str] = ()) -> Config:
    """Read a TOML config (None: the embedded quickstart), apply `--set key=value` overrides,
    validate. Raises ConfigError with every problem found."""
    source, text = _read_source(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, [f"not valid TOML: {exc}"]) from None
    _input_beside(raw, Path(source).parent)
    return validate_config(raw, source, overrides)


def _input_beside(raw: dict[str, Any], folder: Path) -> None:
    """A relative `run.input` or `walls.<wall>.mesh` of a config file is relative to the file's
    folder (an override's to the working directory: it is applied after this)."""
    walls = raw.get("walls") if isinstance(raw.get("walls"), dict) else {}
    for table, key in [(raw.get("run"), "input")] + [(walls.get(w), "mesh") for w in ("substrate", "plate")]:
        given = table.get(key) if isinstance(table, dict) else None
        if isinstance(given, str) and given and not Path(given).is_absolute():
            table[key] = str((folder / given).resolve())


def validate_config(raw: dict[str, Any], source: str = "<dict>", overrides: typing.Sequence[str] = ()) -> Config:
    """Validate a raw mapping (with `section.key=value` overrides applied, over its run.preset's
    values) into a frozen Config."""
    for item in overrides:
        _apply_override(raw, item, source)
    raw = _with_preset(raw, source)
    non_finite = _non_finite(raw)
    if non_finite:
        raise ConfigError(source, non_finite)
    try:
        cfg = Config.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(source, error_lines(exc.errors())) from None
    from taichi_dem.wall_mesh import WallMeshError, resolved

    try:
        return resolved(cfg)
    except WallMeshError as exc:
        raise ConfigError(source, [str(exc)]) from None


PRESETS = typing.get_args(typing.get_args(RunSection.model_fields["preset"].annotation)[0])


def _with_preset(raw: dict[str, Any], source: str) -> dict[str, Any]:
    """`raw` over the values of its run.preset (configs/presets/<name>.toml): each key the
    preset sets counts where `raw` does not set it. Raises ConfigError for an unknown preset."""
    run = raw.get("run")
    name = run.get("preset") if isinstance(run, dict) else None
    return raw if name is None else merged(preset_table(name, source), raw)


def preset_table(name: str, source: str = "<dict>") -> dict[str, Any]:
    """The values of a preset (configs/presets/<name>.toml) as nested tables; ConfigError naming
    run.preset for an unknown one."""
    if name not in PRESETS:
        raise ConfigError(source, [f"run.preset = {name!r}: allowed {', '.join(map(repr, PRESETS))} "
                                   "(configs/presets/, docs/speed_accuracy.md)"])
    return tomllib.loads(embedded_config_path(f"presets/{name}").read_text(encoding="utf-8"))


def merged(under: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Tables merged key by key, `over` winning (a new dict; neither input changes)."""
    out = dict(under)
    for key, value in over.items():
        both = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = merged(out[key], value) if both else value
    return out


def embedded_config_path(name: str = "quickstart") -> Path:
    """Path of a config shipped with the package (the `configs/` folder)."""
    return Path(str(resources.files("taichi_dem.configs").joinpath(f"{name}.toml")))


def _read_source(path: str | Path | None) -> tuple[str, str]:
    p = embedded_config_path() if path is None else Path(path)
    try:
        return str(p), p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(p), [f"cannot read the file: {exc.strerror}"]) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(p), [f"not UTF-8 text (byte {exc.start}: {exc.object[exc.start:exc.start + 1]!r}); "
                                   "a config is a UTF-8 TOML file"]) from None


def _non_finite(node: Any, path: str = "") -> list[str]:
    """Key paths of the inf and nan numbers of a raw TOML mapping (TOML spells them inf, nan)."""
    if isinstance(node, dict):
        return [p for key, value in node.items() for p in _non_finite(value, f"{path}.{key}" if path else str(key))]
    if isinstance(node, list):
        return [p for k, value in enumerate(node) for p in _non_finite(value, f"{path}.{k}")]
    return [f"{path}: not a finite number; got {node}"] if isinstance(node, float) and not math.isfinite(node) else []


def _apply_override(raw: dict[str, Any], item: str, source: str) -> None:
    """`section.key=value`: the value is read as a TOML value, or as a plain string if it is not."""
    key, sep, text = item.partition("=")
    if not sep or not all(key.strip().split(".")):
        raise ConfigError(source, [f"--set {item!r}: expected section.key=value"])
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    set_key(raw, key.strip(), value, source, f"--set {item!r}")


def set_key(raw: dict[str, Any], key: str, value: Any, source: str, where: str) -> None:
    """Set the dotted `key` (section.key) of a raw config mapping to `value`, making the sections
    on the way; `where` names the setting in the error when a part of the path is not a section."""
    parts = key.split(".")
    node = raw
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(source, [f"{where}: {part!r} is not a section"])
    node[parts[-1]] = value


def unknown_key(key: str, model: type[BaseModel] | None = None, _done: str = "") -> str | None:
    """None when the dotted `key` names a config key (a section's field, through sub-sections
    and unions of sections), else a message naming the first unknown part and what is allowed."""
    model = Config if model is None else model
    head, _, rest = key.partition(".")
    field = _fields(model).get(head)
    whole = _done + key
    if field is None:
        return f"{whole!r}: no key {head!r} in [{_done.rstrip('.') or 'top level'}]; allowed: " \
               f"{', '.join(_fields(model))}"
    if not rest:
        return None
    sections = _sections_of(field.annotation)
    if not sections:
        return f"{whole!r}: {_done + head!r} is a value, not a section"
    problems = [unknown_key(rest, s, f"{_done}{head}.") for s in sections]
    return None if None in problems else problems[0]


def _fields(model: type[BaseModel]) -> dict[str, Any]:
    """A model's fields by the names a config file spells them (the alias where there is one)."""
    return {f.alias or name: f for name, f in model.model_fields.items()}


def _sections_of(annotation: Any) -> list[type[BaseModel]]:
    """The config sections a field's type may hold (through Annotated, unions and Optional)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [s for arg in typing.get_args(annotation) for s in _sections_of(arg)]


_TAGS = {"tabulated", "lognormal", "monodisperse"}  # the tags of the distribution unions


def error_lines(errors: list[dict[str, Any]]) -> list[str]:
    """One line per config key from pydantic's errors: the alternatives of a union (`X | None`,
    a quantity or "auto") merged into one line, pydantic's internal location names left out."""
    by_path: dict[str, list[dict[str, Any]]] = {}
    for err in errors:
        loc = [str(p) for p in err["loc"] if not ("[" in str(p) or str(p) in _TAGS or str(p) == "none")]
        by_path.setdefault(".".join(loc) or "<top level>", []).append({**err, "loc": loc})
    out = []
    for path, group in by_path.items():
        if any(other.startswith(path + ".") for other in by_path):  # a list too short for its failed items
            group = [e for e in group if e["type"] != "too_short"]
            if not group:
                continue
        main = [e for e in group if e["type"] not in ("literal_error", "none_required")] or group[:1]
        line = _describe(main[0])
        alternatives = [e["ctx"]["expected"] for e in group if e["type"] == "literal_error" and e is not main[0]]
        out.append(line + "".join(f" (or {a})" for a in alternatives))
    return out


def _describe(err: dict[str, Any]) -> str:
    """One line for one pydantic error: key path, value, what is allowed."""
    loc = [str(p) for p in err["loc"]]
    path = ".".join(loc) or "<top level>"
    value = err.get("input")
    if err["type"] == "extra_forbidden" and _scope_hint(loc):
        return f"{path}: {_scope_hint(loc)}"
    if err["type"] == "extra_forbidden":
        allowed = _field_names_at(Config, loc[:-1])
        guess = difflib.get_close_matches(loc[-1], allowed, n=1)
        hint = f"; did you mean {guess[0]!r}?" if guess else ""
        return f"{path}: unknown key{hint} (allowed here: {', '.join(allowed)})"
    if err["type"] == "union_tag_invalid":
        return f"{path}.kind: {err['ctx']['tag']!r} is not a kind; allowed: {err['ctx']['expected_tags']}"
    if err["type"] in ("model_type", "model_attributes_type", "dict_type"):
        return f"{path}: expected a table of keys (a TOML section); got {json.dumps(value)}"
    if err["type"] == "missing" and loc and loc[-1].isdigit():
        return f"{'.'.join(loc[:-1])}: needs an item at position {int(loc[-1]) + 1}; got {json.dumps(value)}"
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    shown = json.dumps(value) if isinstance(value, (str, int, float, bool, list)) else repr(value)
    if isinstance(value, dict):
        return f"{path}: {msg}"
    return f"{path}: {msg}; got {shown}"


def _scope_hint(loc: list[str]) -> str:
    """Why a [contact] key cannot stand in a component or pair table ("" when that is not the error)."""
    if len(loc) != 3 or loc[0] != "contact" or loc[1] not in (*registry.COMPONENTS, registry.PAIR):
        return ""
    scope = {name: key.scope for name, (_, key) in registry.keys("run", "component", "pair").items()}.get(loc[2])
    if scope == "run":
        return "one value for the run (the same for every component): set it in [contact]"
    if scope == "component" and loc[1] == registry.PAIR:
        return "a property of each component: set it in [contact.A] or [contact.B], the pair's value follows " \
               "from them (docs/models/pair_parameters.md)"
    return ""


def _field_names_at(model: type[BaseModel], loc: list[str]) -> list[str]:
    """Field names of the (sub)model at a location inside Config (an optional table unwrapped)."""
    for part in loc:
        field = _fields(model).get(part)
        inner = [t for t in (field.annotation, *typing.get_args(field.annotation)) if field is not None
                 and isinstance(t, type) and issubclass(t, BaseModel)] if field is not None else []
        if not inner:
            return []
        model = inner[0]
    return list(_fields(model))


# ----------------------------------------------------------------------------- printing

def config_to_dict(cfg: BaseModel) -> dict[str, Any]:
    """Resolved config as plain data, quantities as unit strings (round-trips through TOML)."""
    out: dict[str, Any] = {}
    for name, field in type(cfg).model_fields.items():
        value = getattr(cfg, name)
        if isinstance(value, BaseModel):
            out[field.alias or name] = config_to_dict(value)
        else:
            out[field.alias or name] = _display(value, field.annotation, field.metadata)
    return out


def _display(value: Any, annotation: Any, metadata: list[Any]) -> Any:
    spec = next((m for m in metadata if isinstance(m, QuantitySpec)), None)
    union = typing.get_origin(annotation) in (Union, types.UnionType)
    for candidate in (annotation, *(typing.get_args(annotation) if union else ())):  # an optional quantity
        if spec is None and typing.get_origin(candidate) is Annotated:
            spec = next((m for m in typing.get_args(candidate)[1:] if isinstance(m, QuantitySpec)), None)
    if spec is not None and isinstance(value, (int, float)) and not isinstance(value, bool):
        return spec.format(value)
    if isinstance(value, tuple):
        args = typing.get_args(annotation)
        item_types = args if len(args) == len(value) and Ellipsis not in args else [args[0] if args else Any] * len(value)
        return [_display(v, t, []) for v, t in zip(value, item_types)]
    return value


def config_to_toml(cfg: Config) -> str:
    """Resolved config as TOML text, quantities with their units."""
    lines: list[str] = []
    for section, values in config_to_dict(cfg).items():
        _emit_table(lines, section, values)
    return "\n".join(lines)


def _emit_table(lines: list[str], path: str, values: dict[str, Any]) -> None:
    lines.append(f"[{path}]")
    lines.extend(f"{key} = {_toml_value(v)}" for key, v in values.items()
                 if v is not None and not isinstance(v, dict))
    lines.append("")
    for key, v in values.items():
        if isinstance(v, dict):
            _emit_table(lines, f"{path}.{key}", v)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)

"""Checks of a config beyond its schema, before any work (README, "Checking a config"): run by
`taichi-dem validate` and at the start of `taichi-dem run`, so that a mistake costs seconds, not
the hours of the stages before the one it breaks.

`problems` needs no backend: the stage order, the size tables, the box against the largest
particle, the kernel cache folder. `time_step_problems` needs the backend started (the contact
model's force samples run as a kernel): an explicit `dem.time_step` against the stable limit of
the config's radii, and the phase durations against `run.max_steps`. `explain` (`taichi-dem
validate --explain`) says which model the config implies: the laws, pair table, mode and walls the
DEM kernels compile and why, and the time step they will get.
"""
from __future__ import annotations

import typing

import numpy as np

from taichi_dem.backend import cache_dir_problem
from taichi_dem.config import Config, ConfigError, StageName

ORDER = typing.get_args(StageName)  # a valid order of all stages
GENERATORS = ("particles", "aggregates")
DEM_STAGES = ("relax", "compaction")


def check(cfg: Config, source: str) -> None:
    """Raise ConfigError (every problem, one line each) when the config cannot run (`problems`)."""
    _raise(source, problems(cfg))


def check_time_step(cfg: Config, source: str) -> None:
    """With the backend started, after `check`: raise ConfigError for `time_step_problems`."""
    _raise(source, time_step_problems(cfg))


def _raise(source: str, found: list[str]) -> None:
    if found:
        raise ConfigError(source, found)


def problems(cfg: Config) -> list[str]:
    """What makes the config unrunnable, found without the backend."""
    found = [p for p in (stage_order_problem(cfg.run.stages, cfg.run.input is not None),
                         cache_dir_problem(cfg.backend.cache_dir)) if p]
    found += replica_problems(cfg)
    radii, tables = _radius_range(cfg)
    found += tables
    if radii is not None:
        largest = 2.0 * radii[1]
        if "aggregates" in cfg.run.stages and "film" in cfg.run.stages and min(cfg.film.width) < largest:
            found.append(f"film.width {[f'{w * 1e9:g} nm' for w in cfg.film.width]}: smaller than the largest "
                         f"particle ({largest * 1e9:.4g} nm across, from aggregates.radius)")
        if "particles" in cfg.run.stages and min(cfg.particles.box) < largest:
            found.append(f"particles.box {[f'{b * 1e9:g} nm' for b in cfg.particles.box]}: smaller than the largest "
                         f"particle ({largest * 1e9:.4g} nm across, particles.radius_max)")
    return found


def replica_problems(cfg: Config) -> list[str]:
    """Why run.replicas cannot run: replicas step together in the DEM stages (one is needed),
    not as rigid aggregates, and replicas of one input state differ only by dem.perturbation."""
    n, found = cfg.run.replicas, []
    if n == 1:
        return found
    if not set(DEM_STAGES) & set(cfg.run.stages):
        found.append(f"run.replicas = {n}: the replicas step together in the DEM stages, and run.stages "
                     f"{list(cfg.run.stages)} has neither 'relax' nor 'compaction'; add one, or set run.replicas = 1 "
                     "(or sweep seeds)")
    if cfg.dem.mode == "rigid":
        found.append(f"run.replicas = {n} with dem.mode = 'rigid': replicas of rigid aggregates are not supported; "
                     "use dem.mode = 'bridges' or 'single', or run.replicas = 1")
    if cfg.dem.perturbation_seed + n > 2**63:
        found.append(f"dem.perturbation_seed {cfg.dem.perturbation_seed} + run.replicas {n} - 1: past 2^63 - 1")
    if cfg.run.input is not None and cfg.dem.perturbation == 0.0:
        found.append(f"run.replicas = {n} of run.input with dem.perturbation = 0: every replica would be the same "
                     "run; set dem.perturbation > 0 (each replica gets dem.perturbation_seed + r)")
    return found


def stage_order_problem(stages: tuple[str, ...], from_input: bool = False) -> str | None:
    """Why the stages cannot run in this order (None if they can): every stage after a generating
    one (particles or aggregates, one of them), film after aggregates; with an input state
    (`from_input`: run.input) no generating stage, every stage starts from the input."""
    if from_input:
        listed = [s for s in stages if s in GENERATORS]
        if listed:
            return (f"run.stages {list(stages)}: {listed[0]!r} would replace the input state of run.input; with an "
                    f"input list no generating stage, e.g. {[s for s in stages if s not in GENERATORS]}")
        return None
    why = None
    generated = None
    for stage in stages:
        if stage in GENERATORS:
            if generated is not None:
                why = f"{stage!r} would replace the particle set of {generated!r}: list one generating stage"
                break
            generated = stage
        elif stage == "film" and generated != "aggregates":
            why = "'film' deposits aggregates: list 'aggregates' before it"
            break
        elif generated is None:
            why = f"{stage!r} needs a particle set: list a generating stage ('aggregates' or 'particles') before it"
            break
    if why is None:
        return None
    return f"run.stages {list(stages)}: {why}; a valid order: {_valid_order(stages)}"


def _valid_order(stages: tuple[str, ...]) -> list[str]:
    names = set(stages)
    if "film" in names or "aggregates" in names:
        names = (names - {"particles"}) | {"aggregates"}
    elif "particles" not in names:
        names.add("particles")
    return sorted(names, key=ORDER.index)


def _radius_range(cfg: Config) -> tuple[tuple[float, float] | None, list[str]]:
    """((smallest, largest) nominal radius in m that the generating stage makes, or None), and
    the problems of its size tables."""
    from taichi_dem.generation.aggregates import count_distribution, radius_distribution
    from taichi_dem.generation.sizes import SizeTableError

    if cfg.run.input is not None:
        return _input_radii(cfg)
    if "aggregates" in cfg.run.stages:
        found = []
        try:
            count_distribution(cfg.aggregates.size, cfg.aggregates.radius)
        except SizeTableError as exc:
            found.append(f"aggregates.size.table: {exc}")
        try:
            radii = radius_distribution(cfg.aggregates.radius).sample(np.random.default_rng(0), 100_000) * 1e-9
        except SizeTableError as exc:
            return None, [*found, f"aggregates.radius.table: {exc}"]
        return (float(radii.min()), float(radii.max())), found
    if "particles" in cfg.run.stages:
        return (cfg.particles.radius_min, cfg.particles.radius_max), []
    return None, []


def _components(cfg: Config) -> list[int]:
    """The components (indices) the generating stage or the input makes."""
    from taichi_dem.inputs import load_input

    if cfg.run.input is not None:
        return sorted({int(c) for c in load_input(cfg).component})
    gen = cfg.aggregates if "aggregates" in cfg.run.stages else cfg.particles
    if gen.components == 1 or gen.fraction_a == 1.0:
        return [0]
    return [1] if gen.fraction_a == 0.0 else [0, 1]


def explain(cfg: Config) -> list[str]:
    """With the backend started, after `check`: the model of the config's DEM stages (what the
    kernels compile and why, `dem.scene_terms`) and the time step (`time_step_for`; before the
    film exists, from the contacts and walls: the bridges' modes can only shorten it), one line
    each. A config without a DEM stage compiles no model."""
    from taichi_dem.dem import hertz_walls, scene_terms
    from taichi_dem.inputs import load_input
    from taichi_dem.model import ContactModel
    from taichi_dem.physics.sinter_bridge import BridgeModel
    from taichi_dem.time_step import bond_geometry, time_step_for
    from taichi_dem.units import Dim, to_si

    stages = [s for s in cfg.run.stages if s in DEM_STAGES]
    radii, _ = _radius_range(cfg)
    if not stages or radii is None:
        return ["model: no DEM stage (relax, compaction) listed: no model is compiled"]
    radii_nm = np.array(radii) * 1e9
    model = ContactModel.from_config(cfg.contact, radii_nm, components=_components(cfg))
    snap = load_input(cfg) if cfg.run.input is not None else None
    bridges = BridgeModel.from_config(cfg.sinter_bridge) if cfg.dem.mode == "bridges" else None
    intact = int(snap.bond_intact.sum()) if snap is not None else None
    plate = "compaction" in stages
    terms = scene_terms(model, cfg.dem.mode, bridges, intact, cfg.dem.substrate, plate, cfg.walls)
    lines = [f"model of the {' and '.join(stages)} stage{'s' * (len(stages) > 1)}, particles of "
             f"{radii_nm.min():.3g}-{radii_nm.max():.3g} nm:"]
    lines += [f"  {t.line()}" for t in terms]
    geometry = bond_geometry(snap) if snap is not None and bridges is not None and intact else None
    step = time_step_for(model, radii_nm, cfg.dem, bridges if geometry is not None else None, geometry,
                         hertz_walls=hertz_walls(cfg.walls, cfg.dem.substrate, plate))
    lines.append(f"time step: {to_si(step.dt, Dim.TIME):.4g} s = {step.safety:.3g} x the period "
                 f"{to_si(step.period, Dim.TIME):.4g} s of the stiffest {step.stiffest}"
                 + ("" if cfg.dem.time_step == "auto" else " (dem.time_step as given)"))
    if bridges is not None and geometry is None:
        lines.append("  the sinter bridges' modes are known once the film exists; a stiffer bridge shortens the step "
                     "(the run logs the one it takes)")
    return lines


def _input_radii(cfg: Config) -> tuple[tuple[float, float] | None, list[str]]:
    """(smallest, largest) nominal radius of the input state, or the reason it cannot be read."""
    from taichi_dem.inputs import load_input

    try:
        snap = load_input(cfg)
    except (ValueError, OSError) as exc:  # a bad data or state file: LammpsDataError, StateFileError
        text = str(exc)
        return None, [text if text.startswith("run.input = ") else f"run.input = {cfg.run.input!r}: {text}"]
    if snap.n == 0:
        return None, [f"run.input = {cfg.run.input!r}: holds no particles"]
    return (float(snap.radius.min()), float(snap.radius.max())), []


def time_step_problems(cfg: Config) -> list[str]:
    """With the backend started: an explicit dem.time_step above the stable limit of the
    contacts between the config's radii (`choose_time_step`: an error, or a warning with the
    ratio when dem.allow_unstable_time_step), and phase durations of more than run.max_steps
    steps."""
    from taichi_dem.model import ContactModel
    from taichi_dem.time_step import UnstableTimeStepError, time_step_for
    from taichi_dem.units import Dim, to_kernel, to_si

    if not any(s in cfg.run.stages for s in DEM_STAGES):
        return []
    radii, _ = _radius_range(cfg)
    if radii is None:
        return []
    radii_nm = np.array(radii) * 1e9
    try:
        step = time_step_for(ContactModel.from_config(cfg.contact, radii_nm), radii_nm, cfg.dem)
    except UnstableTimeStepError as exc:
        return [f"{exc} (contacts between the radii {radii_nm.min():.3g}-{radii_nm.max():.3g} nm)"]
    found = []
    for key, duration in _durations(cfg):
        steps = to_kernel(duration, Dim.TIME) / step.dt
        if steps > cfg.run.max_steps:
            found.append(f"{key} = {duration:.4g} s is {steps:.3g} steps of {to_si(step.dt, Dim.TIME):.3g} s, more than "
                         f"run.max_steps = {cfg.run.max_steps:.3g}; shorten it or raise run.max_steps")
    return found


def _durations(cfg: Config) -> list[tuple[str, float]]:
    """(key, seconds) of the phase limits of the DEM stages listed."""
    out = []
    if "relax" in cfg.run.stages:
        out.append(("relax.max_time", cfg.relax.max_time))
    if "compaction" in cfg.run.stages:
        c = cfg.compaction
        out += [("compaction.max_time", c.max_time), ("compaction.hold_time", c.hold_time),
                ("compaction.relax.max_time", c.relax.max_time)]
    return out


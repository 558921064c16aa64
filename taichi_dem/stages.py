"""The stages a config can list in `run.stages`, by name. Each takes the run context and the
previous stage's snapshot and returns the new snapshot and its results (JSON-able)."""
from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from taichi_dem import preflight
from taichi_dem.config import Config, replica_configs
from taichi_dem.physics import registry
from taichi_dem.pipeline import RunContext, StageFn, default_run_folder, run_pipeline, run_replicas
from taichi_dem.scenes import SceneFailure
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel

log = logging.getLogger("taichi_dem")


def _need(snapshot: Snapshot | None, stage: str) -> Snapshot:
    if snapshot is None:
        raise ValueError(f"stage {stage!r} needs a particle set: list a generating stage "
                         "('aggregates' or 'particles') before it in run.stages, or give run.input")
    return snapshot


def _save_failure(ctx: RunContext, failure: SceneFailure, records_csv: str) -> NoReturn:
    """Save what a failed DEM scene had (its CSV rows and bridge breaks so far, the state at the
    failure as state_failed.npz) and raise its error, saying where they are."""
    from taichi_dem.files import write_csv
    from taichi_dem.snapshot import save_snapshot

    write_csv(ctx.folder / records_csv, failure.records)
    write_csv(ctx.folder / "broken_bridges.csv", failure.breaks)
    saved = [records_csv, "broken_bridges.csv"]
    if failure.snapshot is not None:
        save_snapshot(failure.snapshot.with_meta(step=failure.step), ctx.folder / "state_failed.npz")
        saved.append("state_failed.npz")
    raise type(failure.error)(f"{failure.error}\n  saved {', '.join(saved)} (step {failure.step}) in "
                              f"{ctx.folder}") from None


def _side_views(ctx: RunContext, stage: str, states: list[tuple[str, Snapshot]]) -> Path:
    """plots/film_side_<stage>.png: the films `states` (title, state) seen from the side, on
    one height scale."""
    from taichi_dem.analysis.plots import film_side_views
    from taichi_dem.analysis.projection import particle_colours, side_view
    from taichi_dem.measure import film_height

    tops = [float(np.max(s.pos[:, 2] + s.radius)) for _, s in states]
    plates = [s.plate_z for _, s in states if np.isfinite(s.plate_z)]
    z_top = 1.05 * max(tops + plates)
    panels = []
    for title, s in states:
        image, extent = side_view(s.pos, s.radius, float(s.box[0]), z_top, particle_colours(s.component, s.aggregate))
        height = film_height(s.pos * 1e9, s.radius * 1e9, ctx.config.analysis.height_quantile)
        panels.append((title, image, tuple(v * 1e9 for v in extent), height, s.plate_z * 1e9))
    return film_side_views(ctx.folder / "plots" / f"film_side_{stage}.png", panels)


def _frames(ctx: RunContext, stage: str, snap: Snapshot, runs: int = 1, movie_top: float | None = None,
            fallback_steps: int = 1000):
    """The frame sink of a DEM stage ([export] frames_every / frames_every_steps into vtk/<stage>/;
    with `movie_top` (m, the height it spans) and export.movie, the side-view movie), or None
    when the stage has nothing to show."""
    from taichi_dem.analysis.frames import SideMovie, StageFrames
    from taichi_dem.analysis.projection import particle_colours
    from taichi_dem.wall_mesh import scene_meshes

    cfg = ctx.config.export
    movie = SideMovie(ctx.folder / "plots" / f"{stage}_frames", cfg.movie_frames, float(snap.box[0]), movie_top,
                      particle_colours(snap.component, snap.aggregate)) if movie_top is not None and cfg.movie else None
    sink = StageFrames(ctx.folder / "vtk" / stage if cfg.vtk else None, cfg.frames_every, cfg.frames_every_steps, runs,
                       movie, fallback_steps, scene_meshes(ctx.config, snap), cfg.series_format)
    return sink if sink.writes_vtk or movie is not None else None


def particles_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """Random polydisperse particle set (config section [particles])."""
    from taichi_dem.generation.random_particles import random_particles

    snap = random_particles(ctx.config.particles, ctx.config.run.seed)
    return snap, {"particles": snap.n, "radius_mean_m": float(snap.radius.mean()),
                  "radius_max_m": float(snap.radius.max()), "box_m": snap.box.tolist()}


def aggregates_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """Fractal aggregates (config section [aggregates]): state, aggregates.csv, plots, statistics."""
    from taichi_dem.analysis.aggregates import morphology
    from taichi_dem.analysis.mixing import predicted_c_het
    from taichi_dem.analysis.plots import histograms_against_targets, rg_against_n
    from taichi_dem.files import write_csv
    from taichi_dem.generation.aggregates import count_distribution, make_aggregates, radius_distribution

    cfg = ctx.config.aggregates
    total = cfg.count if cfg.method == "tunable" else cfg.diffusive.particles - cfg.count
    task = ctx.progress.add_task("aggregates grown" if cfg.method == "tunable" else "merges", total=total)
    snap, growth = make_aggregates(cfg, ctx.config.run.seed,
                                   progress=lambda done: ctx.progress.update(task, completed=done))
    table, summary = morphology(snap, cfg.fractal_dimension, cfg.prefactor)
    write_csv(ctx.folder / "aggregates.csv", {
        "aggregate": np.arange(len(table["n"])), "n": table["n"], "a_m": table["a"], "rg_m": table["rg"],
        "rg_point_mass_m": table["rg_point_mass"], "law_error": table["law_error"], "fraction_a": table["fraction_a"],
        "bonds": table["bonds"], "het_bonds": table["het_bonds"], "restarts": growth["restarts"]})
    plots = ctx.folder / "plots"
    rg_against_n(plots / "aggregates_rg.png", table["n"], table["rg_over_a"], summary["fit"]["fractal_dimension"],
                 summary["fit"]["prefactor"], cfg.fractal_dimension, cfg.prefactor)
    reference = np.random.default_rng([ctx.config.run.seed, 99])
    radius_panel = ("primary-particle radius (nm)", snap.radius * 1e9,
                    radius_distribution(cfg.radius).sample(reference, 100_000))
    size_panel = ("particles per aggregate", table["n"].astype(float),
                  count_distribution(cfg.size, cfg.radius).sample(reference, 100_000))
    # the diffusive method has no target aggregate size: its sizes are an output
    histograms_against_targets(plots / "aggregates_sizes.png",
                               [size_panel, radius_panel] if cfg.method == "tunable" else [radius_panel])
    results = {
        **summary, "method": cfg.method,
        "law_error_max": float(np.abs(table["law_error"]).max()) if cfg.method == "tunable" else None,
        "restarts": {"total": int(growth["restarts"].sum()), "max": int(growth["restarts"].max())},
    }
    if cfg.method == "diffusive":
        results["diffusive"] = {"sweeps": growth["sweeps"], "box_m": growth["box_nm"] * 1e-9,
                                "step_m": growth["step_nm"] * 1e-9}
    if cfg.components == 2:
        results["c_het_predicted"] = 0.0 if cfg.mixing == "blend" else \
            predicted_c_het(table["n"], cfg.cluster_size, cfg.fraction_a)
    if cfg.size.kind == "mobility":
        results["size_from_mobility"] = _mobility_sizes(ctx, table["n"], count_distribution(cfg.size, cfg.radius),
                                                        reference)
    if cfg.mobility.enabled:
        results["mobility"] = _mobility(ctx, snap, table)
    return snap, results


def _mobility_sizes(ctx: RunContext, sizes: np.ndarray, law, reference) -> dict[str, Any]:
    """What a mobility-diameter size input became: the law and the counts, and
    plots/aggregates_mobility_sizes.png (the input diameters against those of the grown
    aggregates by the law, the converted counts against the grown sizes)."""
    from taichi_dem.analysis.plots import histograms_against_targets

    target = law.diameters.sample(reference, 100_000)
    histograms_against_targets(ctx.folder / "plots" / "aggregates_mobility_sizes.png", [
        ("mobility diameter (nm)", law.diameters_of(sizes) * 1e9, target * 1e9),
        ("particles per aggregate (converted)", sizes.astype(float), law.counts(target))])
    return {"fractal_dimension": law.fractal_dimension, "prefactor": law.prefactor,
            "primary_radius_m": law.primary_radius,
            "law": "N = k_fm (d_m / 2a)^D_fm; defaults: R_m = 0.99 a N^0.43, Cai & Sorensen (1994)",
            "input_diameter_median_m": float(np.median(target)),
            "counts": {"mean": float(sizes.mean()), "median": float(np.median(sizes)), "min": int(sizes.min()),
                       "max": int(sizes.max())}}


def _mobility(ctx: RunContext, snap: Snapshot, table: dict) -> dict[str, Any]:
    """Per aggregate its mobility (`analysis.mobility.aggregate_mobility`) into
    aggregates_mobility.csv, and the mobility fractal law fitted over them."""
    from taichi_dem.analysis.mobility import Gas, aggregate_mobility, mobility_fractal_fit
    from taichi_dem.files import write_csv

    cfg = ctx.config.aggregates.mobility
    gas = Gas(temperature=cfg.temperature, pressure=cfg.pressure)
    task = ctx.progress.add_task("aggregate mobilities", total=len(table["n"]))
    rows = []
    for k, a in enumerate(np.unique(snap.aggregate[snap.aggregate >= 0])):
        keep = snap.aggregate == a
        rows.append(aggregate_mobility(snap.pos[keep], snap.radius[keep], gas, cfg.orientations,
                                       walkers=cfg.walkers, seed=ctx.config.run.seed * 100_003 + int(a)))
        ctx.progress.update(task, completed=k + 1)
    columns = {name: np.array([getattr(r, name) for r in rows]) for name in rows[0].__dataclass_fields__}
    write_csv(ctx.folder / "aggregates_mobility.csv", {"aggregate": np.arange(len(rows)), "n": table["n"],
                                                        "a_m": table["a"], **columns})
    fit = mobility_fractal_fit(table["n"], columns["r_m"], table["a"])
    return {"gas": {"temperature_K": gas.temperature, "pressure_Pa": gas.pressure, "mean_free_path_m":
                    gas.mean_free_path, "viscosity_Pa_s": gas.viscosity}, **fit,
            "orientations": cfg.orientations, "walkers": cfg.walkers}


def film_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """Deposition of the previous stage's aggregates (config section [film]): ballistic, or by
    Langevin transport ([film.langevin]; film_transport.csv per aggregate)."""
    from taichi_dem.analysis.contacts import contact_pairs
    from taichi_dem.generation.deposition import ballistic, film_of_aggregates, monte_carlo_porosity

    snap = _need(snapshot, "film")
    if (snap.aggregate < 0).any():
        raise ValueError("stage 'film' deposits aggregates: list 'aggregates' before it in run.stages, or give a "
                         "run.input whose every particle has an aggregate (molecule ID > 0)")
    cfg, agg_cfg = ctx.config.film, ctx.config.aggregates
    wx, wy = (w * 1e9 for w in cfg.width)
    transport_report: dict[str, Any] = {"kind": cfg.transport}
    transport = ballistic if cfg.transport == "ballistic" else _langevin(ctx, snap, transport_report)
    task = ctx.progress.add_task("aggregates deposited", total=int(np.unique(snap.aggregate).size))
    film, height, used, offered = film_of_aggregates(
        snap, (wx, wy), agg_cfg.placement_factor, ctx.config.run.seed, cfg.height_quantile,
        None if cfg.max_height is None else cfg.max_height * 1e9, lambda k: ctx.progress.update(task, completed=k),
        transport=transport)
    porosity, porosity_error = monte_carlo_porosity(film.pos * 1e9, film.radius * 1e9, (wx, wy), height,
                                                    cfg.porosity_samples, ctx.config.run.seed)
    contacts = contact_pairs(film, agg_cfg.contact_factor)
    _side_views(ctx, "film", [("as deposited", film)])
    between = film.aggregate[contacts[:, 0]] != film.aggregate[contacts[:, 1]]
    return film, {
        "particles": film.n, "aggregates": used, "aggregates_left_out": offered - used,
        "box_m": film.box.tolist(),
        "film_height_m": height * 1e-9,
        "film_height_definition": f"{cfg.height_quantile:g} quantile of the particle tops z + R",
        "porosity": porosity, "porosity_error": porosity_error, "porosity_samples": cfg.porosity_samples,
        "coordination": {"bonded": 2.0 * film.n_bonds / film.n, "non_bonded": 2.0 * float(between.sum()) / film.n},
        "transport": transport_report,
    }


def langevin_transport(config: Config, snap: Snapshot):
    """(Transport, its description) of `snap`'s aggregates (in `aggregate_pieces` order) for Langevin
    deposition by [film.langevin]: each one's friction from its mobility radius (the law, or its own
    computed mobility), its mass and moment of inertia from the contact densities, the drift.
    `generation/` takes the arrays; the mobility physics lives in `analysis/mobility.py`."""
    from taichi_dem.analysis.mobility import Gas, aggregate_mobility, diffusion_coefficient, sphere_friction, \
        thermophoretic_velocity
    from taichi_dem.generation.deposition import aggregate_pieces
    from taichi_dem.generation.langevin import Transport
    from taichi_dem.generation.sizes import mobility_radius_of

    cfg = config.film.langevin
    gas = Gas(temperature=cfg.temperature, pressure=cfg.pressure)
    order, pieces = aggregate_pieces(snap)
    density = np.array([v["density"] for v in registry.component_values(config.contact)])
    counts = np.array([len(r) for _, r in pieces])
    particle_mass = np.split(density[snap.component[order]] * 4.0 / 3.0 * np.pi * (snap.radius[order]) ** 3,
                             np.cumsum(counts)[:-1])
    mass = np.array([m.sum() for m in particle_mass])
    inertia = np.array([(m * (2.0 / 3.0 * (p * 1e-9) ** 2).sum(axis=1) + 0.4 * m * (r * 1e-9) ** 2).sum()
                        for m, (p, r) in zip(particle_mass, pieces)])
    if cfg.mobility == "law":
        r_m = mobility_radius_of(counts, np.array([r.mean() for _, r in pieces]) * 1e-9, cfg.fractal_dimension,
                                 cfg.prefactor)
        friction = sphere_friction(r_m, gas)
    else:
        mob = [aggregate_mobility(p * 1e-9, r * 1e-9, gas, config.aggregates.mobility.orientations,
                                  walkers=config.aggregates.mobility.walkers, seed=config.run.seed + k)
               for k, (p, r) in enumerate(pieces)]
        r_m, friction = np.array([m.r_m for m in mob]), np.array([m.friction for m in mob])
    key, value = cfg.drift
    diffusion = diffusion_coefficient(friction, gas)
    speed = {"velocity": lambda: value, "temperature_gradient": lambda: thermophoretic_velocity(gas, value),
             "peclet": lambda: value / float(np.median(r_m / diffusion))}[key]()  # the median Pe = value
    tr = Transport(friction=friction, mass=mass, inertia=inertia, radius=r_m, drift=np.full(len(pieces), speed),
                   temperature=gas.temperature)
    return tr, {"drift": {key: value}, "drift_velocity_m_s": speed, "mobility": cfg.mobility,
                "gas": {"temperature_K": gas.temperature, "pressure_Pa": gas.pressure,
                        "mean_free_path_m": gas.mean_free_path},
                "peclet": {"median": float(np.median(tr.peclet)), "min": float(tr.peclet.min()),
                           "max": float(tr.peclet.max()), "definition": "v r_m / D"},
                "step_radii": cfg.step}


def _langevin(ctx: RunContext, snap: Snapshot, report: dict[str, Any]):
    """The film stage's Langevin transport (`generation.langevin.deposit_langevin`) with
    `langevin_transport`; fills `report` and writes film_transport.csv once the film is deposited."""
    from taichi_dem.analysis.mobility import Gas, cunningham
    from taichi_dem.files import write_csv
    from taichi_dem.generation.langevin import deposit_langevin

    cfg = ctx.config.film.langevin
    tr, description = langevin_transport(ctx.config, snap)
    report.update(description)
    mean_free_path = Gas(temperature=cfg.temperature, pressure=cfg.pressure).mean_free_path
    counts = np.unique(snap.aggregate, return_counts=True)[1]

    def transport(pieces_, wx, wy, placement, seed, progress=None, max_height=None):
        pos, radius, arrivals = deposit_langevin(
            pieces_, tr, wx, wy, placement, seed, batch=cfg.batch, step=cfg.step,
            gap_nm=None if cfg.gap is None else cfg.gap * 1e9, steps_per_launch=cfg.steps_per_launch,
            max_steps=cfg.max_steps, progress=progress, max_height=max_height)
        rank = np.full(len(pieces_), -1)
        rank[arrivals.order] = np.arange(len(arrivals.order))
        write_csv(ctx.folder / "film_transport.csv", {
            "aggregate": np.unique(snap.aggregate), "particles": counts, "mobility_radius_m": tr.radius,
            "friction_kg_s": tr.friction, "diffusion_m2_s": tr.diffusion, "relaxation_time_s": tr.relaxation_time,
            "knudsen": mean_free_path / tr.radius, "cunningham": cunningham(mean_free_path / tr.radius),
            "peclet": tr.peclet, "arrival": rank, "steps": arrivals.steps, "flight_time_s": arrivals.time,
            "relaunches": arrivals.relaunches})
        relaunched = int(arrivals.relaunches.sum())
        if relaunched > 0.1 * len(arrivals.order):
            log.warning("film: %d of %d aggregates landed on one still in flight and were launched again (a "
                        "dense aerosol): lower film.langevin.batch (%d)", relaunched, len(arrivals.order),
                        arrivals.batch)
        report.update({"batch": arrivals.batch, "steps": int(arrivals.steps.sum()), "relaunches": relaunched,
                       "long_steps_taken_again": arrivals.fallbacks,
                       "flight_time_s": {"median": float(np.median(arrivals.time[arrivals.order]))}})
        return pos, radius, arrivals.order

    return transport


def neighbors_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """Neighbour list of the current state (config section [neighbors]); reports its size."""
    from taichi_dem.neighbors import NeighborList
    from taichi_dem.state import ParticleState

    snap = _need(snapshot, "neighbors")
    cfg = ctx.config.neighbors
    state = ParticleState.from_snapshot(snap)
    nlist = NeighborList.for_state(state, to_kernel(cfg.reach, Dim.LENGTH), to_kernel(cfg.skin, Dim.LENGTH),
                                   cfg.pairs_per_particle)
    t0 = time.perf_counter()
    n_pairs = nlist.build(state)
    wall = time.perf_counter() - t0
    rows = np.bincount(nlist.pairs_numpy().reshape(-1), minlength=snap.n) if n_pairs else np.zeros(snap.n)
    return snap, {"pairs": n_pairs, "neighbors_per_particle_mean": float(rows.mean()),
                  "neighbors_per_particle_max": int(rows.max()), "cells": nlist.ncell.tolist(),
                  "reallocations": nlist.reallocations, "build_s": round(wall, 4)}


def _unrest(results: dict) -> str:
    """What keeps a relaxed state from rest: its kinetic energy and largest net force against
    their limits."""
    balance = results["force_balance"]
    return (f"kinetic energy {results['kinetic_energy_J']:.3g} J (threshold {results['kinetic_energy_threshold_J']:.3g} J), "
            f"largest net force {balance['max_net_force_N']:.3g} N = {balance['force_ratio']:.3g} x the typical contact "
            f"force (tolerance {results['force_tolerance']:g})")


def relax_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """DEM relaxation of the current state (config sections [relax], [dem], [contact]); writes
    relax.csv (kinetic energy, largest overlap, substrate force against time) and
    broken_bridges.csv."""
    from taichi_dem.scenes.relax import relax_replicas

    snap = _need(snapshot, "relax")
    task = ctx.progress.add_task("relax", total=1.0)
    frames = _frames(ctx, "relax", snap, fallback_steps=ctx.config.relax.record_every)
    try:
        done = relax_replicas([snap], ctx.config, checkpoints=ctx.checkpoints("relax"), frames=[frames],
                              progress=lambda f, text: ctx.progress.update(task, completed=f, description=text))[0]
    except SceneFailure as failure:
        _save_failure(ctx, failure, "relax.csv")
    return _relax_outputs(ctx, snap, done, frames)


def relax_replicas_stage(ensemble: RunContext, contexts: list[RunContext], snapshots: list[Snapshot | None]
                         ) -> list[tuple[Snapshot, dict[str, Any]]]:
    """The relax stage of run.replicas films at once (`scenes.relax.relax_replicas`), as
    `compaction_replicas_stage` is the compaction's: each film relaxed as alone (its replica's
    perturbation seed), its files in its replica folder, the checkpoint the ensemble's."""
    from taichi_dem.scenes.relax import relax_replicas

    snaps = [_need(s, "relax") for s in snapshots]
    task = ensemble.progress.add_task(f"relax ({len(snaps)} films)", total=1.0)
    frames = [_frames(ctx, "relax", s, fallback_steps=ctx.config.relax.record_every) for ctx, s in zip(contexts, snaps)]
    try:
        films = relax_replicas(snaps, ensemble.config, checkpoints=ensemble.checkpoints("relax"), frames=frames,
                               perturbation_seeds=[ctx.config.dem.perturbation_seed for ctx in contexts],
                               progress=lambda f, text: ensemble.progress.update(task, completed=f, description=text))
    except SceneFailure as failure:
        _save_failure(contexts[failure.replica or 0], failure, "relax.csv")
    return [_relax_outputs(ctx, s, done, f) for ctx, s, done, f in zip(contexts, snaps, films, frames)]


def _relax_outputs(ctx: RunContext, snap: Snapshot, done, frames) -> tuple[Snapshot, dict[str, Any]]:
    """A relaxed film's files in its run folder (`relax_stage`) and the stage's results."""
    from taichi_dem.files import write_csv

    write_csv(ctx.folder / "relax.csv", done.records)
    write_csv(ctx.folder / "broken_bridges.csv", done.breaks)
    _side_views(ctx, "relax", [("before relax", snap), ("relaxed", done.snapshot)])
    results = done.results
    if frames is not None:
        results["frames"] = frames.describe(ctx.folder)
    if not results["relaxed"]:
        log.warning("relax: not at rest after relax.max_time: %s; raise relax.max_time or "
                    "relax.background_damping", _unrest(results))
    return done.snapshot, results


def _compaction_task(ctx: RunContext, films: int = 1):
    cfg = ctx.config.compaction
    what = "driven plate" if cfg.control == "displacement" else f"{len(cfg.pressures)} pressure(s)"
    return ctx.progress.add_task(f"compaction ({what}{f', {films} films' if films > 1 else ''})", total=1.0)


def _compaction_frames(ctx: RunContext, snap: Snapshot):
    """The frame sink of a compaction (`_frames`), its movie spanning the plate's start."""
    cfg = ctx.config.compaction
    top = float(np.max(snap.pos[:, 2] + snap.radius))
    plate_start = top + cfg.start_gap if cfg.plate_start is None else cfg.plate_start
    n_runs = len(cfg.pressures) if cfg.control == "force" else 1
    return _frames(ctx, "compaction", snap, n_runs, 1.05 * max(top, plate_start), cfg.record_every)


def compaction_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """Compaction protocol (config section [compaction]) for each target pressure; writes
    compaction.csv (plate, stresses, film height, energies, bridges, contacts against time),
    broken_bridges.csv (every break), the plots, and with several pressures each relaxed film as
    compaction/state_<k>.npz. The next stage gets the film of the last pressure."""
    from taichi_dem.scenes.compaction import compact

    snap = _need(snapshot, "compaction")
    task = _compaction_task(ctx)
    frames = _compaction_frames(ctx, snap)
    try:
        runs = compact(snap, ctx.config, progress=lambda f, text: ctx.progress.update(task, completed=f,
                                                                                       description=text),
                       checkpoints=ctx.checkpoints("compaction"), frames=frames)
    except SceneFailure as failure:
        _save_failure(ctx, failure, "compaction.csv")
    return _compaction_outputs(ctx, snap, runs, frames)


def compaction_replicas_stage(ensemble: RunContext, contexts: list[RunContext], snapshots: list[Snapshot | None]
                              ) -> list[tuple[Snapshot, dict[str, Any]]]:
    """The compaction stage of run.replicas films at once (`scenes.compaction.compact_replicas`,
    docs/dem.md "Replicas"): film r (with its replica's config: run.seed + r, dem.perturbation_seed
    + r) is compacted as alone, with the ensemble's time step and model, and its files go into
    its replica folder `contexts[r].folder`, as `compaction_stage` writes them; the checkpoint is
    the ensemble's. A failed film's records and state go into its own folder."""
    from taichi_dem.scenes.compaction import compact_replicas

    snaps = [_need(s, "compaction") for s in snapshots]
    task = _compaction_task(ensemble, len(snaps))
    frames = [_compaction_frames(ctx, s) for ctx, s in zip(contexts, snaps)]
    try:
        films = compact_replicas(snaps, ensemble.config, progress=lambda f, text: ensemble.progress.update(
                                     task, completed=f, description=text),
                                 checkpoints=ensemble.checkpoints("compaction"), frames=frames,
                                 perturbation_seeds=[ctx.config.dem.perturbation_seed for ctx in contexts])
    except SceneFailure as failure:
        _save_failure(contexts[failure.replica or 0], failure, "compaction.csv")
    return [_compaction_outputs(ctx, s, runs, f) for ctx, s, runs, f in zip(contexts, snaps, films, frames)]


def _compaction_outputs(ctx: RunContext, snap: Snapshot, runs: list, frames) -> tuple[Snapshot, dict[str, Any]]:
    """A compacted film's files in its run folder (`compaction_stage`) and the stage's results."""
    from taichi_dem.analysis.plots import broken_bridges_against_pressure, stress_against_displacement
    from taichi_dem.files import write_csv
    from taichi_dem.scenes.compaction import series_columns
    from taichi_dem.snapshot import save_snapshot

    cfg = ctx.config.compaction
    records, breaks = series_columns([r.records for r in runs]), series_columns([r.breaks for r in runs])
    write_csv(ctx.folder / "compaction.csv", records)
    write_csv(ctx.folder / "broken_bridges.csv", breaks)
    if len(runs) > 1:
        for k, r in enumerate(runs):
            save_snapshot(r.snapshot, ctx.folder / "compaction" / f"state_{k}.npz")
    driven = cfg.control == "displacement"

    def label(r) -> str:
        return "driven plate" if driven else f"{r.results['pressure_target_Pa'] / 1e6:g} MPa"
    curves = [(label(r), r.records["phase"],
               r.records["plate_z_m"][0] - r.records["plate_z_m"], r.records["plate_stress_Pa"]) for r in runs]
    stress_against_displacement(ctx.folder / "plots" / "compaction_stress.png", curves)
    if not driven:
        broken_bridges_against_pressure(ctx.folder / "plots" / "compaction_broken_bridges.png",
                                        np.array([r.results["pressure_target_Pa"] for r in runs]),
                                        np.array([r.results["broken_bridges"] for r in runs]),
                                        runs[0].results["bridges"], cfg.series)
    _side_views(ctx, "compaction", [("before compaction", snap)] + [(f"after {label(r)}", r.snapshot) for r in runs])
    extra = {}
    if frames is not None:
        extra["frames"] = frames.describe(ctx.folder)
        if frames.movie is not None:
            movie = frames.movie.finish(ctx.folder / "plots" / "compaction.gif")
            extra["movie"] = movie.relative_to(ctx.folder).as_posix() if movie is not None else None
    for r in runs:
        if not r.results["relaxed"]:
            log.warning("compaction (%s): not at rest after compaction.relax.max_time: %s; raise it or "
                        "compaction.relax.background_damping", label(r), _unrest(r.results))
    return runs[-1].snapshot, {"series": cfg.series, "runs": [r.results for r in runs], **extra}


def analysis_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """Porosity and coordination of the current state (config section [analysis])."""
    from taichi_dem.analysis import analyze, settings

    snap = _need(snapshot, "analysis")
    cfg = ctx.config
    task = ctx.progress.add_task("pore sizes (fraction of the grid)", total=1.0, visible=cfg.analysis.pore_sizes)
    return snap, analyze(snap, ctx.folder, settings(cfg.analysis, cfg.contact.contact_shell),
                         lambda f: ctx.progress.update(task, completed=f))


def projections_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """What a microscope sees (config section [projection]; docs/mixing.md, "2D"): each aggregate
    along random directions into projections.csv (target "aggregates"), or the whole state
    (target "state"); pictures in projections/."""
    from taichi_dem.analysis.mixing import project_aggregates, project_state
    from taichi_dem.files import write_csv

    snap = _need(snapshot, "projections")
    cfg = ctx.config.projection
    common = {"pixel": cfg.pixel, "psi": cfg.psi, "contact_factor": cfg.contact_factor,
              "attenuation_length": cfg.attenuation_length}
    folder = ctx.folder / "projections"
    if cfg.target == "state":
        return snap, project_state(snap, folder, direction=cfg.direction, **common)
    if (snap.aggregate < 0).all():
        raise ValueError("stage 'projections' with projection.target = 'aggregates' projects each aggregate: the "
                         "state has none (list 'aggregates' before it, or set projection.target = 'state')")
    columns, summary = project_aggregates(snap, folder, orientations=cfg.orientations, images=cfg.images,
                                          seed=ctx.config.run.seed, **common)
    n_pc = ctx.config.aggregates.cluster_size if ctx.config.aggregates.components == 2 else 0
    rows = len(columns["aggregate"])
    write_csv(ctx.folder / "projections.csv", {**columns, "n_pc": np.full(rows, n_pc),
                                               "fraction_a": np.full(rows, ctx.config.aggregates.fraction_a)})
    return snap, {**summary, "n_pc": n_pc}


def export_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """VTK files for ParaView (and a LAMMPS data file when export.lammps)."""
    from taichi_dem.analysis.vtk_io import export_vtk
    from taichi_dem.lammps_data import write_data
    from taichi_dem.wall_mesh import scene_meshes

    snap = _need(snapshot, "export")
    files = []
    if ctx.config.export.vtk:
        files = [p.relative_to(ctx.folder).as_posix()
                 for p in export_vtk(snap, ctx.folder / "vtk", meshes=scene_meshes(ctx.config, snap))]
    if ctx.config.export.lammps:
        style = "bpm/sphere" if snap.n_bonds else "sphere"
        density = np.array([v["density"] for v in registry.component_values(ctx.config.contact)])[snap.component]
        files.append(write_data(snap, ctx.folder / "state.data", atom_style=style, density=density)
                     .relative_to(ctx.folder).as_posix())
    return snap, {"files": files}


STAGES: dict[str, StageFn] = {
    "particles": particles_stage,
    "aggregates": aggregates_stage,
    "film": film_stage,
    "neighbors": neighbors_stage,
    "relax": relax_stage,
    "compaction": compaction_stage,
    "analysis": analysis_stage,
    "projections": projections_stage,
    "export": export_stage,
}
JOINT_STAGES = {"relax": relax_replicas_stage, "compaction": compaction_replicas_stage}  # of all replicas at once


def run(cfg: Config, out: str | Path | None = None, *, overwrite: bool = False, resume: bool = False,
        source: str = "<config>", argv: list[str] | None = None) -> Path:
    """Run the stages of `cfg` into a run folder and return it (`taichi-dem run`; README, "Python").

    The config is checked first (`preflight.check`, naming `source` in errors); Taichi starts on
    cfg.backend (or goes on with the backend already active, when it is the same), then each stage
    runs with its checkpoints, progress and manifest. out: the run folder (default
    outputs/<run.name>-<config hash>); overwrite / resume: what to do with a folder that exists.
    Raises ConfigError, preflight.PreflightError, RunFolderError or a stage's error."""
    from taichi_dem.backend import init_backend
    from taichi_dem.inputs import describe_input, load_input

    preflight.check(cfg, source)
    b = cfg.backend

    def start() -> dict:
        described = init_backend(b.arch, b.precision, b.threads, b.offline_cache, b.cache_dir).describe()
        preflight.check_time_step(cfg, source)
        return described

    folder = Path(out) if out is not None else default_run_folder(cfg)
    initial = (lambda: load_input(cfg)) if cfg.run.input is not None else None
    if cfg.run.replicas > 1:
        return run_replicas(cfg, replica_configs(cfg), folder, STAGES, JOINT_STAGES, start,
                            overwrite=overwrite, resume=resume, argv=argv, initial=initial,
                            input_info=describe_input(cfg))
    run_pipeline(cfg, folder, STAGES, start, overwrite=overwrite, resume=resume, argv=argv, initial=initial,
                 input_info=describe_input(cfg))
    return folder

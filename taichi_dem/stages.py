"""The stages a config can list in `run.stages`, by name. Each takes the run context and the
previous stage's snapshot and returns the new snapshot and its results (JSON-able)."""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from taichi_dem.pipeline import RunContext, StageFn
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel


def _need(snapshot: Snapshot | None, stage: str) -> Snapshot:
    if snapshot is None:
        raise ValueError(f"stage {stage!r} needs a particle set: list a generating stage "
                         "(e.g. 'particles') before it in run.stages")
    return snapshot


def particles_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """Random polydisperse particle set (config section [particles])."""
    from taichi_dem.generation.random_particles import random_particles

    snap = random_particles(ctx.config.particles, ctx.config.run.seed)
    return snap, {"particles": snap.n, "radius_mean_m": float(snap.radius.mean()),
                  "radius_max_m": float(snap.radius.max()), "box_m": snap.box.tolist()}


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


def export_stage(ctx: RunContext, snapshot: Snapshot | None) -> tuple[Snapshot, dict[str, Any]]:
    """VTK files for ParaView (and a LAMMPS data file when export.lammps)."""
    from analysis.vtk_io import export_vtk
    from taichi_dem.lammps_data import write_data

    snap = _need(snapshot, "export")
    files = [p.relative_to(ctx.folder).as_posix() for p in export_vtk(snap, ctx.folder / "vtk")]
    if ctx.config.export.lammps:
        style = "bpm/sphere" if snap.n_bonds else "sphere"
        files.append(write_data(snap, ctx.folder / "state.data", atom_style=style).relative_to(ctx.folder).as_posix())
    return snap, {"files": files}


STAGES: dict[str, StageFn] = {
    "particles": particles_stage,
    "neighbors": neighbors_stage,
    "export": export_stage,
}

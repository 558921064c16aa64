"""The `relax` scene: integrate any state with background damping until it is at rest: the mean
kinetic energy per particle below a threshold and the forces balanced (`at_rest`; config sections
[relax], [dem], [contact]).

The plate stays where the state has it (none when plate_z is NaN). The model mode is dem.mode
(sinter bridges by default).
"""
import math
import time
from typing import Callable

import numpy as np

from taichi_dem import interrupts
from taichi_dem.checkpoint import Checkpoints, prefixed, safe_point, unprefixed
from taichi_dem.config import Config, RelaxSection
from taichi_dem.dem import InstabilityError, simulation_for, viscous_drag
from taichi_dem.physics.walls import Plate
from taichi_dem.scenes import SceneFailure, failed_snapshot
from taichi_dem.scenes.frames import Frame, FrameSink, advance
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel, to_si


def at_rest(energy: float, threshold: float, balance: dict, cfg: RelaxSection) -> bool:
    """Relaxed: the kinetic energy below its threshold (kernel units), and the largest net force
    on a particle below relax.force_tolerance of the typical contact force
    (`Simulation.force_balance`; its wall imbalance is reported, not required)."""
    return bool(energy < threshold and balance["force_ratio"] < cfg.force_tolerance)


def relax(snap: Snapshot, config: Config, progress: Callable[[float, str], None] | None = None,
          checkpoints: Checkpoints | None = None, frames: FrameSink | None = None
          ) -> tuple[Snapshot, dict, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Relax `snap` (from the stage's checkpoint when `checkpoints` holds one, writing
    checkpoints as it goes; `frames` gets the state at its intervals, at the start and at the
    end, `scenes.frames`); returns the relaxed snapshot, a results dict, the records (columns
    of relax.csv, SI) taken every relax.record_every steps and the bridge breaks (columns of
    broken_bridges.csv)."""
    cfg = config.relax
    t0 = time.perf_counter()
    plate = Plate(to_kernel(snap.plate_z, Dim.LENGTH)) if math.isfinite(snap.plate_z) else None
    sim, step = simulation_for(snap, config, plate=plate,
                               background_damping=to_kernel(cfg.background_damping, Dim.ANGULAR_VELOCITY))
    sim.viscous = viscous_drag(config, "relax")
    setup_s = time.perf_counter() - t0
    threshold = to_kernel(cfg.kinetic_energy, Dim.ENERGY) * snap.n
    max_time = to_kernel(cfg.max_time, Dim.TIME)
    records: dict[str, list] = {"step": [], "time_s": [], "kinetic_energy_J": [], "max_overlap_m": [],
                                "substrate_force_N": [], "force_ratio": [], "wall_imbalance": []}
    saved = checkpoints.load() if checkpoints is not None else None
    if saved is not None:
        sim.restore_state(unprefixed("sim", saved[0]))
        records = {k: v.tolist() for k, v in unprefixed("records", saved[0]).items()}
    every = frames.every(to_si(sim.dt, Dim.TIME)) if frames is not None else 0

    def frame() -> None:
        if frames is not None:
            frames(Frame(sim, "relax", "relax"))
    if saved is None:
        frame()

    def payload() -> tuple[dict[str, np.ndarray], dict]:
        return {**prefixed("sim", sim.save_state()), **prefixed("records", records)}, \
            {"scene": "relax", "step": sim.steps}
    with interrupts.deferred():
        while True:
            try:
                overlap = advance(sim, cfg.record_every, (every,), frame)
            except InstabilityError as exc:
                raise SceneFailure(exc, failed_snapshot(sim, {**snap.meta, "scene": "relax"}), sim.steps,
                                   {k: np.asarray(v) for k, v in records.items()}, sim.breaks()) from None
            energy, balance = sim.kinetic_energy(), sim.force_balance()
            records["step"].append(sim.steps)
            records["time_s"].append(to_si(sim.time, Dim.TIME))
            records["kinetic_energy_J"].append(to_si(energy, Dim.ENERGY))
            records["max_overlap_m"].append(to_si(overlap, Dim.LENGTH))
            records["substrate_force_N"].append(balance["substrate_force_N"])
            records["force_ratio"].append(balance["force_ratio"])
            records["wall_imbalance"].append(balance["wall_imbalance"])
            if progress is not None:
                progress(min(sim.time / max_time, 1.0), f"relax: kinetic energy {energy / threshold:.3g} x its "
                         f"threshold, net force {balance['force_ratio']:.3g} x typical (tolerance {cfg.force_tolerance:g})")
            relaxed = at_rest(energy, threshold, balance, cfg)
            if relaxed or sim.time >= max_time:
                break
            safe_point(checkpoints, payload)
    if frames is not None and sim.steps % every:
        frame()  # the end, when it is not a multiple of the interval
    wall_s = time.perf_counter() - t0
    out = sim.snapshot(meta={**snap.meta, "scene": "relax"})
    results = {
        "relaxed": bool(relaxed), "steps": sim.steps, "time_s": to_si(sim.time, Dim.TIME),
        "kinetic_energy_J": to_si(energy, Dim.ENERGY),
        "kinetic_energy_threshold_J": to_si(threshold, Dim.ENERGY), "force_balance": balance,
        "force_tolerance": cfg.force_tolerance,
        "time_step": step.describe(), "terms": sim.model.enabled(), "model": sim.describe_model(),
        "neighbor_rebuilds": sim.rebuilds, "steps_per_launch": sim.steps_per_launch,
        "capillary_table": sim.model.table.describe(),
        "mode": config.dem.mode, "broken_bridges": sim.broken_bridges(), "setup_s": round(setup_s, 3), "wall_s": round(wall_s, 3),
        "particle_steps_per_s": snap.n * sim.steps / max(wall_s - setup_s, 1e-9),
    }
    return out, results, {k: np.asarray(v) for k, v in records.items()}, sim.breaks()

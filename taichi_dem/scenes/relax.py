"""The `relax` scene: integrate any state with background damping until the mean kinetic energy
per particle falls below a threshold (config sections [relax], [dem], [contact]).

The plate stays where the state has it (none when plate_z is NaN). Bonds are carried through
unchanged: this scene models every contact as non-bonded (the `single` mode).
"""
import math
import time
from typing import Callable

import numpy as np

from taichi_dem.config import Config
from taichi_dem.dem import Simulation, dem_state, time_step_for
from taichi_dem.model import ContactModel
from taichi_dem.physics.walls import Plate
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel, to_si


def relax(snap: Snapshot, config: Config, progress: Callable[[float], None] | None = None
          ) -> tuple[Snapshot, dict, dict[str, np.ndarray]]:
    """Relax `snap`; returns the relaxed snapshot, a results dict and the records (columns of
    relax.csv, SI) taken every relax.record_every steps."""
    cfg, dem = config.relax, config.dem
    t0 = time.perf_counter()
    radii_nm = snap.radius * 1e9
    model = ContactModel.from_config(config.contact, radii_nm, walls=True)
    step = time_step_for(model, radii_nm, dem)
    state = dem_state(snap, model)
    plate = Plate(state.plate_z) if math.isfinite(state.plate_z) else None
    sim = Simulation(state, model, step.dt, skin=to_kernel(config.neighbors.skin, Dim.LENGTH),
                     substrate=dem.substrate, plate=plate,
                     background_damping=to_kernel(cfg.background_damping, Dim.ANGULAR_VELOCITY),
                     pairs_per_particle=config.neighbors.pairs_per_particle,
                     max_overlap=None if dem.max_overlap is None else to_kernel(dem.max_overlap, Dim.LENGTH))
    setup_s = time.perf_counter() - t0
    threshold = to_kernel(cfg.kinetic_energy, Dim.ENERGY) * snap.n
    max_time = to_kernel(cfg.max_time, Dim.TIME)
    records: dict[str, list] = {"step": [], "time_s": [], "kinetic_energy_J": [], "max_overlap_m": [],
                                "substrate_force_N": []}
    energy = sim.kinetic_energy()
    while True:
        sim.run(cfg.record_every)
        energy = sim.kinetic_energy()
        records["step"].append(sim.steps)
        records["time_s"].append(to_si(sim.time, Dim.TIME))
        records["kinetic_energy_J"].append(to_si(energy, Dim.ENERGY))
        records["max_overlap_m"].append(to_si(sim.max_overlap_seen(), Dim.LENGTH))
        records["substrate_force_N"].append(to_si(sim.wall_forces()[0], Dim.FORCE))
        if progress is not None:
            progress(min(sim.time / max_time, 1.0))
        if energy < threshold or sim.time >= max_time:
            break
    wall_s = time.perf_counter() - t0
    relaxed = energy < threshold
    out = sim.snapshot(bonds_from=snap, meta={**snap.meta, "scene": "relax"})
    results = {
        "relaxed": bool(relaxed), "steps": sim.steps, "time_s": to_si(sim.time, Dim.TIME),
        "kinetic_energy_J": to_si(energy, Dim.ENERGY),
        "kinetic_energy_threshold_J": to_si(threshold, Dim.ENERGY),
        "time_step": step.describe(), "terms": model.enabled(), "neighbor_rebuilds": sim.rebuilds,
        "bonds_modelled": False, "setup_s": round(setup_s, 3), "wall_s": round(wall_s, 3),
        "particle_steps_per_s": snap.n * sim.steps / max(wall_s - setup_s, 1e-9),
    }
    return out, results, {k: np.asarray(v) for k, v in records.items()}

"""The `compaction` scene (docs/dem.md, protocol; config sections [compaction], [dem],
[contact], [sinter_bridge]): press a film with a plate to a target pressure, hold, unload and
relax it.

Per target pressure: the plate starts compaction.start_gap above the highest particle top and is
driven by the target force (the target stress times the box area) against the film's force,
with a mass set by compaction.servo_time and its speed capped at plate_speed: it approaches at
plate_speed until the film stops it ("load") and holds the stress for hold_time ("hold"); its
mass averages the contact spikes of a small film out. The plate is lifted
at plate_speed until no particle is within reach of it, then by start_gap more ("unload"); the
film relaxes with background damping until the mean kinetic energy per particle is below
compaction.relax.kinetic_energy ("relax"). A series of pressures starts each from the
as-deposited film or from the previous relaxed one. Kernel units inside, SI in the results.
"""
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from analysis.porosity import film_height
from taichi_dem.config import Config
from taichi_dem.dem import Simulation, simulation_for
from taichi_dem.physics.walls import Plate
from taichi_dem.scenes.relax import at_rest
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel, to_si

RECORD_COLUMNS = ("run", "pressure_target_Pa", "phase", "step", "time_s", "plate_z_m", "plate_stress_Pa",
                  "substrate_stress_Pa", "film_height_m", "kinetic_energy_J", "bridge_energy_J", "intact_bridges",
                  "broken_bridges", "contacts")
CONTACT_FACTOR = 1.01  # the contact rule of the analysis (docs/analysis.md)


class CompactionError(RuntimeError):
    """The protocol could not complete; the message says which setting to change."""


@dataclass
class CompactionResult:
    """One target pressure: the film after relaxation, a results dict, the records (columns of
    compaction.csv) and the bridge breaks (columns of broken_bridges.csv)."""

    snapshot: Snapshot
    results: dict
    records: dict[str, np.ndarray]
    breaks: dict[str, np.ndarray]


def compact(snap: Snapshot, config: Config, progress: Callable[[float], None] | None = None
            ) -> list[CompactionResult]:
    """Run the protocol for every pressure of compaction.pressures (a series)."""
    cfg = config.compaction
    out: list[CompactionResult] = []
    start = snap
    for k, pressure in enumerate(cfg.pressures):
        def part(fraction: float, k: int = k) -> None:
            if progress is not None:
                progress((k + fraction) / len(cfg.pressures))
        out.append(_Protocol(start, config, k, pressure, part).run())
        if cfg.series == "sequential":
            start = out[-1].snapshot
    return out


@dataclass
class _Protocol:
    """The four phases for one pressure (Pa) on one simulation."""

    snap: Snapshot
    config: Config
    index: int
    pressure: float
    progress: Callable[[float], None]
    records: dict[str, list] = field(default_factory=lambda: {c: [] for c in RECORD_COLUMNS})

    def run(self) -> CompactionResult:
        t0 = time.perf_counter()
        cfg = self.config.compaction
        snap = self.snap
        self.area = float(np.prod(to_kernel(snap.box[:2], Dim.LENGTH)))  # nm^2
        self.target = to_kernel(self.pressure, Dim.PRESSURE) * self.area  # plate force, kernel units
        self.speed = to_kernel(cfg.plate_speed, Dim.VELOCITY)
        self.gap = to_kernel(cfg.start_gap, Dim.LENGTH)
        self.max_time = to_kernel(cfg.max_time, Dim.TIME)
        top = float(np.max(snap.pos[:, 2] + snap.radius)) * 1e9
        self.plate = Plate(top + self.gap)
        self.sim, self.step = simulation_for(snap, self.config, plate=self.plate, plate_adhesion=cfg.plate_adhesion,
                                             background_damping=to_kernel(cfg.loading_damping, Dim.ANGULAR_VELOCITY))
        setup_s = time.perf_counter() - t0
        self.phase, self.phase_start = "load", 0.0
        self._record()
        load = self._load()
        hold = self._hold()
        self._unload()
        relax = self._relax()
        wall_s = time.perf_counter() - t0
        sim = self.sim
        out = sim.snapshot(meta={**snap.meta, "scene": "compaction", "pressure_Pa": self.pressure})
        height = film_height(out.pos * 1e9, out.radius * 1e9, self.config.analysis.height_quantile) * 1e-9
        results = {
            "pressure_target_Pa": self.pressure, **load, **hold, **relax,
            "film_height_before_m": film_height(snap.pos * 1e9, snap.radius * 1e9,
                                                self.config.analysis.height_quantile) * 1e-9,
            "film_height_m": height, "bridges": sim.bonds.n, "broken_bridges": sim.broken_bridges(),
            "steps": sim.steps, "time_s": to_si(sim.time, Dim.TIME), "time_step": self.step.describe(),
            "mode": self.config.dem.mode, "terms": sim.model.enabled(), "neighbor_rebuilds": sim.rebuilds,
            "capillary_table": sim.model.table.describe(),
            "setup_s": round(setup_s, 3), "wall_s": round(wall_s, 3),
            "particle_steps_per_s": snap.n * sim.steps / max(wall_s - setup_s, 1e-9),
        }
        breaks = sim.breaks()
        breaks = {"run": np.full(len(breaks["bond"]), self.index), "pressure_target_Pa":
                  np.full(len(breaks["bond"]), self.pressure), **breaks}
        self.progress(1.0)
        return CompactionResult(out, results, {k: np.asarray(v) for k, v in self.records.items()}, breaks)

    # --- phases ---------------------------------------------------------------------------
    def _servo(self) -> float:
        """One control interval of the force-driven plate: advance, then change the plate velocity
        by the impulse of (film force - target force) over the interval, capped at plate_speed.
        Returns the mean film force on the plate over the interval (kernel units)."""
        steps = self.config.compaction.control_every
        self._advance(steps)
        force = self._plate_force()
        self.plate.v += (force - self.target) * steps * self.sim.dt / self.plate_mass
        self.plate.v = float(np.clip(self.plate.v, -self.speed, self.speed))
        return force

    def _load(self) -> dict:
        cfg = self.config.compaction
        self.plate_mass = self.target * to_kernel(cfg.servo_time, Dim.TIME) / self.speed
        self.plate.v = -self.speed
        peak = 0.0
        while self.plate.v < 0.0:
            force = self._servo()
            peak = max(peak, force)
            self._limit("loading", f"the plate stress reached {self._mpa(peak)} of the target "
                        f"{self._mpa(self.target)}", "lower compaction.pressures or raise compaction.plate_speed")
            self.progress(0.5 * max(min(force / self.target, 1.0), 0.0))
        self._record()
        return {"reached": True, "load_steps": self.sim.steps, "plate_z_at_target_m": to_si(self.plate.z, Dim.LENGTH),
                "plate_mass_kg": to_si(self.plate_mass, Dim.MASS)}

    def _hold(self) -> dict:
        cfg = self.config.compaction
        self.phase, self.phase_start = "hold", self.sim.time
        end = self.sim.time + to_kernel(cfg.hold_time, Dim.TIME)
        stresses, substrate = [], []
        while self.sim.time < end:
            stresses.append(self._servo())
            substrate.append(-self.sim.wall_forces()[0])  # the substrate pushes up: compressive > 0
        stresses, substrate = np.asarray(stresses) / self.area, np.asarray(substrate) / self.area
        self._record()
        self.progress(0.7)
        mean = float(stresses.mean()) if len(stresses) else math.nan
        below = float(substrate.mean()) if len(substrate) else math.nan
        target = self.target / self.area
        return {"hold_stress_mean_Pa": to_si(mean, Dim.PRESSURE),
                "hold_substrate_stress_mean_Pa": to_si(below, Dim.PRESSURE),
                "hold_stress_imbalance": abs(mean - below) / target if len(stresses) else None,
                "hold_stress_relative_error": abs(mean / target - 1.0) if len(stresses) else None,
                "hold_stress_min_Pa": to_si(float(stresses.min()), Dim.PRESSURE) if len(stresses) else None,
                "hold_stress_max_Pa": to_si(float(stresses.max()), Dim.PRESSURE) if len(stresses) else None,
                "plate_z_min_m": to_si(self.plate.z, Dim.LENGTH)}

    def _unload(self) -> None:
        cfg = self.config.compaction
        self.phase, self.phase_start = "unload", self.sim.time
        self.plate.v = self.speed
        while self._plate_force() != 0.0:  # exactly zero once no particle is within reach of the plate
            self._advance(cfg.control_every)
            self._limit("unloading", "particles still touch the lifted plate",
                        "set compaction.plate_adhesion = false")
        self._advance(max(int(math.ceil(self.gap / (self.speed * self.sim.dt))), 1))
        self.plate.v = 0.0
        self._record()
        self.progress(0.8)

    def _relax(self) -> dict:
        cfg = self.config.compaction.relax
        self.phase = "relax"
        sim = self.sim
        sim.background_damping = to_kernel(cfg.background_damping, Dim.ANGULAR_VELOCITY)
        threshold = to_kernel(cfg.kinetic_energy, Dim.ENERGY) * self.snap.n
        end = sim.time + to_kernel(cfg.max_time, Dim.TIME)
        energy, balance = sim.kinetic_energy(), sim.force_balance()
        while not at_rest(energy, threshold, balance, cfg) and sim.time < end:
            self._advance(cfg.record_every)
            energy, balance = sim.kinetic_energy(), sim.force_balance()
        self._record()
        return {"relaxed": at_rest(energy, threshold, balance, cfg), "kinetic_energy_J": to_si(energy, Dim.ENERGY),
                "kinetic_energy_threshold_J": to_si(threshold, Dim.ENERGY), "force_balance": balance,
                "force_tolerance": cfg.force_tolerance}

    # --- helpers --------------------------------------------------------------------------
    def _advance(self, steps: int) -> None:
        """Run `steps` steps, recording whenever a multiple of compaction.record_every is passed."""
        every = self.config.compaction.record_every
        sim = self.sim
        while steps > 0:
            chunk = min(steps, every - sim.steps % every)
            sim.run(chunk, check=False)
            steps -= chunk
            if sim.steps % every == 0:
                sim.check()
                self._record()

    def _plate_force(self) -> float:
        return self.sim.mean_plate_force()

    def _limit(self, what: str, state: str, advice: str) -> None:
        if self.sim.time - self.phase_start > self.max_time:
            raise CompactionError(
                f"compaction at {self.pressure / 1e6:g} MPa: {state} after compaction.max_time = "
                f"{to_si(self.max_time, Dim.TIME):.3g} s of {what}; raise compaction.max_time, or {advice}")

    def _mpa(self, force: float) -> str:
        return f"{to_si(force / self.area, Dim.PRESSURE) / 1e6:.4g} MPa"

    def _record(self) -> None:
        sim: Simulation = self.sim
        substrate, plate = sim.wall_forces()
        pos = sim.state.positions()
        radius = sim.state.radius.to_numpy()[: sim.state.n].astype(np.float64)
        intact = int(sim.bonds.intact().sum())
        row = {"run": self.index, "pressure_target_Pa": self.pressure, "phase": self.phase, "step": sim.steps,
               "time_s": to_si(sim.time, Dim.TIME), "plate_z_m": to_si(self.plate.z, Dim.LENGTH),
               "plate_stress_Pa": to_si(plate / self.area, Dim.PRESSURE),
               "substrate_stress_Pa": to_si(substrate / self.area, Dim.PRESSURE),
               "film_height_m": film_height(pos, radius, self.config.analysis.height_quantile) * 1e-9,
               "kinetic_energy_J": to_si(sim.kinetic_energy(), Dim.ENERGY),
               "bridge_energy_J": to_si(sim.bond_energy(), Dim.ENERGY), "intact_bridges": intact,
               "broken_bridges": sim.broken_bridges(), "contacts": len(sim.nlist.touching(sim.state, CONTACT_FACTOR))}
        for key, value in row.items():
            self.records[key].append(value)

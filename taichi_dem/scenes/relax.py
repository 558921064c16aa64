"""The `relax` scene: integrate any state with background damping until it is at rest: the mean
kinetic energy per particle below a threshold and the forces balanced (`at_rest`; config sections
[relax], [dem], [contact]).

The plate stays where the state has it (none when plate_z is NaN). The model mode is dem.mode
(sinter bridges by default).
"""
import math
import time
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from taichi_dem import interrupts
from taichi_dem.checkpoint import Checkpoints, prefixed, unprefixed
from taichi_dem.config import Config, RelaxSection
from taichi_dem.dem import InstabilityError, simulation_for, viscous_drag
from taichi_dem.physics.walls import Plate
from taichi_dem.scenes import Driver, SceneFailure, SceneResult, failed_snapshot, json_exact, replica_inputs
from taichi_dem.scenes.frames import Frame, FrameSink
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
    done = relax_replicas([snap], config, progress, checkpoints, [frames])[0]
    return done.snapshot, done.results, done.records, done.breaks


def relax_replicas(snaps: Sequence[Snapshot], config: Config, progress: Callable[[float, str], None] | None = None,
                   checkpoints: Checkpoints | None = None, frames: Sequence[FrameSink | None] | None = None,
                   perturbation_seeds: Sequence[int] | None = None) -> list[SceneResult]:
    """`relax` of R states at once, as replicas of one simulation (docs/dem.md, "Replicas"): each
    film relaxes on its own replica until it is at rest (then it is frozen while the others go
    on), with its own records and frames (`frames[r]`) and perturbation seed
    (`perturbation_seeds[r]`; None: dem.perturbation_seed for all), stepped together by a
    `scenes.Driver`; each film's result equals that of `relax` of it alone with the ensemble's
    time step and model. The states have a plate each or none. Returns per film its result; a
    failure (`SceneFailure`) names the replica."""
    snaps = list(snaps)
    plated = [math.isfinite(s.plate_z) for s in snaps]
    if 0 < sum(plated) < len(snaps):
        raise ValueError(f"relax_replicas: {sum(plated)} of {len(snaps)} films have a plate; relax them all with a "
                         "plate or none")
    sinks, seeds, saved = replica_inputs("relax_replicas", "relaxation", snaps, config, frames, perturbation_seeds,
                                         checkpoints)
    t0 = time.perf_counter()
    plates = [Plate(to_kernel(s.plate_z, Dim.LENGTH)) for s in snaps] if all(plated) else None
    sim, step = simulation_for(snaps, config, plate=plates, perturbation_seeds=seeds,
                               background_damping=to_kernel(config.relax.background_damping, Dim.ANGULAR_VELOCITY))
    sim.viscous = viscous_drag(config, "relax")
    fractions = [0.0] * len(snaps)

    def part(r: int) -> Callable[[float, str], None]:
        def report(fraction: float, text: str) -> None:
            fractions[r] = fraction
            if progress is not None:
                progress(sum(fractions) / len(snaps), (f"film {r + 1}/{len(snaps)}, " if len(snaps) > 1 else "") + text)
        return report
    protocols = [_Relaxation(s, config, sim.replica(r), step, part(r), sinks[r], t0) for r, s in enumerate(snaps)]

    def payload() -> tuple[dict[str, np.ndarray], dict]:
        arrays, states = prefixed("sim", sim.save_state()), []
        for r, (protocol, result) in enumerate(zip(protocols, driver.results)):
            if result is not None:
                arrays.update(result.arrays(f"r{r}.finished"))
                states.append({"results": json_exact(result.results)})
            else:
                arrays.update(prefixed(f"r{r}.records", protocol.records))
                states.append({"pending": protocol.pending})
        return arrays, {"scene": "relax", "step": sim.steps, "replicas": states}
    driver = Driver(sim, protocols, checkpoints, payload)
    if saved is not None:
        sim.restore_state(unprefixed("sim", saved[0]))
        for r, state in enumerate(saved[1]["replicas"]):
            if "results" in state:
                driver.results[r] = SceneResult.from_arrays(saved[0], f"r{r}.finished", state["results"],
                                                            f"checkpoint, film {r}")
            else:
                protocols[r].records = {k: v.tolist() for k, v in unprefixed(f"r{r}.records", saved[0]).items()}
                protocols[r].pending = int(state["pending"])
    for protocol in protocols:
        protocol.setup_s = time.perf_counter() - t0
    with interrupts.deferred():
        try:
            results = driver.run(resumed=saved is not None)
        except InstabilityError as exc:
            r = driver.current if driver.current is not None else getattr(exc, "replica", None)
            if len(snaps) > 1:
                exc = InstabilityError(f"film {r if r is not None else '(one of them)'} of the {len(snaps)} relaxed "
                                       f"together (replicas): {exc}", r)
            failure = protocols[r or 0].failure(exc)
            failure.replica = r
            raise failure from None
    for r, result in enumerate(results):
        result.results.update(replica=r, replicas=len(snaps))  # the shared fields are all R's
    return results


RECORD_COLUMNS = ("step", "time_s", "kinetic_energy_J", "max_overlap_m", "substrate_force_N", "force_ratio",
                  "wall_imbalance")


@dataclass
class _Relaxation:
    """The relaxation of one film on its replica `sim` (`dem.ReplicaView`) of the ensemble's
    simulation with the time step `step`: a generator of step requests (`steps`) for a
    `scenes.Driver`; `t0`: when the ensemble started (perf_counter s)."""

    snap: Snapshot
    config: Config
    sim: Any
    step: Any
    progress: Callable[[float, str], None]
    frames: FrameSink | None
    t0: float
    records: dict[str, list] = field(default_factory=lambda: {c: [] for c in RECORD_COLUMNS})

    def __post_init__(self) -> None:
        cfg = self.config.relax
        self.threshold = to_kernel(cfg.kinetic_energy, Dim.ENERGY) * self.snap.n
        self.max_time = to_kernel(cfg.max_time, Dim.TIME)
        self.every = self.frames.every(to_si(self.sim.dt, Dim.TIME)) if self.frames is not None else 0
        self.pending, self.setup_s = 0, 0.0  # the steps left of the record interval it is in

    def steps(self, resumed: bool = False) -> Generator[int, None, SceneResult]:
        """Record intervals of relax.record_every steps (stopping at each frame), each ended by a
        check and a record, until the film is at rest or relax.max_time has passed; `resumed`:
        from a checkpoint inside an interval (`pending` steps of it to go)."""
        cfg = self.config.relax
        if not resumed:
            self._frame()
        while True:
            if not self.pending:
                self.pending = cfg.record_every
            while self.pending > 0:
                yield min(self.pending, self.every - self.sim.steps % self.every if self.every else self.pending)
                if self.pending == 0:
                    self.sim.check()
                if self.every and self.sim.steps % self.every == 0:
                    self._frame()
            energy, balance = self._record()
            if at_rest(energy, self.threshold, balance, cfg) or self.sim.time >= self.max_time:
                break
        if self.frames is not None and self.sim.steps % self.every:
            self._frame()  # the end, when it is not a multiple of the interval
        return self._result(energy, balance)

    def _record(self) -> tuple[float, dict]:
        """A row of relax.csv (the largest overlap the checks saw since the last row) and the
        progress; returns the kinetic energy (kernel units) and the force balance."""
        sim, cfg = self.sim, self.config.relax
        energy, balance = sim.kinetic_energy(), sim.force_balance()
        row = {"step": sim.steps, "time_s": to_si(sim.time, Dim.TIME), "kinetic_energy_J": to_si(energy, Dim.ENERGY),
               "max_overlap_m": to_si(sim.take_overlap(), Dim.LENGTH), **{
                   k: balance[k] for k in ("substrate_force_N", "force_ratio", "wall_imbalance")}}
        for key, value in row.items():
            self.records[key].append(value)
        self.progress(min(sim.time / self.max_time, 1.0),
                      f"relax: kinetic energy {energy / self.threshold:.3g} x its threshold, net force "
                      f"{balance['force_ratio']:.3g} x typical (tolerance {cfg.force_tolerance:g})")
        return energy, balance

    def _result(self, energy: float, balance: dict) -> SceneResult:
        sim, config = self.sim, self.config
        wall_s = time.perf_counter() - self.t0
        results = {
            "relaxed": at_rest(energy, self.threshold, balance, config.relax), "steps": sim.steps,
            "time_s": to_si(sim.time, Dim.TIME), "kinetic_energy_J": to_si(energy, Dim.ENERGY),
            "kinetic_energy_threshold_J": to_si(self.threshold, Dim.ENERGY), "force_balance": balance,
            "force_tolerance": config.relax.force_tolerance,
            "time_step": self.step.describe(), "terms": sim.model.enabled(), "model": sim.describe_model(),
            "neighbor_rebuilds": sim.rebuilds, "steps_per_launch": sim.steps_per_launch,
            "capillary_table": sim.model.table.describe(), "mode": config.dem.mode,
            "broken_bridges": sim.broken_bridges(), "setup_s": round(self.setup_s, 3), "wall_s": round(wall_s, 3),
            "particle_steps_per_s": self.snap.n * sim.steps / max(wall_s - self.setup_s, 1e-9),
        }
        return SceneResult(sim.snapshot(meta={**self.snap.meta, "scene": "relax"}), results,
                           {k: np.asarray(v) for k, v in self.records.items()}, sim.breaks())

    def _frame(self) -> None:
        if self.frames is not None:
            self.frames(Frame(self.sim, "relax", "relax"))

    def failure(self, error: Exception) -> SceneFailure:
        """The scene's failure with the film's state now and its records and breaks so far."""
        return SceneFailure(error, failed_snapshot(self.sim, {**self.snap.meta, "scene": "relax"}), self.sim.steps,
                            {k: np.asarray(v) for k, v in self.records.items()}, self.sim.breaks())

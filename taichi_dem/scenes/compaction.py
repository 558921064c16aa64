"""The `compaction` scene (docs/dem.md, protocol and servo; config sections [compaction], [dem],
[contact], [sinter_bridge]): press a film with a plate to a target pressure, hold, unload and
relax it.

Per target pressure: the plate starts compaction.start_gap above the highest particle top and
comes down at plate_speed, slowing as the film pushes back, until the film carries the target
force (the target stress times the box area) within hold_tolerance ("load"). A servo then holds
the target for hold_time, and longer until the mean plate stress over the hold is within
hold_tolerance of it ("hold"; otherwise CompactionError at max_time). The plate is lifted at
plate_speed until no particle is within reach of it, then by start_gap more ("unload"); the film
relaxes with background damping until it is at rest ("relax", `scenes.relax.at_rest`). A series
of pressures starts each from the as-deposited film or from the previous relaxed one.

With compaction.control = "displacement" the same four phases drive the plate instead: down
by the travel (or to the final height) at plate_speed, still for hold_time, withdrawn (lifted at
withdraw_speed, or removed), then the relaxation; one run, its target pressure NaN.

Several films compact at once as replicas of one simulation (`compact_replicas`, docs/dem.md
"Replicas"): each film's protocol is a generator on its own replica, and a driver steps them
together, each exactly as alone. Between any two of the driver's advances a checkpoint
(`taichi_dem.checkpoint`) holds all the protocols need to go on: a resumed compaction gives the
result of an uninterrupted one, bit for bit. Kernel units inside, SI in the results.
"""
import math
import time
from dataclasses import dataclass, field
from collections.abc import Generator, Sequence
from typing import Any, Callable

import numpy as np

from taichi_dem.measure import film_extent, film_height
from taichi_dem import interrupts
from taichi_dem.checkpoint import Checkpoints, prefixed, unprefixed
from taichi_dem.config import Config
from taichi_dem.dem import InstabilityError, simulation_for, viscous_drag
from taichi_dem.physics.walls import Plate
from taichi_dem.scenes import Driver, SceneFailure, SceneResult, failed_snapshot, json_exact, replica_inputs
from taichi_dem.scenes.frames import CONTACT_FACTOR, Frame, FrameSink
from taichi_dem.scenes.relax import at_rest
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel, to_si

RECORD_COLUMNS = ("run", "pressure_target_Pa", "phase", "step", "time_s", "plate_z_m", "plate_stress_Pa",
                  "substrate_stress_Pa", "film_height_m", "extent_z_m", "kinetic_energy_J", "bridge_energy_J",
                  "intact_bridges", "broken_bridges", "contacts")
SERVO_GAIN = 0.5  # proportional part of the plate servo: the fraction of the stiffness-cancelling move
PHASES = ("load", "hold", "unload", "relax")
Progress = Callable[[float, str], None]  # (fraction done, what is happening)


class CompactionError(RuntimeError):
    """The protocol could not complete; the message says which setting to change."""


class CompactionResult(SceneResult):
    """One target pressure: the film after relaxation, a results dict, the records (columns of
    compaction.csv) and the bridge breaks (columns of broken_bridges.csv)."""


def compact(snap: Snapshot, config: Config, progress: Progress | None = None,
            checkpoints: Checkpoints | None = None, frames: FrameSink | None = None) -> list[CompactionResult]:
    """Run the protocol for every pressure of compaction.pressures (a series), from the stage's
    checkpoint when `checkpoints` holds one, writing checkpoints as it goes; `frames` gets the
    film at its intervals, at the start and at the end of each pressure (`scenes.frames`)."""
    return compact_replicas([snap], config, progress, checkpoints, [frames])[0]


def compact_replicas(snaps: Sequence[Snapshot], config: Config, progress: Progress | None = None,
                     checkpoints: Checkpoints | None = None,
                     frames: Sequence[FrameSink | None] | None = None,
                     perturbation_seeds: Sequence[int] | None = None) -> list[list[CompactionResult]]:
    """`compact` of R films at once, as replicas of one simulation (docs/dem.md, "Replicas"):
    per pressure one simulation of all R, each film's protocol on its own replica (its plate,
    servo, damping, records and frames, `frames[r]`), all stepped together to the nearest step
    one of them asks for; a film whose protocol is over is frozen while the others go on. Each
    film's results equal those of `compact` of it alone with the ensemble's time step and model
    (the same when the films share their radii: perturbed copies). Returns per film its
    results per pressure. `perturbation_seeds`: film r's dem.perturbation_seed (None: the config's
    for all). A failure (`SceneFailure`) names the replica."""
    cfg = config.compaction
    targets = cfg.pressures if cfg.control == "force" else (math.nan,)
    sinks, seeds, saved = replica_inputs("compact_replicas", "compaction", snaps, config, frames, perturbation_seeds,
                                         checkpoints)
    out: list[list[CompactionResult]] = [[] for _ in snaps]
    if saved is not None:
        out = [[_done_result(saved[0], saved[1], r, k) for k in range(saved[1]["done"])] for r in range(len(snaps))]
    with interrupts.deferred():
        for k in range(len(out[0]), len(targets)):
            starts = [done[-1].snapshot if cfg.series == "sequential" and done else s for s, done in zip(snaps, out)]
            ensemble = _Ensemble(starts, config, k, targets[k], progress, checkpoints, out, sinks, len(targets), seeds)
            for done, result in zip(out, ensemble.run(saved if saved is not None and saved[1]["index"] == k else None)):
                done.append(result)
    return out


def series_columns(tables: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Columns of several pressures' records (or breaks) one after the other."""
    return {k: np.concatenate([np.asarray(t[k]) for t in tables]) for k in tables[0]}


def _done_result(arrays: dict[str, np.ndarray], meta: dict, r: int, k: int) -> CompactionResult:
    """Film r's pressure k of a series, completed before the checkpoint was written."""
    return CompactionResult.from_arrays(arrays, f"r{r}.done{k}", meta["done_results"][r][k],
                                        f"checkpoint, film {r}, pressure {k}")


def _plate_start(snap: Snapshot, cfg) -> float:
    """The plate's start (nm): compaction.plate_start, or start_gap above the highest particle top."""
    if cfg.plate_start is not None:
        return to_kernel(cfg.plate_start, Dim.LENGTH)
    return float(np.max(snap.pos[:, 2] + snap.radius)) * 1e9 + to_kernel(cfg.start_gap, Dim.LENGTH)


@dataclass
class _Ensemble:
    """One pressure for R films: their simulation (replicas; one film: a scene of one), each
    film's `_Protocol` on its replica, and the driver that steps them together; `done`: per film
    the series' pressures completed before this one (they go into its checkpoints)."""

    snaps: list[Snapshot]
    config: Config
    index: int
    pressure: float
    progress: Progress | None
    checkpoints: Checkpoints | None
    done: list[list[CompactionResult]]
    frames: list[FrameSink | None]
    n_targets: int
    perturbation_seeds: list[int]

    def run(self, saved: tuple[dict[str, np.ndarray], dict] | None = None) -> list[CompactionResult]:
        """Every film's protocol from its start, or from a checkpoint of them (`Checkpoints.load`),
        each `_Protocol.steps` on its replica, stepped together by a `scenes.Driver`."""
        t0 = time.perf_counter()
        cfg = self.config.compaction
        plates = [Plate(_plate_start(s, cfg)) for s in self.snaps]
        self.sim, step = simulation_for(self.snaps, self.config, plate=plates,
                                        background_damping=to_kernel(cfg.loading_damping, Dim.ANGULAR_VELOCITY),
                                        perturbation_seeds=self.perturbation_seeds)
        self.fractions = [0.0] * len(self.snaps)
        self.protocols = [_Protocol(s, self.config, self.index, self.pressure, self.sim.replica(r), step,
                                    self._part(r), self.frames[r], t0) for r, s in enumerate(self.snaps)]
        self.driver = Driver(self.sim, self.protocols, self.checkpoints, self._payload)
        if saved is not None:
            self._restore(*saved)
        for protocol in self.protocols:
            protocol.setup_s = time.perf_counter() - t0
        try:
            results = self.driver.run(resumed=saved is not None)
        except (InstabilityError, CompactionError) as exc:
            raise self._failure(exc) from None
        for r, result in enumerate(results):
            result.results.update(replica=r, replicas=len(self.snaps))  # the shared fields are all R's
        return results

    def _failure(self, error: Exception) -> SceneFailure:
        """The failure of the film whose protocol or replica failed (the first film when no
        particle shows which), its message naming the film among several."""
        r = self.driver.current if self.driver.current is not None else getattr(error, "replica", None)
        if len(self.snaps) > 1:
            error = type(error)(f"film {r if r is not None else '(one of them)'} of the {len(self.snaps)} compacted "
                                f"together (replicas): {error}")
        failure = self.protocols[r or 0].failure(error, self.done[r or 0])
        failure.replica = r
        return failure

    def _part(self, r: int) -> Progress:
        """Film r's progress: the series' fraction done, the mean over the films."""
        def part(fraction: float, text: str) -> None:
            self.fractions[r] = fraction
            if self.progress is not None:
                mean = sum(self.fractions) / len(self.fractions)
                where = f"film {r + 1}/{len(self.snaps)}, " if len(self.snaps) > 1 else ""
                self.progress((self.index + mean) / self.n_targets, where + text)
        return part

    def _payload(self) -> tuple[dict[str, np.ndarray], dict]:
        """The checkpoint: the simulation's state, and per film the pressures done, its result
        when its protocol is over, else its protocol's records and loop state."""
        arrays, states = prefixed("sim", self.sim.save_state()), []
        for r, protocol in enumerate(self.protocols):
            for k, result in enumerate(self.done[r]):
                arrays.update(result.arrays(f"r{r}.done{k}"))
            if self.driver.results[r] is not None:
                arrays.update(self.driver.results[r].arrays(f"r{r}.finished"))
                states.append({"results": json_exact(self.driver.results[r].results)})
            else:
                arrays.update(prefixed(f"r{r}", protocol.arrays()))
                states.append(protocol.loop_state())
        meta = {"scene": "compaction", "index": self.index, "step": self.sim.steps, "done": len(self.done[0]),
                "done_results": [json_exact([d.results for d in done]) for done in self.done], "replicas": states}
        return arrays, meta

    def _restore(self, arrays: dict[str, np.ndarray], meta: dict) -> None:
        self.sim.restore_state(unprefixed("sim", arrays))
        for r, state in enumerate(meta["replicas"]):
            if "results" in state:
                self.driver.results[r] = CompactionResult.from_arrays(
                    arrays, f"r{r}.finished", state["results"], f"checkpoint, film {r}, pressure {self.index}")
            else:
                self.protocols[r].restore(unprefixed(f"r{r}", arrays), state)


@dataclass
class _Protocol:
    """The four phases for one pressure (Pa) on one film, on its replica `sim` of the ensemble's
    simulation (`dem.ReplicaView`) with the time step `step`; `t0`: when the ensemble started
    (perf_counter s)."""

    snap: Snapshot
    config: Config
    index: int
    pressure: float
    sim: Any
    step: Any
    progress: Progress
    frames: FrameSink | None
    t0: float
    records: dict[str, list] = field(default_factory=lambda: {c: [] for c in RECORD_COLUMNS})

    def __post_init__(self) -> None:
        cfg, snap = self.config.compaction, self.snap
        self.area = float(np.prod(to_kernel(snap.box[:2], Dim.LENGTH)))  # nm^2
        self.target = to_kernel(self.pressure, Dim.PRESSURE) * self.area  # plate force, kernel units
        self.speed = to_kernel(cfg.plate_speed, Dim.VELOCITY)
        self.gap = to_kernel(cfg.start_gap, Dim.LENGTH)
        self.max_time = to_kernel(cfg.max_time, Dim.TIME)
        self.plate = self.sim.plate
        self.withdraw_speed = self.speed if cfg.withdraw_speed is None else to_kernel(cfg.withdraw_speed, Dim.VELOCITY)
        self.frame_every = self.frames.every(to_si(self.sim.dt, Dim.TIME)) if self.frames is not None else 0
        self.setup_s = 0.0
        # the loop state of the phases: all of it goes into a checkpoint
        self.phase, self.phase_start, self.fresh, self.pending = "load", 0.0, True, 0
        self.plate_mass = self.target * to_kernel(cfg.servo_time, Dim.TIME) / self.speed
        self.momentum, self.loop, self.phase_results = 0.0, {}, {}
        self.hold_plate: list[float] = []
        self.hold_substrate: list[float] = []

    def steps(self, resumed: bool = False) -> Generator[int, None, CompactionResult]:
        """The protocol as a generator: it yields the number of steps to advance next and is
        resumed once they are made (`_Ensemble.run`); returns the pressure's result. `resumed`:
        it goes on from a restored checkpoint (`restore`)."""
        if not resumed:
            self._record()
            self._frame()
        driven = self.config.compaction.control == "displacement"
        for phase in PHASES[PHASES.index(self.phase):]:
            self.sim.viscous = viscous_drag(self.config, phase)
            yield from getattr(self, f"_{phase}_driven" if driven and phase in ("load", "hold") else f"_{phase}")()
            self.fresh = True
        if self.frames is not None and self.sim.steps % self.frame_every:
            self._frame()  # the end, when it is not a multiple of the interval
        wall_s = time.perf_counter() - self.t0
        sim, snap = self.sim, self.snap
        out = sim.snapshot(meta={**snap.meta, "scene": "compaction", "pressure_Pa": self.pressure})
        height = film_height(out.pos * 1e9, out.radius * 1e9, self.config.analysis.height_quantile) * 1e-9
        results = {
            "pressure_target_Pa": self.pressure, "control": self.config.compaction.control, **self.phase_results,
            "plate_stress_max_Pa": float(np.nanmax(self.records["plate_stress_Pa"])),
            "extent_z_m": film_extent(out.pos, out.radius),
            "film_height_before_m": film_height(snap.pos * 1e9, snap.radius * 1e9,
                                                self.config.analysis.height_quantile) * 1e-9,
            "film_height_m": height, "bridges": len(sim.intact()), "broken_bridges": sim.broken_bridges(),
            "steps": sim.steps, "time_s": to_si(sim.time, Dim.TIME), "time_step": self.step.describe(),
            "mode": self.config.dem.mode, "terms": sim.model.enabled(), "model": sim.describe_model(),
            "neighbor_rebuilds": sim.rebuilds, "steps_per_launch": sim.steps_per_launch,
            "capillary_table": sim.model.table.describe(),
            "setup_s": round(self.setup_s, 3), "wall_s": round(wall_s, 3),
            "particle_steps_per_s": snap.n * sim.steps / max(wall_s - self.setup_s, 1e-9),
        }
        self._report(1.0)
        return CompactionResult(out, results, {k: np.asarray(v) for k, v in self.records.items()}, self._breaks())

    # --- checkpoints ----------------------------------------------------------------------
    _LOOP_STATE = ("phase", "phase_start", "fresh", "pending", "plate_mass", "momentum", "loop", "phase_results")

    def arrays(self) -> dict[str, np.ndarray]:
        """The protocol's arrays in a checkpoint: its records and hold samples."""
        return {**prefixed("records", self.records), "hold.plate": np.array(self.hold_plate, float),
                "hold.substrate": np.array(self.hold_substrate, float)}

    def loop_state(self) -> dict:
        """The loop state of the phases (JSON), for a checkpoint."""
        return json_exact({name: getattr(self, name) for name in self._LOOP_STATE})

    def restore(self, arrays: dict[str, np.ndarray], state: dict) -> None:
        """Go on from a checkpoint's `arrays` and `loop_state` (the simulation restored apart)."""
        self.records = {k: v.tolist() for k, v in unprefixed("records", arrays).items()}
        self.hold_plate, self.hold_substrate = arrays["hold.plate"].tolist(), arrays["hold.substrate"].tolist()
        for name, value in state.items():
            setattr(self, name, value)

    def failure(self, error: Exception, done: list[CompactionResult]) -> SceneFailure:
        """The scene's failure with the film's state now and the records and breaks of the
        pressures `done` and of this one so far."""
        return SceneFailure(error, failed_snapshot(self.sim, {**self.snap.meta, "scene": "compaction",
                                                              "pressure_Pa": self.pressure}), self.sim.steps,
                            series_columns([r.records for r in done] + [self.records]),
                            series_columns([r.breaks for r in done] + [self._breaks()]))

    def _breaks(self) -> dict[str, np.ndarray]:
        breaks = self.sim.breaks()
        return {"run": np.full(len(breaks["bond"]), self.index),
                "pressure_target_Pa": np.full(len(breaks["bond"]), self.pressure), **breaks}

    # --- phases: each starts (when fresh) or goes on (from a checkpoint) ----------------------
    # A phase is a generator (`steps`); a checkpoint may be written inside any of its advances,
    # so a loop goes on while `pending` steps of its advance remain and skips what came before
    # the advance in its iteration (it ran before the checkpoint).
    def _interval(self) -> Generator[int, None, tuple[float, int]]:
        """Advance one control interval (compaction.control_every steps); the film force on the
        plate averaged over it (kernel units) and the number of particles that touched the plate."""
        yield from self._advance(self.config.compaction.control_every)
        return self.sim.mean_plate_force()

    def _servo(self) -> Generator[int, None, float]:
        """One control interval dt_c of the hold servo (docs/dem.md, servo): advance, then set
        the plate velocity from the film force F (mean over the interval) against the target F_t,
        e = F - F_t (> 0: the film pushes harder, the plate backs off), with N_c plate contacts:

            p += e dt_c                                 integral part: the plate momentum
            M  = max(M, 4 N_c k dt_c^2)                 (never lighter than before)
            v  = clip(p / M + G e, -v_max, v_max),      G = SERVO_GAIN / (max(N_c, 1) k dt_c)

        k is the stiffest contact's (the time step's); the mass bound keeps the plate's
        oscillation on its contacts resolved (omega dt_c <= 1/2) and the proportional part moves
        the plate by at most SERVO_GAIN x the displacement that cancels e. The momentum is kept
        within +-M v_max (no wind-up while the speed is capped). Without that clip the mean of e
        over any stretch of control intervals is (p_end - p_start) / duration exactly, which is
        what makes the hold's mean the target. Returns F (kernel units)."""
        force, contacts = yield from self._interval()
        interval = self.config.compaction.control_every * self.sim.dt
        error = force - self.target
        k = self.step.k_max * max(contacts, 1)
        self.plate_mass = max(self.plate_mass, 4.0 * k * interval**2)
        cap = self.speed * self.plate_mass
        self.momentum = min(max(self.momentum + error * interval, -cap), cap)
        v = self.momentum / self.plate_mass + SERVO_GAIN * error / (k * interval)
        self.plate.v = min(max(v, -self.speed), self.speed)
        return force

    def _load(self) -> Generator[int, None, None]:
        """Approach: the plate comes down at v = -v_max (1 - F_s / F_t), slowing as the film pushes
        back, so it carries no momentum into the film; F_s is the film force smoothed over
        servo_time (an exponential average: a single particle's spike does not stop the plate).
        Loading ends once F_s >= F_t (1 - hold_tolerance)."""
        cfg = self.config.compaction
        if self.fresh:
            self.phase, self.phase_start, self.fresh = "load", self.sim.time, False
            self.plate.v, self.loop = -self.speed, {"smooth": 0.0}
        weight = min(cfg.control_every * self.sim.dt / to_kernel(cfg.servo_time, Dim.TIME), 1.0)
        while self.pending or self.loop["smooth"] < self.target * (1.0 - cfg.hold_tolerance):
            force, _ = yield from self._interval()
            self.loop["smooth"] += weight * (force - self.loop["smooth"])
            self.plate.v = -self.speed * min(max(1.0 - self.loop["smooth"] / self.target, 0.0), 1.0)
            self._report(0.5 * max(min(self.loop["smooth"] / self.target, 1.0), 0.0), self.loop["smooth"])
            self._limit("loading", f"the plate stress reached {self._mpa(self.loop['smooth'])} of the target "
                        f"{self._mpa(self.target)}", "lower compaction.pressures or raise compaction.plate_speed")
        self.plate.v = 0.0
        self._record()
        self.phase_results.update(load_steps=self.sim.steps, plate_z_at_target_m=to_si(self.plate.z, Dim.LENGTH))

    def _load_driven(self) -> Generator[int, None, None]:
        """Displacement control: the plate down at plate_speed for compaction.travel, or to
        compaction.final_height, in a whole number of steps (the speed rounded down to fit) and
        ending exactly there."""
        cfg = self.config.compaction
        if self.fresh:
            self.phase, self.phase_start, self.fresh = "load", self.sim.time, False
            end = self.plate.z - to_kernel(cfg.travel, Dim.LENGTH) if cfg.travel is not None else \
                to_kernel(cfg.final_height, Dim.LENGTH)
            if not 0.0 < end < self.plate.z:
                raise CompactionError(f"compaction: the plate would end at {to_si(end, Dim.LENGTH):.4g} m, not between "
                                      f"the substrate and its start {to_si(self.plate.z, Dim.LENGTH):.4g} m; lower "
                                      "compaction.travel or raise compaction.final_height")
            steps = max(int(math.ceil((self.plate.z - end) / (self.speed * self.sim.dt))), 1)
            self.plate.v = -(self.plate.z - end) / (steps * self.sim.dt)
            self.loop = {"remaining": steps, "end": end, "start": self.plate.z}
        yield from self._remaining_steps(lambda: self._report(0.5 * (self.loop["start"] - self.plate.z) /
                                                              (self.loop["start"] - self.loop["end"])))
        self.plate.z, self.plate.v = self.loop["end"], 0.0
        self._record()
        self.phase_results.update(travel_m=to_si(self.loop["start"] - self.loop["end"], Dim.LENGTH),
                                  plate_z_start_m=to_si(self.loop["start"], Dim.LENGTH),
                                  plate_z_min_m=to_si(self.plate.z, Dim.LENGTH), load_steps=self.sim.steps)

    def _hold_driven(self) -> Generator[int, None, None]:
        """Displacement control: the plate still for compaction.hold_time (a whole number of
        steps, none for 0); the mean plate and substrate stresses over it."""
        cfg = self.config.compaction
        if self.fresh:
            self.phase, self.phase_start, self.fresh = "hold", self.sim.time, False
            self.loop = {"remaining": int(round(to_kernel(cfg.hold_time, Dim.TIME) / self.sim.dt))}

        def sample() -> None:
            self.hold_plate.append(self.sim.mean_plate_force()[0])
            self.hold_substrate.append(-self.sim.wall_forces()[0])
            self._report(0.6)
        yield from self._remaining_steps(sample)
        self._record()
        if self.hold_plate:
            self.phase_results.update(hold_stress_mean_Pa=to_si(float(np.mean(self.hold_plate)) / self.area,
                                                                Dim.PRESSURE),
                                      hold_substrate_stress_mean_Pa=to_si(float(np.mean(self.hold_substrate)) /
                                                                          self.area, Dim.PRESSURE))
        self.phase_results["hold_time_s"] = to_si(self.sim.time - self.phase_start, Dim.TIME)

    def _hold(self) -> Generator[int, None, None]:
        """Hold the target for hold_time, and for further hold_times until the mean plate stress
        over the whole hold is within hold_tolerance of it (bounded by max_time): then it is reached."""
        cfg = self.config.compaction
        if self.fresh:
            self.phase, self.phase_start, self.fresh = "hold", self.sim.time, False
            self.momentum = 0.0
        window = max(int(math.ceil(to_kernel(cfg.hold_time, Dim.TIME) / (cfg.control_every * self.sim.dt))), 1)
        while True:
            self.hold_plate.append((yield from self._servo()))
            self.hold_substrate.append(-self.sim.wall_forces()[0])  # the substrate pushes up: compressive > 0
            if len(self.hold_plate) % window == 0 and \
                    abs(float(np.mean(self.hold_plate)) / self.target - 1.0) <= cfg.hold_tolerance:
                break
            if self.sim.time - self.phase_start > self.max_time:
                mean = float(np.mean(self.hold_plate))
                raise CompactionError(
                    f"compaction at {self.pressure:g} Pa: the plate stress over the hold "
                    f"averaged {to_si(mean / self.area, Dim.PRESSURE):.4g} Pa, {abs(mean / self.target - 1):.1%} off "
                    f"the target (compaction.hold_tolerance = {cfg.hold_tolerance:g}) after compaction.max_time = "
                    f"{to_si(self.max_time, Dim.TIME):.3g} s of hold; lower compaction.plate_speed, raise "
                    "compaction.servo_time or compaction.max_time, or relax the film before compaction")
            self._report(0.5 + 0.2 * min(len(self.hold_plate) / window, 1.0), self.hold_plate[-1])
        held, below = np.asarray(self.hold_plate) / self.area, np.asarray(self.hold_substrate) / self.area
        self._record()
        target = self.target / self.area
        self.phase_results.update({
            "reached": True, "hold_time_s": to_si(self.sim.time - self.phase_start, Dim.TIME),
            "hold_stress_mean_Pa": to_si(float(held.mean()), Dim.PRESSURE),
            "hold_substrate_stress_mean_Pa": to_si(float(below.mean()), Dim.PRESSURE),
            "hold_stress_imbalance": abs(float(held.mean() - below.mean())) / target,
            "hold_stress_relative_error": abs(float(held.mean()) / target - 1.0),
            "hold_tolerance": cfg.hold_tolerance,
            "hold_stress_min_Pa": to_si(float(held.min()), Dim.PRESSURE),
            "hold_stress_max_Pa": to_si(float(held.max()), Dim.PRESSURE),
            "plate_z_min_m": to_si(self.plate.z, Dim.LENGTH), "plate_mass_kg": to_si(self.plate_mass, Dim.MASS)})

    def _unload(self) -> Generator[int, None, None]:
        """Lift the plate at withdraw_speed (default plate_speed) until no particle touches it, then
        by start_gap more; or, with compaction.withdraw = "remove", take it away at once."""
        cfg = self.config.compaction
        if self.fresh:
            self.phase, self.phase_start, self.fresh = "unload", self.sim.time, False
            self.plate.v, self.loop = self.withdraw_speed, {"clear": False, "remaining": 0}
            if cfg.withdraw == "remove":
                self.plate.z, self.plate.v, self.loop = math.inf, 0.0, {"clear": True, "remaining": 0}
        while not self.loop["clear"]:
            # exactly zero once no particle is within reach of the plate
            if not self.pending and self.sim.mean_plate_force()[0] == 0.0:
                self.loop["clear"] = True
                self.loop["remaining"] = max(int(math.ceil(self.gap / (self.withdraw_speed * self.sim.dt))), 1)
                break
            yield from self._advance(cfg.control_every)
            self._limit("unloading", "particles still touch the lifted plate", "set walls.plate.adhesion = false")
            self._report(0.75)
        yield from self._remaining_steps()
        self.plate.v = 0.0
        self._record()
        self._report(0.8)

    def _relax(self) -> Generator[int, None, None]:
        """Relax with background damping until at rest (`at_rest`) or compaction.relax.max_time."""
        cfg = self.config.compaction.relax
        sim = self.sim
        if self.fresh:
            self.phase, self.phase_start, self.fresh = "relax", sim.time, False
        sim.background_damping = to_kernel(cfg.background_damping, Dim.ANGULAR_VELOCITY)
        threshold = to_kernel(cfg.kinetic_energy, Dim.ENERGY) * self.snap.n
        end = self.phase_start + to_kernel(cfg.max_time, Dim.TIME)
        energy, balance = sim.kinetic_energy(), sim.force_balance()
        while self.pending or (not at_rest(energy, threshold, balance, cfg) and sim.time < end):
            yield from self._advance(cfg.record_every)
            energy, balance = sim.kinetic_energy(), sim.force_balance()
            self._report(0.8 + 0.2 * (sim.time - self.phase_start) / (end - self.phase_start),
                         text=f"relax: kinetic energy {energy / threshold:.3g} x its threshold")
        self._record()
        self.phase_results.update({
            "relaxed": at_rest(energy, threshold, balance, cfg), "kinetic_energy_J": to_si(energy, Dim.ENERGY),
            "kinetic_energy_threshold_J": to_si(threshold, Dim.ENERGY), "force_balance": balance,
            "force_tolerance": cfg.force_tolerance})

    # --- helpers --------------------------------------------------------------------------
    def _remaining_steps(self, after: Callable[[], None] = lambda: None) -> Generator[int, None, None]:
        """Advance the phase's loop["remaining"] steps in control intervals (the last one
        shorter), calling `after` after each."""
        while self.loop["remaining"] > 0:
            steps = min(self.loop["remaining"], self.config.compaction.control_every)
            yield from self._advance(steps)
            self.loop["remaining"] -= steps
            after()

    def _advance(self, steps: int) -> Generator[int, None, None]:
        """Advance `steps` steps (or, resumed inside an advance, the `pending` ones left), asking
        for them up to each multiple of compaction.record_every (there: check and record) and of
        the frame interval (there: a frame). The driver counts `pending` down as it steps."""
        every = self.config.compaction.record_every
        if not self.pending:
            self.pending = int(steps)
        while self.pending > 0:
            yield min([self.pending] + [e - self.sim.steps % e for e in (every, self.frame_every) if e])
            if self.sim.steps % every == 0:
                self.sim.check()
                self._record()
            if self.frame_every and self.sim.steps % self.frame_every == 0:
                self._frame()

    def _frame(self) -> None:
        if self.frames is not None:
            self.frames(Frame(self.sim, "compaction", self.phase, self.index))

    def _limit(self, what: str, state: str, advice: str) -> None:
        if self.sim.time - self.phase_start > self.max_time:
            raise CompactionError(
                f"compaction at {self.pressure / 1e6:g} MPa: {state} after compaction.max_time = "
                f"{to_si(self.max_time, Dim.TIME):.3g} s of {what}; raise compaction.max_time, or {advice}")

    def _report(self, fraction: float, force: float | None = None, text: str | None = None) -> None:
        """Progress: the fraction of this pressure's protocol and what is happening."""
        if text is None:
            text = f"{self.phase}: plate {self._mpa(force)} of {self._mpa(self.target)}" if force is not None \
                else self.phase
        self.progress(fraction, f"compaction {self.index + 1}/{len(self.config.compaction.pressures)}, {text}")

    def _mpa(self, force: float) -> str:
        return f"{to_si(force / self.area, Dim.PRESSURE) / 1e6:.4g} MPa"

    def _record(self) -> None:
        sim = self.sim
        substrate, plate = sim.wall_forces()
        pos, radius = sim.positions(), sim.radii()
        row = {"run": self.index, "pressure_target_Pa": self.pressure, "phase": self.phase, "step": sim.steps,
               "time_s": to_si(sim.time, Dim.TIME),
               "plate_z_m": to_si(self.plate.z, Dim.LENGTH) if math.isfinite(self.plate.z) else math.nan,
               "plate_stress_Pa": to_si(plate / self.area, Dim.PRESSURE),
               "substrate_stress_Pa": to_si(substrate / self.area, Dim.PRESSURE),
               "film_height_m": film_height(pos, radius, self.config.analysis.height_quantile) * 1e-9,
               "extent_z_m": film_extent(pos, radius) * 1e-9,
               "kinetic_energy_J": to_si(sim.kinetic_energy(), Dim.ENERGY),
               "bridge_energy_J": to_si(sim.bond_energy(), Dim.ENERGY), "intact_bridges": int(sim.intact().sum()),
               "broken_bridges": sim.broken_bridges(), "contacts": len(sim.touching(CONTACT_FACTOR))}
        for key, value in row.items():
            self.records[key].append(value)

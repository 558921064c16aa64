"""Scenes: protocols that drive the integrator (compaction, relaxation), on the replicas of one
simulation through a `Driver`."""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from taichi_dem.checkpoint import prefixed, safe_point, unprefixed
from taichi_dem.snapshot import Snapshot, snapshot_arrays, snapshot_from_arrays


@dataclass
class SceneFailure(RuntimeError):
    """A scene stopped before its end (an instability, a target not met): the error and what the
    scene had by then, for its stage to save: the state at the failure (None when it holds NaN),
    the step, the records and the bridge breaks so far (CSV columns); in replicas, which one."""

    error: Exception
    snapshot: Snapshot | None
    step: int
    records: dict[str, np.ndarray]
    breaks: dict[str, np.ndarray]
    replica: int | None = None  # the failed film's replica, in a scene of several

    def __str__(self) -> str:
        return str(self.error)


@dataclass
class SceneResult:
    """A scene's end on one film: the film then, a results dict, the records (CSV columns) and
    the bridge breaks (columns of broken_bridges.csv)."""

    snapshot: Snapshot
    results: dict
    records: dict[str, np.ndarray]
    breaks: dict[str, np.ndarray]

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """Its arrays in a checkpoint, under `prefix` (its results go into the meta)."""
        return {**prefixed(f"{prefix}.snapshot", snapshot_arrays(self.snapshot)),
                **prefixed(f"{prefix}.records", self.records), **prefixed(f"{prefix}.breaks", self.breaks)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str, results: dict, where: str) -> "SceneResult":
        """The result `arrays` put under `prefix`, with its `results` (`where`: for errors)."""
        return cls(snapshot_from_arrays(unprefixed(f"{prefix}.snapshot", arrays), where), results,
                   unprefixed(f"{prefix}.records", arrays), unprefixed(f"{prefix}.breaks", arrays))


class Driver:
    """Steps the replicas of one simulation, each for its scene's protocol (docs/dem.md,
    "Replicas"; the compaction and relax scenes). A protocol's `steps(resumed)` is a generator
    that yields how many steps it asks for next and returns its result; `pending` counts down
    the steps left of its current request. The driver advances every replica by the fewest any
    live protocol asks for, so each protocol gets exactly its own stops, and freezes a replica
    whose protocol returned (`results[r]`). After every advance `payload` may be written as a
    checkpoint (`checkpoint.safe_point`): each protocol is then inside a request of its own, and
    a resumed one goes on inside it. `current`: the replica whose protocol is running (for a
    failure to name), None while the simulation steps."""

    def __init__(self, sim, protocols: list, checkpoints, payload) -> None:
        self.sim, self.protocols, self.checkpoints, self.payload = sim, protocols, checkpoints, payload
        self.results: list = [None] * len(protocols)
        self.current: int | None = None

    def run(self, resumed: bool = False) -> list:
        """Every protocol to its end (from a restored checkpoint when `resumed`; those with a
        result then are frozen at once); returns their results."""
        self.live, self.need = {}, {}
        for r, protocol in enumerate(self.protocols):
            if self.results[r] is None:
                self.live[r] = protocol.steps(resumed=resumed)
            else:
                self.sim.freeze(r)
        for r in list(self.live):
            self._next(r)
        while self.live:
            k = min(self.need.values())
            self.sim.run(k, check=False)
            for r in list(self.live):
                self.protocols[r].pending -= k
                self.need[r] -= k
                if self.need[r] == 0:
                    self._next(r)
            safe_point(self.checkpoints, self.payload)
        return self.results

    def _next(self, r: int) -> None:
        """Replica r's protocol on to its next request, or its end (then its replica is frozen)."""
        self.current = r
        try:
            self.need[r] = next(self.live[r])
        except StopIteration as stop:
            self.results[r] = stop.value
            del self.live[r]
            self.need.pop(r, None)
            self.sim.freeze(r)
        self.current = None


def replica_inputs(name: str, scene: str, snaps, config, frames, perturbation_seeds, checkpoints
                   ) -> tuple[list, list[int], tuple[dict[str, np.ndarray], dict] | None]:
    """A scene of replicas' per-film inputs (`name`: its function, `scene`: what it does, for
    errors): the frame sinks and perturbation seeds, one a film (None: no sinks, and
    dem.perturbation_seed for all), and the stage's checkpoint (`Checkpoints.load`; None),
    refused where their counts do not match the films'."""
    sinks = list(frames) if frames is not None else [None] * len(snaps)
    seeds = list(perturbation_seeds) if perturbation_seeds is not None else [config.dem.perturbation_seed] * len(snaps)
    if not snaps or len(sinks) != len(snaps) or len(seeds) != len(snaps):
        raise ValueError(f"{name}: {len(snaps)} films, {len(sinks)} frame sinks and {len(seeds)} perturbation "
                         "seeds; give at least one film and a sink (or None) and seed for each")
    saved = checkpoints.load() if checkpoints is not None else None
    if saved is not None and len(saved[1].get("replicas", ())) != len(snaps):
        raise ValueError(f"{checkpoints.path}: a checkpoint of {len(saved[1].get('replicas', ()))} films, this "
                         f"{scene} has {len(snaps)}; delete it to restart the stage")
    return sinks, seeds, saved


def json_exact(value: Any) -> Any:
    """A JSON round trip (what a checkpoint's meta gives back) that keeps floats exactly (NaN
    included) and numpy scalars as numbers."""
    return json.loads(json.dumps(value, default=lambda v: v.tolist()))


def failed_snapshot(sim, meta: dict) -> Snapshot | None:
    """The simulation's state as a snapshot, or None when it cannot be one (NaN positions)."""
    from taichi_dem.snapshot import StateFileError

    try:
        return sim.snapshot(meta={**meta, "failed": True})
    except StateFileError:
        return None

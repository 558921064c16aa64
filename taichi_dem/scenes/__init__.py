"""Scenes: protocols that drive the integrator (compaction, relaxation)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taichi_dem.snapshot import Snapshot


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


def failed_snapshot(sim, meta: dict) -> Snapshot | None:
    """The simulation's state as a snapshot, or None when it cannot be one (NaN positions)."""
    from taichi_dem.snapshot import StateFileError

    try:
        return sim.snapshot(meta={**meta, "failed": True})
    except StateFileError:
        return None

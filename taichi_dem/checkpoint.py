"""Checkpoints inside long stages (README, "Interrupting and resuming"; docs/dem.md, checkpoints).

A DEM scene calls `Checkpoints.safe_point` between control intervals, where no step is half done.
Every `run.checkpoint_every` of wall time, and at once when SIGINT or SIGTERM is pending
(`taichi_dem.interrupts`), it writes `checkpoint_<stage>.npz` in the run folder: arrays (the
integrator state, the records so far) and a JSON `meta` entry (the scene's phase and loop state),
written whole (`files.atomic_path`). `--resume` hands the checkpoint back to the stage, which
continues from it to the same result, bit for bit, as an uninterrupted run; the pipeline removes
it once the stage has completed.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from taichi_dem import interrupts
from taichi_dem.files import atomic_path

FORMAT = "taichi-dem-checkpoint-3"  # 2: replicas (per-film protocol states, damping); 3: overlaps per replica
log = logging.getLogger("taichi_dem")


class Checkpoints:
    """The checkpoint file of one stage: `path`, written every `every_s` seconds of wall time;
    `config_hash` ties it to the run's config."""

    def __init__(self, path: Path, every_s: float, config_hash: str):
        self.path, self.every_s, self.config_hash = Path(path), float(every_s), config_hash
        self.last = time.monotonic()

    def load(self) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
        """(arrays, meta) of the stage's checkpoint, or None without one; a checkpoint of another
        config is refused."""
        if not self.path.exists():
            return None
        with np.load(self.path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
        if meta.get("format") != FORMAT or meta.get("config_hash") != self.config_hash:
            raise ValueError(f"{self.path}: a checkpoint of another config or program; delete it to restart the stage")
        return arrays, meta

    def safe_point(self, payload: Callable[[], tuple[dict[str, np.ndarray], dict[str, Any]]]) -> None:
        """Write the checkpoint when one is due (`payload` makes its arrays and meta); then, if a
        signal is pending, stop for it."""
        signal_pending = interrupts.pending() is not None
        if not signal_pending and time.monotonic() - self.last < self.every_s:
            return
        arrays, meta = payload()
        self.write(arrays, meta)
        if signal_pending:
            interrupts.take(f"saved {self.path.name} at step {meta.get('step')}")

    def write(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        t0 = time.monotonic()
        meta = {**meta, "format": FORMAT, "config_hash": self.config_hash, "written_utc": time.time()}
        with atomic_path(self.path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)
        self.last = time.monotonic()
        log.info("%s: step %s, %.3g MB in %.3g s", self.path.name, meta.get("step"), self.path.stat().st_size / 1e6,
                 self.last - t0)

    def clear(self) -> None:
        self.path.unlink(missing_ok=True)


def safe_point(checkpoints: Checkpoints | None, payload: Callable[[], tuple[dict[str, np.ndarray], dict[str, Any]]]
               ) -> None:
    """A scene's safe point: `Checkpoints.safe_point`, or without checkpoints only the stop for
    a pending signal."""
    if checkpoints is not None:
        checkpoints.safe_point(payload)
    elif interrupts.pending() is not None:
        interrupts.take("no checkpoint was asked for")


def prefixed(prefix: str, arrays: dict[str, Any]) -> dict[str, np.ndarray]:
    """arrays under `prefix.` keys (text columns as unicode arrays: a checkpoint holds no objects)."""
    return {f"{prefix}.{k}": _plain(v) for k, v in arrays.items()}


def unprefixed(prefix: str, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The arrays under `prefix.` keys, with the prefix taken off."""
    start = len(prefix) + 1
    return {k[start:]: v for k, v in arrays.items() if k.startswith(prefix + ".")}


def _plain(value: Any) -> np.ndarray:
    a = np.asarray(value)
    return a.astype(str) if a.dtype == object else a

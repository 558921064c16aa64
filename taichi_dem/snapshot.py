"""`state.npz`: the particle/bond file every stage reads and writes (README).

numpy only (no Taichi), so `analysis/` and other programs can read states. All values are SI.

=============  ========  =======  ==========================================================
key            shape     dtype    meaning
=============  ========  =======  ==========================================================
format         ()        str      "taichi-dem-state"
format_version ()        int      FORMAT_VERSION
pos            (N, 3)    f8       centre positions, m
radius         (N,)      f8       nominal radius (with the water layer), m
vel            (N, 3)    f8       velocity, m/s
omega          (N, 3)    f8       angular velocity, 1/s
component      (N,)      i1       component index (0 = A, 1 = B)
aggregate      (N,)      i4       aggregate id, -1 = none
cluster        (N,)      i4       PCA cluster id (global), -1 = none (format version 2)
bonds          (M, 2)    i4       particle indices of each sinter bridge, i < j
bond_intact    (M,)      bool     bridge not broken
bond_r         (M,)      f8       bridge radius, m
bond_length0   (M,)      f8       bridge rest length, m; NaN: the centre distance when it is read
                                  (format version 3; earlier versions read as NaN)
box            (3,)      f8       box size; periodic in x and y, z is the box height, m
plate_z        ()        f8       plate height, m (NaN: no plate)
meta           ()        str      JSON: config hash, stage, step, time, ...
=============  ========  =======  ==========================================================
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from taichi_dem.files import atomic_path

FORMAT = "taichi-dem-state"
FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)  # version 1 had no `cluster`, versions 1 and 2 no `bond_length0`

_PARTICLE_ARRAYS = {  # key: (trailing shape, dtype)
    "pos": ((3,), np.float64), "radius": ((), np.float64), "vel": ((3,), np.float64),
    "omega": ((3,), np.float64), "component": ((), np.int8), "aggregate": ((), np.int32),
    "cluster": ((), np.int32),
}
_BOND_ARRAYS = {"bonds": ((2,), np.int32), "bond_intact": ((), np.bool_), "bond_r": ((), np.float64),
                "bond_length0": ((), np.float64)}


class StateFileError(ValueError):
    """A state file that is missing, not a state file, truncated or inconsistent."""


@dataclass(frozen=True, eq=False)
class Snapshot:
    """Host-side copy of a particle state and its bonds, in SI units."""

    pos: np.ndarray
    radius: np.ndarray
    box: np.ndarray
    vel: np.ndarray | None = None
    omega: np.ndarray | None = None
    component: np.ndarray | None = None
    aggregate: np.ndarray | None = None
    cluster: np.ndarray | None = None
    bonds: np.ndarray | None = None
    bond_intact: np.ndarray | None = None
    bond_r: np.ndarray | None = None
    bond_length0: np.ndarray | None = None
    plate_z: float = float("nan")
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(np.asarray(self.pos).reshape(-1, 3))
        m = 0 if self.bonds is None else len(np.asarray(self.bonds).reshape(-1, 2))
        defaults = {"vel": np.zeros((n, 3)), "omega": np.zeros((n, 3)),
                    "component": np.zeros(n, np.int8), "aggregate": np.full(n, -1, np.int32),
                    "cluster": np.full(n, -1, np.int32),
                    "bonds": np.zeros((0, 2), np.int32), "bond_intact": np.ones(m, bool),
                    "bond_r": np.zeros(m), "bond_length0": np.full(m, np.nan)}
        for key, (shape, dtype) in {**_PARTICLE_ARRAYS, **_BOND_ARRAYS}.items():
            value = getattr(self, key)
            value = defaults[key] if value is None else value
            object.__setattr__(self, key, np.ascontiguousarray(np.asarray(value, dtype=dtype).reshape((-1, *shape))))
        object.__setattr__(self, "box", np.asarray(self.box, dtype=np.float64).reshape(3))
        object.__setattr__(self, "plate_z", float(self.plate_z))
        _check_consistent(self)

    @property
    def n(self) -> int:
        """Number of particles."""
        return len(self.radius)

    @property
    def n_bonds(self) -> int:
        """Number of bonds (intact or broken)."""
        return len(self.bonds)

    def with_meta(self, **meta: Any) -> "Snapshot":
        """Copy with entries added to `meta`."""
        return replace(self, meta={**self.meta, **meta})

    def subset(self, keep: np.ndarray) -> "Snapshot":
        """The particles where `keep` (a bool mask) is true, with the bonds between them
        (renumbered), the same box and meta."""
        keep = np.asarray(keep, dtype=bool)
        index = np.full(self.n, -1, np.int64)
        index[keep] = np.arange(int(keep.sum()))
        bonded = keep[self.bonds[:, 0]] & keep[self.bonds[:, 1]] if self.n_bonds else np.zeros(0, bool)
        particles = {k: getattr(self, k)[keep] for k in _PARTICLE_ARRAYS}
        bonds = {k: getattr(self, k)[bonded] for k in _BOND_ARRAYS}
        bonds["bonds"] = index[bonds["bonds"]].astype(np.int32).reshape(-1, 2)
        return replace(self, **particles, **bonds)


def concatenate(snapshots: list[Snapshot]) -> tuple[Snapshot, list[int]]:
    """One snapshot of several (replicas of a scene: `dem.Simulation`'s `replicas`): their
    particles one after the other, their bonds renumbered to follow, the lateral box they share
    and the tallest height, no plate, the first one's meta; and their particle counts."""
    if not snapshots:
        raise ValueError("concatenate: no snapshots")
    box = snapshots[0].box
    for k, snap in enumerate(snapshots):
        if not np.array_equal(snap.box[:2], box[:2]):
            raise ValueError(f"replica {k}: its lateral box {snap.box[:2].tolist()} m differs from replica 0's "
                             f"{box[:2].tolist()} m; replicas share one periodic box")
    counts = [s.n for s in snapshots]
    offsets = np.cumsum([0] + counts[:-1])
    arrays = {k: np.concatenate([getattr(s, k) for s in snapshots]) for k in (*_PARTICLE_ARRAYS, *_BOND_ARRAYS)
              if k != "bonds"}
    arrays["bonds"] = np.concatenate([s.bonds + o for s, o in zip(snapshots, offsets)])
    top = max(float(s.box[2]) for s in snapshots)
    return Snapshot(**arrays, box=np.array([box[0], box[1], top]), meta=dict(snapshots[0].meta)), counts


def _check_consistent(s: Snapshot) -> None:
    n, m = len(s.radius), len(s.bonds)
    for key in _PARTICLE_ARRAYS:
        if len(getattr(s, key)) != n:
            raise StateFileError(f"{key} has {len(getattr(s, key))} rows, radius has {n}")
    for key in _BOND_ARRAYS:
        if len(getattr(s, key)) != m:
            raise StateFileError(f"{key} has {len(getattr(s, key))} rows, bonds has {m}")
    if m and (s.bonds.min() < 0 or s.bonds.max() >= n):
        raise StateFileError(f"bonds refer to particle indices outside 0..{n - 1}")
    if not np.all(np.isfinite(s.pos)) or not np.all(s.radius > 0):
        raise StateFileError("positions must be finite and radii positive")
    if not np.all(s.box > 0):
        raise StateFileError(f"box must be positive, got {s.box.tolist()} m")


def save_snapshot(snapshot: Snapshot, path: str | Path) -> Path:
    """Write `path` atomically: to a temporary name in the same folder, then rename."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **snapshot_arrays(snapshot))
    return path


def snapshot_arrays(snapshot: Snapshot) -> dict[str, np.ndarray]:
    """The arrays of a state file (`save_snapshot`; `snapshot_from_arrays` reads them back)."""
    arrays = {key: getattr(snapshot, key) for key in {**_PARTICLE_ARRAYS, **_BOND_ARRAYS}}
    arrays.update(format=np.array(FORMAT), format_version=np.array(FORMAT_VERSION),
                  box=snapshot.box, plate_z=np.array(snapshot.plate_z),
                  meta=np.array(json.dumps(snapshot.meta, sort_keys=True)))
    return arrays


def load_snapshot(path: str | Path) -> Snapshot:
    """Read a state file; a wrong, truncated or inconsistent file raises StateFileError."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(6)
    except FileNotFoundError:
        raise StateFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise StateFileError(f"{path}: cannot read ({exc.strerror})") from None
    if not magic.startswith(b"PK"):
        what = ("a single numpy array (.npy), not a state archive" if magic == b"\x93NUMPY" else
                "pickled Python data, which taichi-dem does not load" if magic[:1] == b"\x80" else
                "not a .npz archive")
        raise StateFileError(f"{path}: not a readable state file ({what}); a state file is the .npz that "
                             "taichi-dem writes (README, Files)")
    try:
        with np.load(path, allow_pickle=False) as data:
            contents = {key: data[key] for key in data.files}
    except Exception as exc:  # zipfile, zlib and numpy each have their own ways of refusing a damaged archive
        raise StateFileError(f"{path}: not a readable state file (damaged, truncated or holding Python objects: "
                             f"{type(exc).__name__}: {exc})") from None
    return snapshot_from_arrays(contents, str(path))


def snapshot_from_arrays(contents: dict[str, np.ndarray], path: str) -> Snapshot:
    """A snapshot from the arrays of a state file (`snapshot_arrays`); `path` names it in errors."""
    try:
        return _from_arrays(contents, path)
    except StateFileError:
        raise
    except (TypeError, ValueError, KeyError, IndexError) as exc:  # an entry of the wrong shape or kind
        raise StateFileError(f"{path}: an entry has the wrong shape or type ({type(exc).__name__}: {exc})") from None


def _from_arrays(contents: dict[str, np.ndarray], path: str) -> Snapshot:
    if str(contents.get("format", "")) != FORMAT:
        raise StateFileError(f"{path}: not a taichi-dem state file (no format={FORMAT!r} entry)")
    version = int(contents.get("format_version", -1))
    if version not in READABLE_VERSIONS:
        raise StateFileError(f"{path}: state format version {version}; this taichi-dem reads "
                             f"versions {', '.join(map(str, READABLE_VERSIONS))}")
    if version == 1:
        contents["cluster"] = np.full(len(contents.get("radius", [])), -1, np.int32)
    if version < 3:
        contents["bond_length0"] = np.full(len(contents.get("bonds", [])), np.nan)
    required = {*_PARTICLE_ARRAYS, *_BOND_ARRAYS, "box", "plate_z", "meta"}
    missing = sorted(required - contents.keys())
    if missing:
        raise StateFileError(f"{path}: missing arrays {missing}")
    try:
        meta = json.loads(str(contents["meta"]))
    except ValueError as exc:
        raise StateFileError(f"{path}: its 'meta' entry is not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise StateFileError(f"{path}: its 'meta' entry is JSON but not an object: {str(contents['meta'])[:80]!r}")
    try:
        return Snapshot(**{k: contents[k] for k in {*_PARTICLE_ARRAYS, *_BOND_ARRAYS, "box"}},
                        plate_z=float(contents["plate_z"]), meta=meta)
    except (StateFileError, ValueError, TypeError) as exc:
        raise StateFileError(f"{path}: {exc}") from None

"""Input states (`[run] input`, docs/input_states.md): a run may start from a state `.npz` or from
a LAMMPS/LIGGGHTS data file instead of a generating stage.

A file is a state when it starts with the zip magic (a `.npz` is a zip archive), else it is read
as a data file with the options of `[run.import]` (`lammps_data.read_data`). The run records what
it read (path, SHA-256, the conversion) in its manifest and results, and `--resume` refuses a
file that changed since the run started. `validate`'s checks and the run read the same input:
`load_input` keeps the last one read, reused while the file and the options are unchanged.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from taichi_dem.config import Config, ImportSection
from taichi_dem.snapshot import Snapshot

ZIP_MAGIC = b"PK\x03\x04"
_last: dict[str, Any] = {}  # key, snapshot: the input `load_input` read last


class InputError(ValueError):
    """The input state cannot be read; the message names the file and the key."""


def is_state_file(path: Path) -> bool:
    """A taichi-dem state (`.npz`, a zip archive) rather than a data file, by its first bytes."""
    with path.open("rb") as f:
        return f.read(4) == ZIP_MAGIC


def read_input(path: str | Path, options: ImportSection, contact_shell: float) -> Snapshot:
    """The snapshot of an input file: a state `.npz` as it is, a data file converted by `options`
    ([run.import]; contact_shell in m for `radius = "contact"`)."""
    from taichi_dem.snapshot import load_snapshot

    path = _existing(path)
    if is_state_file(path):
        return load_snapshot(path)
    return read_data_file(path, options, contact_shell)


def _existing(path: str | Path) -> Path:
    """`path` as a Path; InputError naming run.input when there is no such file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"run.input = {str(path)!r}: no such file (a state .npz or a LAMMPS/LIGGGHTS data file)")
    return path


def read_data_file(path: str | Path, options: ImportSection, contact_shell: float) -> Snapshot:
    """A LAMMPS/LIGGGHTS data file converted by `options` ([run.import]; `taichi-dem import`)."""
    from taichi_dem.lammps_data import read_data, type_map

    return read_data(path, units=options.units, atom_style=options.atom_style,
                     types=type_map(options.types) if options.types else None, radius=options.radius,
                     contact_shell=contact_shell, bonds=options.bonds, bond_distance=options.bond_distance,
                     substrate_z=options.substrate_z)


def load_input(cfg: Config) -> Snapshot:
    """The snapshot `run.input` names, read as the config says; the last one read again when
    neither the file (size, modification time) nor the options changed."""
    path = _existing(cfg.run.input)
    stat = path.stat()
    key = json.dumps([str(path.resolve()), stat.st_size, stat.st_mtime_ns, cfg.run.import_.model_dump(),
                      cfg.contact.contact_shell])
    if _last.get("key") != key:
        _last.update(key=key, snapshot=read_input(path, cfg.run.import_, cfg.contact.contact_shell))
    return _last["snapshot"]


def describe_input(cfg: Config) -> dict[str, Any] | None:
    """What the run reads (None without `run.input`): path, SHA-256, kind and, for a data file,
    the conversion applied (the [run.import] keys)."""
    if cfg.run.input is None:
        return None
    path = _existing(cfg.run.input)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    state = is_state_file(path)
    out: dict[str, Any] = {"path": str(path.resolve()), "sha256": digest, "kind": "state" if state else "data file"}
    if not state:
        out["import"] = cfg.run.import_.model_dump()
        out["contact_shell_m"] = cfg.contact.contact_shell
    return out

"""Atomic file writing: outputs go to a temporary name and are renamed when complete."""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any


class atomic_path:
    """Context manager yielding a temporary path beside `path`, renamed to `path` on success and
    removed on failure, so a reader never sees a half-written file."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual mode
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self.tmp is not None
        try:
            if exc_type is None:
                os.replace(self.tmp, self.path)
        finally:
            self.tmp.unlink(missing_ok=True)  # gone after the rename; left by a failed one


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Delete the temporary files (`atomic_path`) a killed process left under `folder`."""
    stale = sorted(Path(folder).rglob(".*.tmp"))
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: str | Path, text: str) -> Path:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json(path: str | Path, data: Any) -> Path:
    """Write strict JSON (indented, keys sorted) atomically: numpy values become plain numbers and
    lists, and NaN or infinite floats (JSON has none) become null: an infinite resistance, say,
    is written as null next to the flag that explains it."""
    return write_text(path, json.dumps(_plain(data), indent=2, sort_keys=True, allow_nan=False) + "\n")


def write_csv(path: str | Path, columns: dict[str, Any]) -> Path:
    """Write equally long columns as CSV (header = the keys) atomically: integer columns as
    integers, text columns as they are (no commas), the others with 17 significant digits."""
    import numpy as np

    arrays = [np.asarray(v) for v in columns.values()]
    if len({len(a) for a in arrays}) > 1:
        raise ValueError(f"CSV columns of different lengths: {[len(a) for a in arrays]}")
    cells = [_csv_cells(a) for a in arrays]
    rows = [",".join(row) for row in zip(*cells)]
    return write_text(path, "\n".join([",".join(columns), *rows]) + "\n")


def _csv_cells(a) -> list[str]:
    import numpy as np

    if a.dtype.kind in "OUS":
        return [str(v) for v in a]
    if np.issubdtype(a.dtype, np.integer) or a.dtype == bool:
        return [str(int(v)) for v in a]
    return [f"{float(v):.17g}" for v in a]


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return _plain(value.tolist())
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")

"""Arrays that take long to compute and depend only on a few inputs (the capillary force table),
kept on disk beside Taichi's kernel cache, so a new process sets a scene up in a fraction of the
time (docs/dem.md, "Set-up time").

An entry is named by the SHA-256 of its inputs and of the source file that computes it, so a
change of either computes it afresh; it is written to a temporary file and renamed into place
(never half-written), and one that cannot be read is computed again. Nothing is kept when the
backend runs without its offline cache (`backend.offline_cache = false`).
"""
import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np

from taichi_dem.backend import running_backend


def cached_arrays(name: str, inputs: dict, source: str, compute: Callable[[], dict[str, np.ndarray]]
                  ) -> dict[str, np.ndarray]:
    """compute()'s arrays for these inputs (plain JSON values), from the cache when an entry for
    them and for the current text of the file `source` exists."""
    backend = running_backend()
    if backend is None or not backend.offline_cache:
        return compute()
    digest = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode() + Path(source).read_bytes()).hexdigest()
    path = Path(backend.cache_dir) / "taichi_dem" / f"{name}-{digest[:32]}.npz"
    try:
        with np.load(path) as saved:
            return {k: saved[k] for k in saved.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):  # none yet, or damaged
        pass
    arrays = compute()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as tmp:
            np.savez(tmp, **arrays)
        os.replace(tmp.name, path)
    except OSError:  # a read-only cache folder: computed each time, as without a cache
        pass
    return arrays

"""Taichi start-up: arch, precision, threads, offline cache.

`init_backend` is called once per process (the CLI or a test session); it returns a `Backend`
that says what actually runs. Precision modes (README):

- ``f64``: everything in float64 (the reference);
- ``f32``: everything in float32, positions compensated: each position is the unevaluated sum of
  two float32 values, pos + pos_lo (`ParticleState`), carried by an exact two-sum in the drift and
  used as such in the separations, so its resolution does not depend on where the particle is
  (float32 alone resolves 1.2e-4 nm at x = 2000 nm, where a particle at 0.1 m/s did not move);
- ``mixed``: positions and contact/bond history in float64, forces in float32.

Every precision compiles without fast math (strict IEEE arithmetic): fast math would fold the
f32 compensation away, may drop NaN tests (it assumes there are none), and contracts and
reorders operations differently in differently shaped kernels, so the steps fused into one
launch (`fused`) would not equal the step-by-step kernels bit for bit. It bought nothing
measurable on the 20,000-particle film (f64 and mixed, 2 cores, within the host's +-15 % noise).
"""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager, redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import taichi as ti

_GPU_ORDER = ("cuda", "vulkan", "metal")
_active: "Backend | None" = None


class BackendError(RuntimeError):
    """The requested backend cannot run here."""


@dataclass(frozen=True)
class Backend:
    """What `ti.init` gave: arch name, precision mode, float types, threads, cache folder."""

    arch: str
    precision: str
    threads: int
    cache_dir: str
    offline_cache: bool

    @property
    def real(self):
        """Float type of positions and history (f64 unless precision is f32)."""
        return ti.f32 if self.precision == "f32" else ti.f64

    @property
    def compensated(self) -> bool:
        """Positions carried as float32 pairs pos + pos_lo (the f32 mode)."""
        return self.precision == "f32"

    @property
    def force_real(self):
        """Float type of forces and other per-step derived quantities."""
        return ti.f64 if self.precision == "f64" else ti.f32

    def describe(self) -> dict:
        """Plain-data summary for the manifest."""
        return {"arch": self.arch, "precision": self.precision, "threads": self.threads,
                "offline_cache": self.offline_cache, "cache_dir": self.cache_dir,
                "taichi": ".".join(map(str, ti.__version__))}


def available_archs() -> list[str]:
    """Backends usable on this machine, CPU first."""
    found = ["cpu"]
    for name in _GPU_ORDER:
        try:
            with _quiet_stderr():  # Taichi's C++ core reports each missing driver library on fd 2
                supported = ti.lang.misc.is_arch_supported(getattr(ti, name))
        except Exception:  # noqa: BLE001 - a broken driver means "not available"
            continue
        if supported:
            found.append(name)
    return found


@contextmanager
def _quiet_stderr() -> Iterator[None]:
    """File descriptor 2 to /dev/null for the block (messages of compiled code included)."""
    sys.stderr.flush()
    saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def resolve_arch(arch: str) -> str:
    """'gpu' -> the best available GPU backend; a named one must be available."""
    if arch == "cpu":
        return arch
    have = available_archs()
    if arch == "gpu":
        gpus = [a for a in _GPU_ORDER if a in have]
        if not gpus:
            raise BackendError("--arch gpu: no GPU backend (CUDA, Vulkan, Metal) is available on this "
                               "machine; use --arch cpu")
        return gpus[0]
    if arch not in have:
        raise BackendError(f"--arch {arch}: not available on this machine (available: {', '.join(have)})")
    return arch


def default_cache_dir() -> str:
    """Taichi's offline-cache folder unless TI_OFFLINE_CACHE_FILE_PATH says otherwise."""
    return os.environ.get("TI_OFFLINE_CACHE_FILE_PATH",
                          str(Path.home() / ".cache" / "taichi" / "ticache"))


def cache_dir_problem(cache_dir: str | None) -> str | None:
    """Why backend.cache_dir cannot hold Taichi's kernel cache (None if it can): Taichi itself
    fails late and hard on an unusable one."""
    if cache_dir is None:
        return None
    path = Path(cache_dir).expanduser()
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        return f"backend.cache_dir {cache_dir!r}: {existing} is not a folder"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"backend.cache_dir {cache_dir!r}: {existing} is not writable"
    return None


def init_backend(arch: str = "cpu", precision: str = "f64", threads: int = 0,
                 offline_cache: bool = True, cache_dir: str | None = None,
                 debug: bool = False) -> Backend:
    """Initialise Taichi once. A second call with the same settings returns the active backend;
    with other settings it raises (kernels compiled for one backend cannot be reused)."""
    global _active
    wanted = wanted_backend(arch, precision, threads, offline_cache, cache_dir)
    name, n_threads, cache = wanted.arch, wanted.threads, wanted.cache_dir
    if _active is not None:
        if _active != wanted:
            raise BackendError(f"Taichi already runs as {_active}; cannot switch to {wanted} in one process")
        return _active
    kwargs = dict(arch=getattr(ti, name), default_fp=ti.f32 if precision == "f32" else ti.f64,
                  default_ip=ti.i32, offline_cache=offline_cache, offline_cache_file_path=cache,
                  random_seed=0, debug=debug, fast_math=False,
                  # reduced precision narrows f64 intermediates on purpose; Taichi would warn at every one
                  log_level=ti.WARN if precision == "f64" else ti.ERROR)
    if name == "cpu":
        kwargs["cpu_max_num_threads"] = n_threads
    with redirect_stdout(sys.stderr):  # Taichi prints "Starting on arch=...": stdout is the command's output
        ti.init(**kwargs)
    _active = wanted
    return wanted


def wanted_backend(arch: str = "cpu", precision: str = "f64", threads: int = 0, offline_cache: bool = True,
                   cache_dir: str | None = None) -> Backend:
    """The Backend that init_backend with these settings starts (arch resolved, threads counted,
    cache folder chosen); raises BackendError for settings this machine cannot run."""
    if precision not in ("f64", "f32", "mixed"):
        raise BackendError(f"precision {precision!r}: allowed are f64, f32, mixed")
    problem = cache_dir_problem(cache_dir)
    if problem:
        raise BackendError(problem)
    name = resolve_arch(arch)
    n_threads = threads or (os.cpu_count() or 1)
    return Backend(name, precision, n_threads if name == "cpu" else 0, cache_dir or default_cache_dir(), offline_cache)


def running_backend() -> Backend | None:
    """The backend this process started, None before init_backend."""
    return _active


def active_backend() -> Backend:
    """The backend of this process; raises if Taichi was not initialised through init_backend."""
    if _active is None:
        raise BackendError("Taichi is not initialised: call taichi_dem.backend.init_backend first")
    return _active

"""taichi-dem: discrete element simulation of nanoparticle-aggregate films in Taichi.

The Python API (README, "Python"), each a documented package function the CLI wraps:

    import taichi_dem as td
    cfg = td.load_config("run.toml", ["run.seed=2"])   # a frozen Config; ConfigError names bad keys
    folder = td.run(cfg, out="outputs/run")              # the stages, checkpoints and manifest
    snap = td.load_state(folder)                         # a Snapshot (SI arrays) of a file or run folder
    res = td.analysis.analyze(snap, folder / "more", td.analysis.settings(grid_spacing=0.5e-9))  # SI
    td.run_sweep(td.load_sweep("study.toml"), "outputs/study", workers=2)  # points on Dask

Importing the package is cheap: the names above are loaded on first use. The file-format module
(`taichi_dem.snapshot`) needs neither Taichi nor the config; the config imports the contact laws
(`physics/`), which import Taichi (about 0.5 s) but start no Taichi runtime.
"""
import os
from importlib import import_module
from importlib.metadata import PackageNotFoundError, version as _version

# Taichi prints a version banner to stdout when it is imported; stdout is the commands' output
# (`taichi-dem validate` prints TOML there), and the manifest records the version.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "false")

try:
    __version__ = _version("taichi-dem")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

_API = {
    "load_config": ("taichi_dem.config", "load_config"),
    "validate_config": ("taichi_dem.config", "validate_config"),
    "Config": ("taichi_dem.config", "Config"),
    "ConfigError": ("taichi_dem.config", "ConfigError"),
    "init": ("taichi_dem.backend", "init_backend"),
    "run": ("taichi_dem.stages", "run"),
    "load_state": ("taichi_dem.pipeline", "load_state"),
    "save_state": ("taichi_dem.snapshot", "save_snapshot"),
    "Snapshot": ("taichi_dem.snapshot", "Snapshot"),
    "load_sweep": ("taichi_dem.sweep", "load_sweep"),
    "run_sweep": ("taichi_dem.sweep", "run_sweep"),
}
__all__ = [*_API, "analysis", "__version__"]


def __getattr__(name: str):
    """The API's names and the `analysis` subpackage, imported on first use."""
    if name in _API:
        module, attr = _API[name]
        return getattr(import_module(module), attr)
    if name == "analysis":
        return import_module("taichi_dem.analysis")
    raise AttributeError(f"module 'taichi_dem' has no attribute {name!r}")

"""taichi-dem: discrete element simulation of nanoparticle-aggregate films in Taichi.

Importing the package is cheap: Taichi is imported only by the modules that run kernels, so the
file-format module (`taichi_dem.snapshot`) and the config models can be used without it.
"""
from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("taichi-dem")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

"""Analysis of saved states (`taichi_dem.analysis`, installed from the repository's `analysis/`
folder): reads `state.npz` snapshots (taichi_dem.snapshot) and plain arrays, never the DEM
internals. `analyze` runs the whole analysis of a state (the CLI's `analyze`); writers for VTK live
in `taichi_dem.analysis.vtk_io`. `analyze` takes plain settings (`settings(...)`: SI dataclasses,
from a config section or the defaults with fields replaced), never a config section. The
porosity, pore-size and projection kernels need Taichi started (`taichi_dem.init`, or a
`taichi_dem.run` before)."""
from taichi_dem.analysis.report import analyze
from taichi_dem.analysis.settings import Settings, settings

__all__ = ["Settings", "analyze", "settings"]

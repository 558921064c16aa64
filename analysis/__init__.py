"""Analysis of saved states: reads `state.npz` snapshots (taichi_dem.snapshot) and plain arrays,
never the DEM internals. Writers for VTK live in `analysis.vtk_io`."""

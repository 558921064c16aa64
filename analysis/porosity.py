"""Grid porosity of a film (docs/analysis.md).

Porosity = pore points / all points of the evaluation volume: the whole periodic box laterally,
from the substrate (z = 0) to the film height minus a top skin. The film height is a quantile of
the particle tops z + R (0.99 by default, as the film stage reports it), so the few aggregates
sticking out of the surface do not set it. The grid spacing h is the accuracy knob; the grid is
filled chunk by chunk of z-slices (`analysis.voxels`), so memory stays bounded, and the porosity
profile along z comes with it. Lengths in nm.
"""
from dataclasses import dataclass

import numpy as np

from taichi_dem.analysis.voxels import Grid, chunks, solid_chunk
from taichi_dem.measure import film_height
from taichi_dem.snapshot import Snapshot

MAX_CHUNK_POINTS = 64_000_000  # grid points per chunk (one byte each)


@dataclass(frozen=True)
class PorosityResult:
    """Porosity of the evaluation volume, its profile per z-slice (slice centres z, nm) and the
    grid and slab it was measured on."""

    porosity: float
    z: np.ndarray
    profile: np.ndarray
    grid: Grid
    film_height: float
    z_top: float

    def to_dict(self) -> dict:
        return {"porosity": self.porosity, "film_height_m": self.film_height * 1e-9,
                "evaluated_to_m": self.z_top * 1e-9, "grid_points": [self.grid.nx, self.grid.ny, self.grid.nz],
                "grid_spacing_m": [self.grid.hx * 1e-9, self.grid.hy * 1e-9, self.grid.hz * 1e-9]}


def porosity_of_spheres(pos_nm: np.ndarray, radius_nm: np.ndarray, box_xy: tuple[float, float],
                        z_range: tuple[float, float], h: float,
                        max_chunk_points: int = MAX_CHUNK_POINTS) -> tuple[float, np.ndarray, np.ndarray, Grid]:
    """(porosity, slice centres z, porosity per slice, grid) of the slab z_range of a periodic box."""
    grid = Grid.over(box_xy, z_range, h)
    pore = np.zeros(grid.nz, np.int64)
    for k0, k1 in chunks(grid, max_chunk_points):
        solid = solid_chunk(pos_nm, radius_nm, box_xy, grid, k0, k1)
        pore[k0:k1] = grid.points_per_slice - solid.sum(axis=(0, 1), dtype=np.int64)
    z = grid.z0 + (np.arange(grid.nz) + 0.5) * grid.hz
    return float(pore.sum() / (grid.points_per_slice * grid.nz)), z, pore / grid.points_per_slice, grid


def spheres_nm(snap: Snapshot) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """A state's sphere centres and radii and its lateral box, in nm (the unit of the grids)."""
    return snap.pos * 1e9, snap.radius * 1e9, (float(snap.box[0]) * 1e9, float(snap.box[1]) * 1e9)


def evaluation_slab(snap: Snapshot, h: float = 1.0, top_skin: float = 0.0, height_quantile: float = 0.99
                    ) -> tuple[float, float]:
    """(film height, top of the evaluated slab) of a film state (nm): the slab runs from the
    substrate to the film height minus `top_skin` and must hold a grid spacing h."""
    pos, radius, _ = spheres_nm(snap)
    height = film_height(pos, radius, height_quantile)
    z_top = height - top_skin
    if height <= h:
        raise ValueError(f"the film height {height:g} nm is not above the substrate by a grid spacing ({h:g} nm): "
                         "the particles lie on or below z = 0; nothing to analyse")
    if z_top <= h:
        raise ValueError(f"analysis.top_skin = {top_skin:g} nm leaves no evaluation volume below the film height "
                         f"{height:g} nm (grid spacing {h:g} nm); use a smaller top_skin")
    return height, z_top


def film_porosity(snap: Snapshot, h: float = 1.0, top_skin: float = 0.0, height_quantile: float = 0.99,
                  max_chunk_points: int = MAX_CHUNK_POINTS) -> PorosityResult:
    """Porosity of a film state from the substrate to its film height minus `top_skin` (nm), on a
    grid of spacing about h (nm)."""
    height, z_top = evaluation_slab(snap, h, top_skin, height_quantile)
    pos, radius, box = spheres_nm(snap)
    value, z, profile, grid = porosity_of_spheres(pos, radius, box, (0.0, z_top), h,
                                                  max_chunk_points)
    return PorosityResult(value, z, profile, grid, height, z_top)

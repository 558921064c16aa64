"""Spheres onto a grid (docs/analysis.md): a Taichi kernel marks every grid point inside any
sphere, periodic in x and y, in chunks of z-slices so memory stays bounded for any film.

Grid points are voxel centres ((i + 1/2) h_x, (j + 1/2) h_y, z_0 + (k + 1/2) h_z). The lateral
spacings are the requested h adjusted so that a whole number of points spans the periodic box
(h_x = L_x / round(L_x / h)); along z the spacing is h. Lengths in any one unit (nm by convention).
Works on plain arrays (and on states through `analysis.porosity`); the kernel takes ndarrays, so
it compiles once per process whatever the sizes.
"""
from dataclasses import dataclass
from typing import Iterator

import numpy as np
import taichi as ti


@dataclass(frozen=True)
class Grid:
    """Points nx x ny laterally over the box (lx, ly) and nz from z0 upwards, spacings (hx, hy, hz)."""

    nx: int
    ny: int
    nz: int
    hx: float
    hy: float
    hz: float
    z0: float = 0.0

    @classmethod
    def over(cls, box_xy: tuple[float, float], z_range: tuple[float, float], h: float) -> "Grid":
        """The grid of spacing about h over the periodic box and the slab z_range = (z0, z1)."""
        nx, ny = (max(1, round(L / h)) for L in box_xy)
        nz = max(1, int(round((z_range[1] - z_range[0]) / h)))
        return cls(nx, ny, nz, box_xy[0] / nx, box_xy[1] / ny, (z_range[1] - z_range[0]) / nz, z_range[0])

    @property
    def points_per_slice(self) -> int:
        return self.nx * self.ny


@ti.kernel
def _mark(pos: ti.types.ndarray(), radius: ti.types.ndarray(), n: ti.i32, hx: ti.f64, hy: ti.f64, hz: ti.f64,
          z0: ti.f64, box_x: ti.f64, box_y: ti.f64, solid: ti.types.ndarray()):
    """solid[i, j, k] = 1 for every point of the chunk (first slice at z0) inside a sphere."""
    nx, ny, nz = solid.shape[0], solid.shape[1], solid.shape[2]
    for p in range(n):
        x, y, z, r = pos[p, 0], pos[p, 1], pos[p, 2], radius[p]
        i_lo, i_hi = ti.cast(ti.ceil((x - r) / hx - 0.5), ti.i32), ti.cast(ti.floor((x + r) / hx - 0.5), ti.i32)
        j_lo, j_hi = ti.cast(ti.ceil((y - r) / hy - 0.5), ti.i32), ti.cast(ti.floor((y + r) / hy - 0.5), ti.i32)
        k_lo = ti.max(ti.cast(ti.ceil((z - r - z0) / hz - 0.5), ti.i32), 0)
        k_hi = ti.min(ti.cast(ti.floor((z + r - z0) / hz - 0.5), ti.i32), nz - 1)
        for i in range(i_lo, i_hi + 1):
            dx = (i + 0.5) * hx - x
            ii = i % nx
            if ii < 0:
                ii += nx
            for j in range(j_lo, j_hi + 1):
                dy = (j + 0.5) * hy - y
                jj = j % ny
                if jj < 0:
                    jj += ny
                for k in range(k_lo, k_hi + 1):
                    dz = z0 + (k + 0.5) * hz - z
                    if dx * dx + dy * dy + dz * dz <= r * r:
                        solid[ii, jj, k] = ti.cast(1, ti.u8)


def chunks(grid: Grid, max_points: int) -> Iterator[tuple[int, int]]:
    """Slice ranges [k0, k1) of at most max_points grid points each (at least one slice)."""
    per = max(1, max_points // grid.points_per_slice)
    for k0 in range(0, grid.nz, per):
        yield k0, min(grid.nz, k0 + per)


def solid_chunk(pos: np.ndarray, radius: np.ndarray, box_xy: tuple[float, float], grid: Grid, k0: int,
                k1: int) -> np.ndarray:
    """uint8 occupancy (nx, ny, k1 - k0) of the slices k0..k1-1: 1 inside a sphere, 0 pore.
    Lateral positions may lie anywhere (they are wrapped); only spheres reaching the chunk are marked."""
    z_lo, z_hi = grid.z0 + k0 * grid.hz, grid.z0 + k1 * grid.hz
    near = (pos[:, 2] + radius >= z_lo) & (pos[:, 2] - radius <= z_hi)
    p = np.ascontiguousarray(pos[near], dtype=np.float64)
    p[:, :2] -= np.floor(p[:, :2] / np.asarray(box_xy)) * np.asarray(box_xy)
    r = np.ascontiguousarray(radius[near], dtype=np.float64)
    solid = np.zeros((grid.nx, grid.ny, k1 - k0), np.uint8)
    if len(r):
        _mark(p, r, len(r), grid.hx, grid.hy, grid.hz, z_lo, float(box_xy[0]), float(box_xy[1]), solid)
    return solid


def solid_grid(pos: np.ndarray, radius: np.ndarray, box_xy: tuple[float, float], grid: Grid) -> np.ndarray:
    """The whole occupancy grid at once (for grids that fit in memory)."""
    return solid_chunk(pos, radius, box_xy, grid, 0, grid.nz)

"""Pore size distribution (DESIGN.md section 6): for every pore point, the diameter of the largest
sphere that fits in the pore space and covers it (maximal inscribed sphere, "local thickness").

1. Exact Euclidean distance transform of the pore space (scipy), periodic in x and y by wrapped
   padding; the substrate (below z = 0) is solid, the top of the grid is open.
2. Sphere covering in a Taichi kernel: every pore point c is the centre of an inscribed sphere of
   radius r_c = EDT(c); a point takes the largest radius of the spheres that cover it. Centres
   whose sphere lies inside a neighbour's sphere (r_c' >= r_c + |c - c'|) add nothing; on the
   grid that holds only to within a fraction of a spacing, so centres with
   r_c' >= r_c + |c - c'| - SLACK are skipped: only the points near the medial axis stamp, at
   the price of radii at most SLACK grid spacings low (the oracles allow one spacing in diameter).

Radii are in grid spacings; `pore_size_distribution` turns them into diameters (same unit as the
spacing) and number and volume distributions.
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti
from scipy import ndimage

SLACK = 0.5  # grid spacings: a centre within this of a neighbour's sphere is left out (see above)


def distance_to_solid(pore: np.ndarray, periodic_xy: bool = True, solid_below: bool = True) -> np.ndarray:
    """Euclidean distance (grid spacings) from every pore point to the nearest solid point, 0 in
    the solid. pore: bool (nx, ny, nz)."""
    nx, ny, nz = pore.shape
    mx, my = (min(n, max(nx, ny, nz)) if periodic_xy else 0 for n in (nx, ny))
    padded = np.pad(pore, ((mx, mx), (my, my), (0, 0)), mode="wrap") if periodic_xy else pore
    if solid_below:
        padded = np.concatenate([np.zeros((*padded.shape[:2], 1), bool), padded], axis=2)
    if not (~padded).any():
        raise ValueError("the grid holds no solid point: every pore is unbounded")
    dist = ndimage.distance_transform_edt(padded)
    dist = dist[:, :, 1:] if solid_below else dist
    return dist[mx:mx + nx, my:my + ny].astype(np.float32)


@ti.kernel
def _cover(dist: ti.types.ndarray(), out: ti.types.ndarray(), periodic: ti.i32):
    """out[v] = max over pore points c whose sphere (radius dist[c]) covers v of dist[c]."""
    nx, ny, nz = dist.shape[0], dist.shape[1], dist.shape[2]
    for i, j, k in ti.ndrange(nx, ny, nz):
        r = dist[i, j, k]
        medial = r > 0
        for a, b, c in ti.static(ti.ndrange((-1, 2), (-1, 2), (-1, 2))):
            if ti.static(a != 0 or b != 0 or c != 0):
                ii, jj, kk = i + a, j + b, k + c
                if periodic:
                    ii, jj = (ii + nx) % nx, (jj + ny) % ny
                if 0 <= ii < nx and 0 <= jj < ny and 0 <= kk < nz:
                    if dist[ii, jj, kk] >= r + ti.static(math.sqrt(a * a + b * b + c * c)) - SLACK:
                        medial = False
        if medial:
            reach = ti.cast(ti.ceil(r), ti.i32)
            for a in range(-reach, reach + 1):
                for b in range(-reach, reach + 1):
                    for c in range(-reach, reach + 1):
                        if a * a + b * b + c * c < r * r:
                            ii, jj, kk = i + a, j + b, k + c
                            if periodic:
                                ii, jj = (ii % nx + nx) % nx, (jj % ny + ny) % ny
                            if 0 <= ii < nx and 0 <= jj < ny and 0 <= kk < nz:
                                ti.atomic_max(out[ii, jj, kk], r)


def local_thickness(pore: np.ndarray, periodic_xy: bool = True, solid_below: bool = True) -> np.ndarray:
    """Radius (grid spacings) of the largest inscribed sphere covering each pore point, 0 in the
    solid. pore: bool (nx, ny, nz)."""
    dist = np.ascontiguousarray(distance_to_solid(pore, periodic_xy, solid_below))
    out = np.zeros_like(dist)
    _cover(dist, out, int(periodic_xy))
    return out


@dataclass(frozen=True)
class PoreSizes:
    """Pore diameters: bin edges (log-spaced), the fraction of pore points per bin (number
    distribution of the points), the volume distribution dV/dlog10 d (fraction of the pore volume
    per decade), its mode, and the median and mean diameter over the pore points."""

    edges: np.ndarray
    number: np.ndarray
    volume_density: np.ndarray
    mode: float
    median: float
    mean: float

    def to_dict(self) -> dict:
        return {"diameter_mode_m": self.mode * 1e-9, "diameter_median_m": self.median * 1e-9,
                "diameter_mean_m": self.mean * 1e-9, "definition": "diameter of the largest sphere in the pore "
                "space covering each pore point; mode and median by pore volume"}


def pore_size_distribution(radius: np.ndarray, h: float, bins: int = 40) -> PoreSizes:
    """Distributions of the local-thickness diameters 2 r h of the pore points (radius > 0)."""
    d = 2.0 * radius[radius > 0].astype(np.float64) * h
    if not len(d):
        raise ValueError("no pore points: the grid is solid")
    edges = np.geomspace(max(d.min() * 0.999, 1e-12), d.max() * 1.001, bins + 1)
    counts = np.histogram(d, edges)[0]
    # every pore point is one grid volume, so its count is its volume
    number = counts / counts.sum()  # fraction of the pore points per bin
    volume_density = number / np.diff(np.log10(edges))  # every point is one grid volume
    k = int(np.argmax(volume_density))
    return PoreSizes(edges, number, volume_density, float(np.sqrt(edges[k] * edges[k + 1])),
                     float(np.median(d)), float(d.mean()))

"""Local thickness of grids too large to hold (docs/analysis.md): the pore grid streamed along z,
point for point the result of `analysis.pores.cover` on the whole grid.

R(k): a bound of the distance to the solid over slice k (grid spacings; `radius_bound`, from a
coarse grid). Two passes run interleaved, slab by slab of T slices from the substrate up:

1. Ridge. A ring of pore slices, a bit a point (`analysis.distance.PoreRing`), reaches the slab's
   largest R past it; the slab's squared distances come from it and from the 1D distances below,
   carried from slab to slab. They are exact, as a distance up to R comes from solid within R,
   and are checked against R(k)^2 (a wrong bound shows: the distances never come out too small).
   With one slice more on each side, so that every point of the slab has its 26 neighbours, the
   slab's ridge balls and their useful boxes follow (`analysis.pores.ridge_by_level`), kept with
   the slices their boxes reach (22 bytes a ball).
2. Covering. A chunk of T slices waits for the ridge of every slice whose R reaches down into it,
   so no ball not yet found can reach it: every kept ball whose slices meet the chunk, sorted by
   level (`_place_near`), covers the chunk's pore points (`analysis.pores.cover_levels`), so each
   point takes the largest ball whose box holds it, as on the whole grid. Balls that reach no
   higher chunk are then dropped.

Memory: about 10 bytes a point of T slices (the slab's distances, the chunk's thickness and pore
flags, the chunk's balls), and the kept balls: those of the slices within R above the chunk (on
the thesis film at 1 nm, 10-14 % of the pore points are ridge balls).
"""
import math
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np
import taichi as ti

from taichi_dem.analysis.distance import UNREACHED, PoreRing, pore_flags, squared_distance
from taichi_dem.analysis.pages import small_pages
from taichi_dem.analysis.pores import FIELD, containing_ball, cover_counts, cover_levels, reach_of, ridge_by_level

PoreSlab = Callable[[int, int], np.ndarray]  # (a, b) -> bool pore flags of the slices a..b-1 (nx, ny, b - a)


@dataclass
class _Balls:
    """Ridge balls of one slab: packed centres (k: the grid's slice), squared radii, useful boxes
    (`analysis.pores._sort_ridge`) and the slices lo..hi their boxes reach."""

    centres: np.ndarray
    s: np.ndarray
    box: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    def take(self, keep: np.ndarray) -> "_Balls":
        return _Balls(*(a[keep] for a in (self.centres, self.s, self.box, self.lo, self.hi)))


def _slab_balls(d2: np.ndarray, a: int, c0: int, c1: int, periodic: int, smin: np.ndarray) -> _Balls:
    """The ridge balls centred in the slices c0..c1-1 of the grid, from the squared distances d2 of
    its slices a.. (one more on each side of c0..c1 where the grid has them)."""
    levels, starts, ends, centres, box = ridge_by_level(d2.reshape(-1), d2.shape, periodic, smin)
    s = np.repeat(levels.astype(np.int32), ends - starts)
    k = (centres & FIELD).astype(np.int32) + a
    keep = (k >= c0) & (k < c1)
    centres, s, box, k = centres[keep] + a, s[keep], box[keep], k[keep]
    reach = reach_of(s)  # the largest |u_z| of the ball
    below, above = (np.where(box[:, q] <= 0, box[:, q], reach) for q in (4, 5))  # faces -z, +z
    z = np.int16 if k.size and k.max() + reach.max() < 2**15 else np.int32  # 22 bytes a ball, or 26
    return _Balls(centres, s, box, (k - below).astype(z), (k + above).astype(z))


def radius_bound(pore_slab: PoreSlab, shape: tuple[int, int, int], max_points: int, periodic_xy: bool,
                 solid_below: bool) -> np.ndarray:
    """Upper bounds of the distance to the solid (grid spacings) over each slice (int64, nz), from
    a coarse grid of b^3 blocks (at most max_points / 4 of them), a block solid where it holds a
    solid point: a pore point lies at most sqrt(3) (b - 1) / 2 from its block's centre, as does
    the solid point of the nearest solid block from that block's centre, and block centres lie at
    most b times their coarse distance dc apart, so the distance is at most b dc + sqrt(3) (b - 1)."""
    nx, ny, nz = shape
    b = 2
    while math.ceil(nx / b) * math.ceil(ny / b) * math.ceil(nz / b) > max(max_points // 4, 1):
        b += 1
    per = max(1, max_points // (4 * nx * ny * b)) * b  # fine slices a read (a multiple of b)
    cx, cy = -(-nx // b), -(-ny // b)
    coarse = np.empty((cx, cy, -(-nz // b)), bool)
    for a in range(0, nz, per):
        part = np.pad(pore_slab(a, min(nz, a + per)), ((0, cx * b - nx), (0, cy * b - ny), (0, 0)),
                      constant_values=True)
        m = -(-part.shape[2] // b)
        part = np.pad(part, ((0, 0), (0, 0), (0, m * b - part.shape[2])), constant_values=True)
        part = part.reshape(cx * b, cy * b, m, b).all(3).reshape(cx, b, cy * b, m).all(1)
        coarse[:, :, a // b:a // b + m] = part.reshape(cx, cy, b, m).all(2)
    dc = np.sqrt(squared_distance(coarse, periodic_xy, solid_below).max(axis=(0, 1)))  # per coarse slice
    return np.ceil(b * dc + math.sqrt(3.0) * (b - 1)).astype(np.int64)[np.arange(nz) // b] + 1


def streamed_thickness(pore_slab: PoreSlab, shape: tuple[int, int, int], slices: int, periodic_xy: bool = True,
                       solid_below: bool = True,
                       reach: int | np.ndarray | None = None) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """(k0, k1, squared local thickness (int32) of the slices k0..k1-1, their pore points per
    squared thickness), chunks of `slices` slices from the bottom, of a grid of `shape` whose pore
    flags `pore_slab(a, b)` gives slab by slab. reach: bounds of the distance to the solid over
    each slice, or over all (grid spacings; `radius_bound` by default). A slab looks as far
    ahead as its slices' bounds, and a chunk waits for the ridge of every slice whose bound
    reaches down into it."""
    nx, ny, nz = shape
    if nx * ny * slices >= 2**31 or max(shape) > FIELD:
        raise ValueError(f"chunks of {slices} slices of {nx} x {ny} points: at most 2^31 points and {FIELD} "
                         "along an axis are supported")
    if reach is None:
        reach = radius_bound(pore_slab, shape, nx * ny * slices, periodic_xy, solid_below)
    bound = np.minimum(np.broadcast_to(np.asarray(reach, np.int64), (nz,)), nz)
    largest, periodic = int(bound.max()), int(periodic_xy)
    s_cap = largest * largest
    smin = containing_ball(s_cap)
    ring = PoreRing(nx, ny, slices + 2 + largest)
    reaches_down = np.arange(nz) - bound + 1  # the lowest slice a ball centred in each slice can reach
    gap = np.full(nx * ny, 0 if solid_below else UNREACHED, np.int32)
    loaded, done, kept = 0, 0, []
    for c0 in range(0, nz, slices):
        c1 = min(nz, c0 + slices)
        a, b = max(c0 - 1, 0), min(c1 + 1, nz)
        top = min(b + int(bound[a:b].max()), nz)
        for z in range(loaded, top, slices):  # the ring holds a..top-1
            ring.store(z, pore_slab(z, min(top, z + slices)))
        loaded = max(loaded, top)
        d2 = ring.squared_distance(a, b - a, top - a, gap, c1 - 2 - a, periodic_xy)
        beyond = np.flatnonzero(d2.max(axis=(0, 1)) > bound[a:b] ** 2)
        if beyond.size:
            raise ValueError(f"slice {a + beyond[0]} holds pores of more than {bound[a + beyond[0]]} grid spacings "
                             "in radius, beyond the bound it was streamed with")
        balls = _slab_balls(d2, a, c0, c1, periodic, smin)
        del d2
        if balls.s.size:
            kept.append(balls)
        while done < nz and (c1 == nz or c1 > np.flatnonzero(reaches_down < min(nz, done + slices)).max()):
            z0, z1 = done, min(nz, done + slices)
            yield z0, z1, *_cover_chunk(pore_slab(z0, z1), z0, kept, periodic, s_cap)
            kept = [balls if balls.hi.min() >= z1 else balls.take(balls.hi >= z1) for balls in kept
                    if balls.hi.size and balls.hi.max() >= z1]  # what reaches no higher chunk goes
            done = z1


@ti.kernel
def _count_near(s: ti.types.ndarray(), lo: ti.types.ndarray(), hi: ti.types.ndarray(), z0: ti.i32, z1: ti.i32,
                per_level: ti.types.ndarray()):
    """per_level[s] += the balls of squared radius s whose slices lo..hi meet z0..z1-1."""
    for t in range(s.shape[0]):
        if lo[t] < z1 and hi[t] >= z0:
            ti.atomic_add(per_level[s[t]], 1)


@ti.kernel
def _place_near(s: ti.types.ndarray(), lo: ti.types.ndarray(), hi: ti.types.ndarray(), centres: ti.types.ndarray(),
                box: ti.types.ndarray(), z0: ti.i32, z1: ti.i32, slot: ti.types.ndarray(),
                out_centres: ti.types.ndarray(), out_box: ti.types.ndarray()):
    """The balls `_count_near` counts, each at the next place slot[s] of its level, in their order
    (one thread: deterministic)."""
    ti.loop_config(serialize=True)
    for t in range(s.shape[0]):
        if lo[t] < z1 and hi[t] >= z0:
            p = slot[s[t]]
            slot[s[t]] = p + 1
            out_centres[p] = centres[t]
            for q in ti.static(range(6)):
                out_box[p, q] = box[t, q]


@small_pages()
def _cover_chunk(pore: np.ndarray, z0: int, kept: list[_Balls], periodic: int,
                 s_cap: int) -> tuple[np.ndarray, np.ndarray]:
    """Squared local thickness of the slices z0.. (pore flags `pore`) from the kept balls whose
    z-range meets them, sorted by level, and its points per squared thickness."""
    z1 = z0 + pore.shape[2]
    per_level = np.zeros(s_cap + 1, np.int64)
    for balls in kept:
        _count_near(balls.s, balls.lo, balls.hi, z0, z1, per_level)
    levels = np.flatnonzero(per_level)[::-1]
    ends = np.cumsum(per_level[levels])
    starts = ends - per_level[levels]
    slot = np.zeros_like(per_level)
    slot[levels] = starts
    n = int(ends[-1]) if len(ends) else 0
    centres, box = np.empty(n, np.int64), np.empty((n, 6), np.int8)
    for balls in kept:
        _place_near(balls.s, balls.lo, balls.hi, balls.centres, balls.box, z0, z1, slot, centres, box)
    thickness = np.zeros(pore.shape, np.int32)
    counts = cover_levels(thickness.reshape(-1), pore_flags(pore), pore.shape, periodic, levels, starts, ends,
                          centres, box, s_cap, z0)
    return thickness, counts


def thickness_chunks(pore_slab: PoreSlab, shape: tuple[int, int, int], max_points: int, periodic_xy: bool = True,
                     solid_below: bool = True) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
    """(k0, k1, squared local thickness of the slices k0..k1-1, their pore points per squared
    thickness) over a grid of `shape` whose pore
    space `pore_slab(a, b)` (bool, nx x ny x (b - a)) gives slab by slab, in chunks of at most
    `max_points` grid points: a grid that fits comes whole, a larger one streamed
    (`streamed_thickness`), with the same result."""
    slices = max(1, max_points // (shape[0] * shape[1]))
    if shape[2] <= slices:
        yield 0, shape[2], *cover_counts(squared_distance(pore_slab(0, shape[2]), periodic_xy, solid_below),
                                         periodic_xy, overwrite=True)
        return
    yield from streamed_thickness(pore_slab, shape, slices, periodic_xy, solid_below)

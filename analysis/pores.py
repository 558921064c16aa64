"""Pore size distribution (docs/analysis.md): for every pore point, the diameter of the largest
sphere that fits in the pore space and covers it (maximal inscribed sphere, "local thickness",
Hildebrand and Ruegsegger, J. Microsc. 185, 1997).

Exact on the grid. A pore point c is the centre of the lattice ball {v : |v - c|^2 < s(c)}, s(c)
its squared distance to the solid (`analysis.distance`, an integer); the local thickness of v is
the largest s(c) over the balls that hold v. Three Taichi passes:

1. Ridge: a centre whose ball lies inside a neighbour's ball (of the 26) adds nothing. The test is
   exact on the lattice: `containing_ball` tabulates, for every s and neighbour offset, the least
   s' whose lattice ball about the neighbour holds the lattice ball of s. Each ball need only
   cover what its face neighbours of at least its distance leave to it: a half-space per such
   neighbour, so a box of offsets (`_bound`, with the argument that this stays exact); a centre
   whose box holds no point of its ball is dropped too (37 % of the ridge on the benchmark's
   sphere packing).
2. Levels: the ridge centres sorted by s, largest first (a counting sort with counts per run of
   (i, j) columns, parallel and deterministic), with their boxes. Within one level every ball
   has the same value, so a point takes the first value it gets and keeps it. On a sphere
   packing the boxes hold a tenth of the balls' volume.
3. Covering, level by level (eight levels a launch): the grid is cut in blocks of 4^3 points,
   each with a 64-bit mask of its uncovered points, and a bit per block (in words along z for
   every block column) says whether any of them is left. A ball visits the rows of blocks in
   its footprint within its box, skips the rows whose blocks in its z-range are all covered,
   and ANDs the ball's mask of a block (a table per level where the level has many centres,
   computed on the spot otherwise) with the uncovered mask: the bits it clears are the points
   it covers.

Memory: the squared distances (int32) become the thickness in place; the ridge costs 14 bytes a
centre (a sixth of the pore points on a sphere packing), the masks 1/8 byte a point.
Radii are in grid spacings; `pore_size_distribution` turns them into diameters (same unit as the
spacing) and pore-volume distributions. Periodic in x and y like the distance transform.
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from taichi_dem.analysis.distance import spread, squared_distance, worker_runs
from taichi_dem.analysis.pages import small_pages

BLOCK = 4  # points per block edge: 4^3 = 64 bits of a mask word
FIELD = (1 << 21) - 1  # a centre packs its i, j, k in 21 bits each
_GROUP = 8  # levels per launch of the covering (a launch costs about 0.3 ms of Python)
_NEIGHBOURS = sorted(((a, b, c) for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1) if a or b or c),
                     key=lambda o: abs(o[0]) + abs(o[1]) + abs(o[2]))  # faces first: they prune most
_FACE_SLOT = [2 * (abs(b) + 2 * abs(c)) + (a + b + c + 1) // 2 for a, b, c in _NEIGHBOURS[:6]]  # -x, +x, -y, ...


def containing_ball(s_max: int) -> np.ndarray:
    """smin[t - 1, s] (s = 0..s_max): the least squared radius s' such that the lattice ball
    {|v - delta|^2 < s'} holds the lattice ball {|v|^2 < s}, for a neighbour offset delta with t
    unit components. smin = 1 + max over the ball of |v - delta|^2; by symmetry the maximum is
    taken in the octant v0 >= v1 >= v2 >= 0 with delta on the largest components of v: a running
    maximum over the octant's points in order of |v|^2."""
    edge = math.isqrt(max(s_max, 1)) + 1
    g = np.arange(edge + 1, dtype=np.int64)
    a, b, c = np.meshgrid(g, g, g, indexing="ij", sparse=True)
    inside = (a >= b) & (b >= c) & (a * a + b * b + c * c < s_max)
    v = np.stack([np.broadcast_to(x, inside.shape)[inside] for x in (a, b, c)], 1)
    n2 = (v**2).sum(1)
    order = np.argsort(n2, kind="stable")
    v, n2 = v[order], n2[order]
    last = np.searchsorted(n2, np.arange(s_max + 1)) - 1  # the last point with |v|^2 < s
    smin = np.empty((3, s_max + 1), np.int32)
    for t in (1, 2, 3):
        far = np.maximum.accumulate(n2 + (2 * v[:, :t] + 1).sum(1))  # |v + delta|^2
        smin[t - 1] = np.where(last >= 0, far[np.maximum(last, 0)], 0) + 1
    return smin


@ti.func
def _neighbour(d: ti.template(), f: ti.i32, i: ti.i32, j: ti.i32, k: ti.i32, a: ti.template(), b: ti.template(),
               c: ti.template(), nx: ti.i32, ny: ti.i32, nz: ti.i32, periodic: ti.i32, inner: ti.i32) -> ti.i32:
    """|d| at the neighbour (i + a, j + b, k + c) of the point of flat index f = (i ny + j) nz + k
    (wrapped in x and y when periodic; inner: no wrap or clip needed), -1 outside the grid."""
    g = f + (a * ny + b) * nz + c
    inside = True
    if not inner:
        ii, jj, kk = i + a, j + b, k + c
        if periodic:
            ii, jj = (ii + nx) % nx, (jj + ny) % ny
        inside = 0 <= ii < nx and 0 <= jj < ny and 0 <= kk < nz
        g = (ii * ny + jj) * nz + kk
    value = -1
    if inside:
        value = ti.abs(d[g])
    return value


@ti.func
def _bound(s: ti.i32, sm: ti.i32) -> ti.i32:
    """The bound b on u.e (u = v - c, e a unit axis vector) beyond which the ball B(c) of squared
    radius s covers nothing first, from the face neighbour m = c + e of squared distance sm when
    sm >= s: a point v of B(c) with 2 u.e > s - sm lies in B(m) (|v - m|^2 = |u|^2 - 2 u.e + 1 <
    sm), so b = floor((s - sm) / 2); no bound (32767) otherwise. The six faces make the useful
    box of c. Exact: from any ball holding v whose box leaves v out, step to that neighbour; s
    grows, or stays and the distance to v shrinks, so the steps end at a ball (a ridge ball, as a
    ball inside a neighbour's is inside a larger one) whose box holds v, and the largest value
    reaches v first."""
    return ti.select(sm >= s, (s - sm) >> 1, 32767)  # >> 1: floor halving (s - sm <= 0); no branch


@ti.func
def _on_ridge(d: ti.template(), f: ti.i32, i: ti.i32, j: ti.i32, k: ti.i32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
              periodic: ti.i32, smin: ti.template()) -> ti.i32:
    """1 at a pore point (flat index f = (i ny + j) nz + k) whose ball no neighbour's ball holds
    and whose useful box (`_bound`) holds a point of its ball (d: squared distances, negative at
    the ridge points found so far). The box's point nearest the centre is |u_a| = the distance of
    [lo_a, hi_a] from 0 on each axis; where it lies outside the ball, the ball covers nothing
    first, and the argument of `_bound` ends at a ball whose box holds the point. The faces
    come first (they give the box and prune most), the 20 edge and corner neighbours last."""
    s = ti.abs(d[f])
    keep = 0
    if s > 0:
        keep = 1
        inner = 0 < i < nx - 1 and 0 < j < ny - 1 and 0 < k < nz - 1
        least = ti.Vector([smin[0, s], smin[1, s], smin[2, s]])
        face = ti.Vector([0, 0, 0, 0, 0, 0])  # |d| at -x, +x, -y, +y, -z, +z (-1 outside)
        for q in ti.static(range(6)):  # all six, then one test (fewer branches the CPU cannot foresee)
            a, b, c = ti.static(_NEIGHBOURS[q])
            face[ti.static(_FACE_SLOT[q])] = _neighbour(d, f, i, j, k, a, b, c, nx, ny, nz, periodic, inner)
        if face.max() >= least[0]:
            keep = 0
        if keep:  # the box lo_a <= u_a <= hi_a (+-32767: unbounded) must hold a point of the ball
            near, empty = ti.cast(0, ti.i64), False
            for axis in ti.static(range(3)):
                lo, hi = -_bound(s, face[2 * axis]), _bound(s, face[2 * axis + 1])
                empty |= lo > hi
                gap = ti.cast(ti.max(ti.max(lo, -hi), 0), ti.i64)  # |u_a| of the box point nearest the centre
                near += gap * gap
            if empty or near >= s:
                keep = 0
        for q in ti.static(range(6, len(_NEIGHBOURS))):
            a, b, c = ti.static(_NEIGHBOURS[q])
            if keep:
                if _neighbour(d, f, i, j, k, a, b, c, nx, ny, nz, periodic, inner) >= \
                        least[ti.static(abs(a) + abs(b) + abs(c) - 1)]:
                    keep = 0
    return keep


@ti.kernel
def _ridge(d: ti.types.ndarray(), nx: ti.i32, ny: ti.i32, nz: ti.i32, periodic: ti.i32, smin: ti.types.ndarray(),
           count: ti.types.ndarray(), every: ti.i32):
    """Marks the ridge points (`_on_ridge`) by negating their squared distances s (so no grid of
    flags is needed; every reader takes |d|); count[p, s]: the ridge points of
    squared distance s in run p of the P = count.shape[0] runs of (i, j) columns. Grids are flat
    (C order) in the kernels: Taichi's multi-index costs more than the work here."""
    runs, columns = count.shape[0], ti.cast(nx, ti.i64) * ny
    for it in range(runs * every):
        if it % every == 0:  # run p (`analysis.distance.spread`)
            p = it // every
            for column in range(ti.cast(p * columns // runs, ti.i32), ti.cast((p + 1) * columns // runs, ti.i32)):
                i, j = column // ny, column % ny
                base = column * nz
                for k in range(nz):
                    if _on_ridge(d, base + k, i, j, k, nx, ny, nz, periodic, smin):
                        s = d[base + k]
                        d[base + k] = -s
                        count[p, s] = count[p, s] + 1  # run p is this thread's


@ti.kernel
def _sort_ridge(d: ti.types.ndarray(), nx: ti.i32, ny: ti.i32, nz: ti.i32, periodic: ti.i32, slot: ti.types.ndarray(),
                centres: ti.types.ndarray(), box: ti.types.ndarray(), every: ti.i32):
    """A counting sort of the ridge by level (slot[p, s]: the first place of run p's points of
    level s), each level in grid order, with centres packed as (i << 42) | (j << 21) | k, and the
    useful box of each centre: box[t, q] for the faces -x, +x, -y, +y, -z, +z, the bound b on
    u.e outside which its ball covers nothing first (`_bound`), at least -127, or 127 for
    none. Deterministic: each run writes its own places in grid order."""
    runs, columns = slot.shape[0], ti.cast(nx, ti.i64) * ny
    for it in range(runs * every):
        if it % every == 0:  # run p (`analysis.distance.spread`)
            p = it // every
            for column in range(ti.cast(p * columns // runs, ti.i32), ti.cast((p + 1) * columns // runs, ti.i32)):
                i, j = column // ny, column % ny
                for k in range(nz):
                    f = column * nz + k
                    if d[f] < 0:  # a ridge point (`_ridge`)
                        s = -d[f]
                        t = slot[p, s]
                        slot[p, s] = t + 1
                        centres[t] = (ti.cast(i, ti.i64) << 42) | (ti.cast(j, ti.i64) << 21) | k
                        inner = 0 < i < nx - 1 and 0 < j < ny - 1 and 0 < k < nz - 1
                        for q in ti.static(range(6)):
                            a, b, c = ti.static(_NEIGHBOURS[q])
                            bound = _bound(s, _neighbour(d, f, i, j, k, a, b, c, nx, ny, nz, periodic, inner))
                            box[t, ti.static(_FACE_SLOT[q])] = \
                                ti.cast(ti.max(bound, -127) if bound <= 0 else 127, ti.i8)  # -127: looser


@ti.kernel
def _uncovered(d: ti.types.ndarray(), nx: ti.i32, ny: ti.i32, nz: ti.i32, mask: ti.types.ndarray(),
               column: ti.types.ndarray()):
    """mask[(bx nby + by) nbz + bz], bit 16 qx + 4 qy + qz: pore point (4 bx + qx, ...) of block
    (bx, by, bz); column[(bx nby + by) nw + w], bit q: block (bx, by, 64 w + q) has a pore point."""
    nbx, nby, nbz = (nx + BLOCK - 1) // BLOCK, (ny + BLOCK - 1) // BLOCK, (nz + BLOCK - 1) // BLOCK
    nw = (nbz + 63) // 64
    for bx, by in ti.ndrange(nbx, nby):
        for w in range(nw):
            word = ti.cast(0, ti.i64)
            for q in range(64):
                bz = 64 * w + q
                if bz < nbz:
                    m = ti.cast(0, ti.i64)
                    for bit in range(64):
                        x, y, z = BLOCK * bx + (bit >> 4), BLOCK * by + ((bit >> 2) & 3), BLOCK * bz + (bit & 3)
                        if x < nx and y < ny and z < nz:
                            if d[(x * ny + y) * nz + z] != 0:
                                m |= ti.cast(1, ti.i64) << bit
                    mask[(bx * nby + by) * nbz + bz] = m
                    if m != 0:
                        word |= ti.cast(1, ti.i64) << q
            column[(bx * nby + by) * nw + w] = word


@ti.func
def _ball_in_block(s: ti.i32, ox: ti.i32, oy: ti.i32, oz: ti.i32, root: ti.template()) -> ti.i64:
    """Bits (16 qx + 4 qy + qz) of the block points o + q (relative to the centre) in the ball
    |v|^2 < s; root[D] = isqrt(D - 1), the largest |z| with z^2 < D."""
    m = ti.cast(0, ti.i64)
    fx, fy, fz = ti.max(ti.abs(ox), ti.abs(ox + 3)), ti.max(ti.abs(oy), ti.abs(oy + 3)), ti.max(ti.abs(oz), ti.abs(oz + 3))
    if fx * fx + fy * fy + fz * fz < s:
        m = ti.cast(-1, ti.i64)  # the whole block
    else:
        for col in range(16):
            x, y = ox + (col >> 2), oy + (col & 3)
            room = s - x * x - y * y
            if room > 0:
                reach = root[room]
                lo, hi = ti.max(-reach - oz, 0), ti.min(reach - oz, 3)
                if lo <= hi:
                    m |= ti.cast(((1 << (hi - lo + 1)) - 1) << lo, ti.i64) << (4 * col)
    return m


@ti.kernel
def _level_tables(info: ti.types.ndarray(), root: ti.types.ndarray(), table: ti.types.ndarray()):
    """For each level g of a group (`_cover_levels`) with a table (info[g, 4] = its offset >= 0):
    table[offset + (p w + q) w + r] (w = 2 reach + 4) = `_ball_in_block(s, p - reach - 3, ...)`
    for the blocks a ball of squared radius s (largest offset reach) can touch."""
    for g in ti.static(range(_GROUP)):
        s, reach, offset = info[g, 0], info[g, 3], info[g, 4]
        w = 2 * reach + 4 if offset >= 0 else 0
        for p, q, r in ti.ndrange(w, w, w):
            table[offset + (p * w + q) * w + r] = _ball_in_block(s, p - reach - 3, q - reach - 3, r - reach - 3, root)


@ti.func
def _piece(x0: ti.i32, x_end: ti.i32, n: ti.i32, periodic: ti.i32):
    """The run [x0, x1) of unwrapped coordinates that lies in one block: x1, the wrapped x0 and
    the block index."""
    xx = x0
    if periodic and (x0 < 0 or x0 >= n):  # a division only where it wraps
        xx = (x0 % n + n) % n
    length = ti.min(ti.min((xx // BLOCK + 1) * BLOCK, n) - xx, x_end - x0)
    return x0 + length, xx, xx // BLOCK


@ti.func
def _extent(c: ti.i32, r: ti.i32, lo: ti.i32, hi: ti.i32, n: ti.i32, periodic: ti.i32):
    """The unwrapped coordinates c + max(-r, lo) .. c + min(r, hi) (end exclusive), clipped to the
    grid unless periodic."""
    x0, x1 = c + ti.max(-r, lo), c + ti.min(r, hi) + 1
    if not periodic:
        x0, x1 = ti.max(x0, 0), ti.min(x1, n)
    return x0, x1


@ti.func
def _gap(x0: ti.i32, x1: ti.i32, c: ti.i32) -> ti.i32:
    """Distance from c to the nearest of the points x0 .. x1 - 1 (0 when c is among them)."""
    return ti.max(ti.max(x0 - c, c - (x1 - 1)), 0)


@ti.func
def _limit(b: ti.i8, reach: ti.i32) -> ti.i32:
    """A stored face bound b (`_sort_ridge`) as a limit on u.e: b, or the reach where there is none."""
    limit = reach
    if b <= 0:
        limit = ti.cast(b, ti.i32)
    return limit


@ti.func
def _span(lo: ti.i32, hi: ti.i32) -> ti.i64:
    """Bits lo..hi of a 64-bit word."""
    span = ti.cast(-1, ti.i64)
    if hi - lo < 63:
        span = ((ti.cast(1, ti.i64) << (hi - lo + 1)) - 1) << lo
    return span


@ti.func
def _cover_ball(t: ti.i32, s: ti.i32, reach: ti.i32, offset: ti.i32, centres: ti.template(), box: ti.template(),
                nx: ti.i32, ny: ti.i32, nz: ti.i32, k0: ti.i32, periodic: ti.i32, thickness: ti.template(),
                mask: ti.template(), column: ti.template(), root: ti.template(), table: ti.template(),
                counts: ti.template()):
    """The ball of squared radius s about centres[t] (packed i, j, k; k - k0 on this grid, which
    may lie outside it), within its useful box, sets thickness = s on the points it covers first
    (flat grids as in `_uncovered`) and adds their number to counts[s]. Block masks of the ball
    from the level's table at `offset`, or worked out (offset < 0)."""
    nby, nbz = (ny + BLOCK - 1) // BLOCK, (nz + BLOCK - 1) // BLOCK
    nw = (nbz + 63) // 64
    w_table = 2 * reach + 4
    packed = centres[t]
    i, j = ti.cast(packed >> 42, ti.i32), ti.cast((packed >> 21) & FIELD, ti.i32)
    k = ti.cast(packed & FIELD, ti.i32) - k0
    lim = ti.Vector([_limit(box[t, q], reach) for q in ti.static(range(6))])  # read once: no reloads in the rows
    covered = ti.cast(0, ti.i64)
    x0, xe = _extent(i, reach, -lim[0], lim[1], nx, periodic)
    while x0 < xe:
        x1, xw, bx = _piece(x0, xe, nx, periodic)
        ox = x0 - xw % BLOCK - i  # the block's first point relative to the centre
        gx = _gap(x0, x1, i)
        y0, ye = _extent(j, root[s - gx * gx], -lim[2], lim[3], ny, periodic)
        while y0 < ye:
            y1, yw, by = _piece(y0, ye, ny, periodic)
            oy = y0 - yw % BLOCK - j
            gy = _gap(y0, y1, j)
            rz = root[s - gx * gx - gy * gy]
            z_lo = ti.max(k + ti.max(-rz, -lim[4]), 0)
            z_hi = ti.min(k + ti.min(rz, lim[5]), nz - 1)
            bz_lo, bz_hi = z_lo // BLOCK, z_hi // BLOCK
            row = bx * nby + by
            for w in range(bz_lo // 64, bz_hi // 64 + 1 if z_lo <= z_hi else 0):
                word = column[row * nw + w] & _span(ti.max(bz_lo - 64 * w, 0), ti.min(bz_hi - 64 * w, 63))
                while word != 0:
                    low = word & (-word)
                    word ^= low
                    bz = 64 * w + 63 - ti.math.clz(low)
                    inside = ti.cast(0, ti.i64)
                    if offset >= 0:
                        inside = table[offset + ((ox + reach + 3) * w_table + oy + reach + 3) * w_table
                                       + BLOCK * bz - k + reach + 3]
                    else:
                        inside = _ball_in_block(s, ox, oy, BLOCK * bz - k, root)
                    b = row * nbz + bz
                    new = mask[b] & inside
                    if new != 0:
                        old = ti.atomic_and(mask[b], ~new)
                        mine = old & new  # the points this ball covers first
                        if mine != 0 and (old & ~new) == 0:
                            ti.atomic_and(column[row * nw + w], ~low)  # the block is done
                        covered += ti.math.popcnt(mine)
                        first = ((BLOCK * bx * ny) + BLOCK * by) * nz + BLOCK * bz
                        while mine != 0:
                            bit = mine & (-mine)
                            mine ^= bit
                            q = 63 - ti.math.clz(bit)
                            thickness[first + ((q >> 4) * ny + ((q >> 2) & 3)) * nz + (q & 3)] = s
            y0 = y1
        x0 = x1
    if covered > 0:
        ti.atomic_add(counts[s], covered)


@ti.kernel
def _cover_levels(info: ti.types.ndarray(), centres: ti.types.ndarray(), box: ti.types.ndarray(), nx: ti.i32,
                  ny: ti.i32, nz: ti.i32, k0: ti.i32, periodic: ti.i32, thickness: ti.types.ndarray(),
                  mask: ti.types.ndarray(), column: ti.types.ndarray(), root: ti.types.ndarray(),
                  table: ti.types.ndarray(), counts: ti.types.ndarray()):
    """A group of levels, largest first, one parallel loop each (so one level ends before the next
    begins), in one launch: info[g] = (s, first centre, end, reach, table offset or -1, spread).
    Every spread-th iteration takes a ball: a level of few (large) balls still makes the
    iterations Taichi's CPU backend wants for eight tasks a thread (`analysis.distance.spread`)."""
    for g in ti.static(range(_GROUP)):
        for it in range((info[g, 2] - info[g, 1]) * info[g, 5]):
            if it % info[g, 5] == 0:
                _cover_ball(info[g, 1] + it // info[g, 5], info[g, 0], info[g, 3], info[g, 4], centres, box, nx, ny,
                            nz, k0, periodic, thickness, mask, column, root, table, counts)


def ridge_by_level(d: np.ndarray, shape: tuple[int, int, int], periodic: int, smin: np.ndarray):
    """The ridge of the flat distances d (marked in d; smin: `containing_ball` of at least their
    largest), sorted by level, largest first: levels, their first and end places, the packed
    centres and their useful boxes."""
    runs = worker_runs(shape[0] * shape[1])
    count = np.zeros((runs, smin.shape[1]), np.int32)
    _ridge(d, *shape, periodic, smin, count, int(spread(runs)))
    per_level = count.sum(0)
    levels = np.flatnonzero(per_level)[::-1]
    ends = np.cumsum(per_level[levels])
    starts = ends - per_level[levels]
    slot = np.zeros_like(count)
    slot[:, levels] = starts + np.cumsum(count[:, levels], 0) - count[:, levels]
    centres = np.empty(int(ends[-1]) if len(ends) else 0, np.int64)
    box = np.empty((len(centres), 6), np.int8)
    _sort_ridge(d, *shape, periodic, slot, centres, box, int(spread(runs)))
    return levels, starts, ends, centres, box


def _level_groups(levels: np.ndarray, starts: np.ndarray, ends: np.ndarray, root: np.ndarray):
    """Launch groups of `_GROUP` levels: info rows (s, first, end, reach, table offset, spread; the
    last group padded with empty levels) and the table entries each level needs (0: no table; a table
    pays where a level has many balls)."""
    reaches = root[levels].astype(np.int64)
    sizes = np.where((ends - starts) * 3 > (2 * reaches + 4) ** 3, (2 * reaches + 4) ** 3, 0)
    groups = -(-len(levels) // _GROUP)
    info = np.zeros((groups * _GROUP, 6), np.int32)
    info[:len(levels), :4] = np.stack([levels, starts, ends, reaches], 1)
    info[:, 5] = 1  # the padding's (empty) levels
    info[:len(levels), 5] = spread(ends - starts)
    sizes = np.pad(sizes, (0, len(info) - len(sizes))).reshape(groups, _GROUP)
    info[:, 4] = np.where(sizes > 0, np.cumsum(sizes, 1) - sizes, -1).ravel()
    return info.reshape(groups, _GROUP, 6), sizes


@small_pages()
def cover_counts(d2: np.ndarray, periodic_xy: bool = True, overwrite: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Squared local thickness (int32, grid spacings^2) from the squared distances d2 (int32):
    at every pore point the largest s(c) of the lattice balls {|v - c|^2 < s(c)} holding it; and
    the pore points per squared thickness (int64, s = 0..max; 0 for the solid). overwrite: write
    the thickness into d2 (which every pore point's own ball makes safe: the thickness is never
    below the distance), saving a grid of memory."""
    s_max = int(d2.max(initial=0))
    thickness = d2 if overwrite and d2.flags.c_contiguous else np.array(d2, order="C")
    if s_max == 0:
        return thickness, np.zeros(1, np.int64)
    if s_max > 32767**2 or max(d2.shape) > FIELD or d2.size >= 2**31:
        raise ValueError(f"a grid of {d2.shape} points with pores of {math.isqrt(s_max)} grid spacings in radius: "
                         f"at most 2^31 points, {FIELD} along an axis, and radii up to 32767 are supported")
    shape, periodic = d2.shape, int(periodic_xy)
    d = thickness.reshape(-1)  # the distances, the ridge marked in them, then the thickness over them
    levels, starts, ends, centres, box = ridge_by_level(d, shape, periodic, containing_ball(s_max))
    return thickness, cover_levels(d, d, shape, periodic, levels, starts, ends, centres, box, s_max)


def cover(d2: np.ndarray, periodic_xy: bool = True, overwrite: bool = False) -> np.ndarray:
    """The squared local thickness alone (`cover_counts`)."""
    return cover_counts(d2, periodic_xy, overwrite)[0]


def reach_of(s: np.ndarray) -> np.ndarray:
    """The largest |z| with z^2 < s (int32; 0 for s = 0): how far a lattice ball of squared radius
    s reaches along an axis. isqrt(s - 1), exact in float64 here."""
    return np.floor(np.sqrt(np.maximum(np.asarray(s, np.float64) - 1.0, 0.0))).astype(np.int32)


def cover_levels(thickness: np.ndarray, pore: np.ndarray, shape: tuple[int, int, int], periodic: int,
                 levels: np.ndarray, starts: np.ndarray, ends: np.ndarray, centres: np.ndarray, box: np.ndarray,
                 s_max: int, k0: int = 0) -> np.ndarray:
    """The covering: thickness (flat, shape) = s on every pore point (pore: flat, nonzero there)
    from the balls of the levels (s, largest first; centres[starts[g]:ends[g]] of level g, with
    their useful boxes; centres' k less k0 on this grid; s_max >= every level). Returns the
    points per squared thickness (int64, s = 0..s_max; 0 for the solid)."""
    blocks = [-(-n // BLOCK) for n in shape]
    mask = np.empty(np.prod(blocks), np.int64)
    column = np.empty(blocks[0] * blocks[1] * -(-blocks[2] // 64), np.int64)
    _uncovered(pore, *shape, mask, column)
    root = reach_of(np.arange(s_max + 1))
    info, sizes = _level_groups(levels, starts, ends, root)
    table = np.zeros(int(sizes.sum(1).max(initial=0)), np.int64)
    counts = np.zeros(s_max + 1, np.int64)
    for part, size in zip(info, sizes):
        if size.any():
            _level_tables(part, root, table)
        _cover_levels(part, centres, box, *shape, k0, periodic, thickness, mask, column, root, table, counts)
    return counts


def local_thickness(pore: np.ndarray, periodic_xy: bool = True, solid_below: bool = True) -> np.ndarray:
    """Radius (grid spacings, float32) of the largest inscribed lattice ball covering each pore
    point, 0 in the solid. pore: bool (nx, ny, nz)."""
    thickness = cover(squared_distance(pore, periodic_xy, solid_below), periodic_xy, overwrite=True)
    return np.sqrt(thickness, dtype=np.float32)


@dataclass(frozen=True)
class PoreSizes:
    """Pore diameters: bin edges (log-spaced), the fraction of the pore volume per bin (every pore
    point is one grid volume, so it is also the fraction of the pore points: a volume, not a
    number, distribution of pores), the volume density dV/dlog10 d (fraction of the pore volume per
    decade), its mode, and the median and mean diameter over the pore volume."""

    edges: np.ndarray
    volume_fraction: np.ndarray
    volume_density: np.ndarray
    mode: float
    median: float
    mean: float

    def to_dict(self) -> dict:
        return {"diameter_mode_m": self.mode * 1e-9, "diameter_median_m": self.median * 1e-9,
                "diameter_mean_m": self.mean * 1e-9, "definition": "diameter of the largest sphere in the pore "
                "space covering each pore point; mode and median by pore volume"}


def squared_thickness_counts(thickness: np.ndarray) -> np.ndarray:
    """counts[s]: the pore points of squared local thickness s (grid spacings^2), from `cover`."""
    return np.bincount(thickness.ravel())


def distribution_from_counts(counts: np.ndarray, h: float, bins: int = 40) -> PoreSizes:
    """Distributions of the local-thickness diameters d = 2 h sqrt(s) of the pore points, counts[s]
    of them of squared thickness s (s > 0; every pore point is one grid volume, so its count is its
    volume). The median is the diameter where the cumulative point fraction reaches one half."""
    counts = np.asarray(counts, np.int64).copy()
    counts[:1] = 0  # the solid
    s = np.flatnonzero(counts)
    if not len(s):
        raise ValueError("no pore points: the grid is solid")
    d, n = 2.0 * h * np.sqrt(s), counts[s]
    edges = np.geomspace(d[0] * 0.999, d[-1] * 1.001, bins + 1)
    volume_fraction = np.histogram(d, edges, weights=n)[0] / n.sum()  # of the pore volume (points) per bin
    volume_density = volume_fraction / np.diff(np.log10(edges))
    k = int(np.argmax(volume_density))
    median = float(d[np.searchsorted(np.cumsum(n), 0.5 * n.sum())])
    return PoreSizes(edges, volume_fraction, volume_density, float(np.sqrt(edges[k] * edges[k + 1])), median,
                     float((d * n).sum() / n.sum()))


def pore_size_distribution(radius: np.ndarray, h: float, bins: int = 40) -> PoreSizes:
    """Distributions of the local-thickness diameters 2 r h of the pore points (radius > 0, grid
    spacings, as `local_thickness` gives them)."""
    return distribution_from_counts(squared_thickness_counts(np.rint(radius.astype(np.float64) ** 2).astype(np.int64)),
                                    h, bins)

"""Neighbour search: cell list by parallel counting sort, periodic in x and y, open in z (or,
with `periodic_z`, periodic in z too, for bulk boxes).

A pair (i, j), i < j, is listed when the centre distance (minimum image in x and y) is below
``R_i + R_j + reach + skin``: ``reach`` is the interaction range beyond touching (adhesion,
tunnelling), ``skin`` the extra margin that lets the list live for several steps. The list must
be rebuilt once any particle has moved more than skin/2 since the last build (`needs_rebuild`).

Build, all in Taichi kernels (no serial loop over cells or particles):

1. cell of every particle (lateral coordinates wrapped into the box, z clamped into the grid, so
   particles above or below the box still find their neighbours) and per-cell counts;
2. exclusive prefix sum of the counts (blocked scan: parallel block sums, a short serial scan over
   the block totals, parallel write-back) and a scatter of particle indices into cell order;
3. per particle, the number of partners j > i in the 27 neighbouring cells; prefix sum of those
   counts gives each particle's row in the pair list (CSR, `row_start`);
4. the pairs written into their rows, each row sorted by j.

The result is canonical: pairs sorted by (i, j), independent of thread scheduling, so runs are
deterministic. Replicas (`set_replicas`: independent copies of a scene in one state, each a
contiguous range of particles in the same box) bin into their own layers of the cell grid, so no
pair joins two replicas and each replica's pairs are those it would have alone. The pair buffer
has a fixed capacity and an overflow flag set by the kernel when the counted pairs do not fit;
`build` then re-allocates once (logged warning) and writes the list, never truncating it.
"""
import logging
import math

import numpy as np
import taichi as ti

from taichi_dem import fieldpool
from taichi_dem.backend import active_backend
from taichi_dem.state import ParticleState

log = logging.getLogger(__name__)

SCAN_BLOCKS = 1024  # blocks of the parallel prefix sum
GROWTH = 1.25  # capacity after an overflow: needed pairs times this


class NeighborError(ValueError):
    """The neighbour search cannot be set up for this box or particle set."""


@ti.kernel
def exclusive_scan(src: ti.template(), dst: ti.template(), n: ti.i32, block_sum: ti.template()):
    """dst[k] = sum(src[:k]) for k in 0..n (dst[n] is the total), as three parallel passes."""
    nb = block_sum.shape[0]
    size = (n + nb - 1) // nb
    for b in range(nb):
        s = 0
        for k in range(b * size, ti.min((b + 1) * size, n)):
            s += src[k]
        block_sum[b] = s
    ti.loop_config(serialize=True)
    for b in range(1):
        running = 0
        for k in range(nb):
            t = block_sum[k]
            block_sum[k] = running
            running += t
        dst[n] = running
    for b in range(nb):
        s = block_sum[b]
        for k in range(b * size, ti.min((b + 1) * size, n)):
            dst[k] = s
            s += src[k]


@ti.func
def _cell_coord(x: ti.template(), length: ti.template(), ncell: ti.i32, periodic: ti.template()) -> ti.i32:
    """Cell index along one axis: periodic axes wrap, the open axis clamps into [0, ncell)."""
    c = 0
    if ti.static(periodic):
        xw = x - length * ti.floor(x / length)
        c = ti.cast(xw / length * ncell, ti.i32)
    else:
        c = ti.cast(ti.floor(x / length * ncell), ti.i32)
    return ti.max(0, ti.min(c, ncell - 1))


@ti.func
def _cell_of(p, box, ncell, pz: ti.template()) -> ti.i32:
    cx = _cell_coord(p[0], box[0], ncell[0], True)
    cy = _cell_coord(p[1], box[1], ncell[1], True)
    cz = _cell_coord(p[2], box[2], ncell[2], pz)
    return (cz * ncell[1] + cy) * ncell[0] + cx


@ti.func
def separation(pi, pj, box, pz: ti.template()):
    """pj - pi with the minimum image in x and y (and z when pz)."""
    d = pj - pi
    for a in ti.static(range(3 if pz else 2)):
        d[a] -= box[a] * ti.round(d[a] / box[a])
    return d


@ti.func
def find_pair(pairs: ti.template(), row_start: ti.template(), i, j) -> ti.i32:
    """Index of pair (i, j) in a list sorted by (i, j) with CSR rows `row_start`, or -1: a binary
    search of j in the row of i."""
    lo, hi = row_start[i], row_start[i + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        if pairs[mid][1] < j:
            lo = mid + 1
        else:
            hi = mid
    found = -1
    if lo < row_start[i + 1]:
        if pairs[lo][1] == j:
            found = lo
    return found


@ti.func
def _wrapped_separation(pi, pj, box, pz: ti.template()):
    """pj - pi with the minimum image in x and y (and z when pz), for coordinates already
    wrapped into the box."""
    d = pj - pi
    for a in ti.static(range(3 if pz else 2)):
        if d[a] > 0.5 * box[a]:
            d[a] -= box[a]
        elif d[a] < -0.5 * box[a]:
            d[a] += box[a]
    return d


@ti.kernel
def _bin_particles(pos: ti.template(), n: ti.i32, box: ti.types.vector(3, ti.f64), ncell: ti.types.vector(3, ti.i32),
                   layers: ti.i32, replica: ti.template(), cell_of: ti.template(), cell_count: ti.template(),
                   pz: ti.template()):
    """cell_of[i]: the cell of particle i in its replica's layer of the grid (`layers` of them)."""
    per_layer = ncell[0] * ncell[1] * ncell[2]
    for c in range(layers * per_layer):
        cell_count[c] = 0
    for i in range(n):
        c = _cell_of(pos[i], box, ncell, pz) + replica[i] * per_layer
        cell_of[i] = c
        ti.atomic_add(cell_count[c], 1)


@ti.kernel
def _scatter(pos: ti.template(), radius: ti.template(), n: ti.i32, box: ti.types.vector(3, ti.f64),
             cell_of: ti.template(), cell_start: ti.template(), cell_fill: ti.template(),
             cell_items: ti.template(), sorted_pr: ti.template(), n_cells: ti.i32, pz: ti.template()):
    """Particle indices and (position wrapped into the box laterally, radius) copies in cell
    order, for contiguous reads."""
    for c in range(n_cells):
        cell_fill[c] = 0
    for i in range(n):
        c = cell_of[i]
        k = cell_start[c] + ti.atomic_add(cell_fill[c], 1)
        cell_items[k] = i
        p = pos[i]
        z = p[2]
        if ti.static(pz):
            z = p[2] - box[2] * ti.floor(p[2] / box[2])
        sorted_pr[k] = ti.Vector([p[0] - box[0] * ti.floor(p[0] / box[0]),
                                  p[1] - box[1] * ti.floor(p[1] / box[1]), z, radius[i]])


@ti.func
def _neighbor_cell(c: ti.i32, o: ti.i32, ncell: ti.i32, periodic: ti.template()) -> ti.i32:
    """Neighbour cell index along one axis, -1 when there is none. A periodic axis of two cells
    is walked without wrapping (the minimum image covers both sides), so no cell pair repeats."""
    t = c + o
    if t < 0 or t >= ncell:
        t = -1
        if ti.static(periodic):
            if ncell > 2:
                t = (c + o + ncell) % ncell
    return t


@ti.kernel
def _find_pairs(n: ti.i32, box: ti.types.vector(3, ti.f64), ncell: ti.types.vector(3, ti.i32),
                margin: ti.f64, r_max: ti.f64, cell_of: ti.template(), cell_start: ti.template(),
                cell_items: ti.template(), sorted_pr: ti.template(), row_count: ti.template(),
                scratch: ti.template(), n_found: ti.template(), pz: ti.template()):
    """Every pair within the cutoff, once, into `scratch` (unordered) with per-row counts;
    writes past the capacity are dropped and show as n_found > capacity."""
    capacity = scratch.shape[0]
    for i in range(n):
        row_count[i] = 0
    n_found[None] = 0
    per_layer = ncell[0] * ncell[1] * ncell[2]
    for k in range(n):
        i = cell_items[k]
        c = cell_of[i]
        layer = c // per_layer  # the replica's layer: neighbour cells stay in it
        cx = c % ncell[0]
        cy = (c // ncell[0]) % ncell[1]
        cz = (c % per_layer) // (ncell[0] * ncell[1])
        pi = sorted_pr[k]
        xi = ti.Vector([pi[0], pi[1], pi[2]])
        # distance from particle i to the lower and upper faces of its cell, per axis; a
        # neighbour cell farther than r_i + r_max + margin cannot hold a partner
        size = box / ncell
        lower = ti.Vector([xi[0] - box[0] * ti.floor(xi[0] / box[0]) - cx * size[0],
                           xi[1] - box[1] * ti.floor(xi[1] / box[1]) - cy * size[1],
                           xi[2] - cz * size[2]])
        upper = size - lower
        reach_sq = (pi[3] + r_max + margin) ** 2
        # the half stencil: offset t of the 27 around the cell, o = (t % 3, t // 3 % 3, t // 9) - 1; the
        # own cell t = 13 (partners after k), then the 13 after it, lexicographically positive in
        # (z, y, x): with them every pair of cells is visited once (a loop, not unrolled: the
        # kernel compiles and loads in a fraction of the time, and builds as fast)
        for t in range(13, 27):
            lo, hi = k + 1, cell_start[c + 1]
            if t > 13:
                o = ti.Vector([t % 3 - 1, t // 3 % 3 - 1, t // 9 - 1])
                x = _neighbor_cell(cx, o[0], ncell[0], True)
                y = _neighbor_cell(cy, o[1], ncell[1], True)
                z = _neighbor_cell(cz, o[2], ncell[2], pz)
                gap_sq = 0.0
                for a in ti.static(range(3)):
                    if o[a] != 0:
                        g = ti.select(o[a] < 0, lower[a], upper[a])
                        if ti.static(a < 2 or pz):
                            if ncell[a] == 2:  # the other cell touches both faces
                                g = ti.min(lower[a], upper[a])
                        gap_sq += ti.max(g, 0.0) ** 2
                lo, hi = 0, 0
                if x >= 0 and y >= 0 and z >= 0 and gap_sq < reach_sq:
                    cc = layer * per_layer + (z * ncell[1] + y) * ncell[0] + x
                    lo, hi = cell_start[cc], cell_start[cc + 1]
            for k2 in range(lo, hi):
                pj = sorted_pr[k2]
                d = _wrapped_separation(xi, ti.Vector([pj[0], pj[1], pj[2]]), box, pz)
                cut = pi[3] + pj[3] + margin
                if d.dot(d) < cut * cut:
                    j = cell_items[k2]
                    a, b = ti.min(i, j), ti.max(i, j)
                    ti.atomic_add(row_count[a], 1)
                    slot = ti.atomic_add(n_found[None], 1)
                    if slot < capacity:
                        scratch[slot] = ti.Vector([a, b])


@ti.kernel
def _order_pairs(n_pairs: ti.i32, n: ti.i32, scratch: ti.template(), row_start: ti.template(),
                 row_fill: ti.template(), pairs: ti.template(), pos: ti.template(),
                 pos_at_build: ti.template()):
    """Counting sort of the pairs by i into CSR rows, then each row sorted by j: the canonical
    (i, j) order, whatever order the threads found them in."""
    for i in range(n):
        row_fill[i] = 0
    for p in range(n_pairs):
        a = scratch[p][0]
        pairs[row_start[a] + ti.atomic_add(row_fill[a], 1)] = scratch[p]
    for i in range(n):
        lo, hi = row_start[i], row_start[i + 1]
        for a in range(lo + 1, hi):
            key = pairs[a]
            b = a - 1
            while b >= lo and pairs[b][1] > key[1]:
                pairs[b + 1] = pairs[b]
                b -= 1
            pairs[b + 1] = key
        pos_at_build[i] = pos[i]


@ti.kernel
def _count_columns(n_pairs: ti.i32, n: ti.i32, pairs: ti.template(), col_count: ti.template()):
    for j in range(n):
        col_count[j] = 0
    for p in range(n_pairs):
        ti.atomic_add(col_count[pairs[p][1]], 1)


@ti.kernel
def _fill_columns(n_pairs: ti.i32, n: ti.i32, pairs: ti.template(), col_start: ti.template(),
                  col_fill: ti.template(), col_items: ti.template()):
    """Pair indices grouped by their second particle j, each group in ascending pair order."""
    for j in range(n):
        col_fill[j] = 0
    for p in range(n_pairs):
        j = pairs[p][1]
        col_items[col_start[j] + ti.atomic_add(col_fill[j], 1)] = p
    for j in range(n):
        lo, hi = col_start[j], col_start[j + 1]
        for a in range(lo + 1, hi):
            key = col_items[a]
            b = a - 1
            while b >= lo and col_items[b] > key:
                col_items[b + 1] = col_items[b]
                b -= 1
            col_items[b + 1] = key


@ti.kernel
def _max_radius(radius: ti.template(), n: ti.i32) -> ti.f64:
    r = ti.cast(0.0, ti.f64)
    for i in range(n):
        ti.atomic_max(r, ti.cast(radius[i], ti.f64))
    return r


@ti.kernel
def _max_displacement_sq(pos: ti.template(), pos_at_build: ti.template(), n: ti.i32,
                         box: ti.types.vector(3, ti.f64), pz: ti.template()) -> ti.f64:
    m = ti.cast(0.0, ti.f64)
    for i in range(n):
        d = separation(pos_at_build[i], pos[i], box, pz)
        ti.atomic_max(m, ti.cast(d.dot(d), ti.f64))
    return m


class NeighborList:
    """Half pair list (i < j) for one particle state; kernel units (nm).

    Parameters: capacity (particles), box (nm: periodic x, y; grid height z), r_max (largest
    radius, nm, fixes the cell size), reach and skin (nm), pairs_per_particle (initial capacity).
    Fields after `build`: `pairs` (vec2 i32, sorted by (i, j)), `row_start` (CSR rows of i,
    length n+1), `n_pairs`, `overflow` (1 when the last count did not fit the capacity).
    """

    def __init__(self, capacity: int, box, r_max: float, reach: float, skin: float,
                 pairs_per_particle: float = 16.0, periodic_z: bool = False):
        real = active_backend().real
        self.capacity = int(capacity)
        self.box = np.asarray(box, dtype=np.float64).reshape(3)
        self.r_max, self.reach, self.skin = float(r_max), float(reach), float(skin)
        self.margin = self.reach + self.skin
        cutoff = 2.0 * self.r_max + self.margin
        self.periodic_z = bool(periodic_z)
        for axis, name in ((0, "x"), (1, "y"), (2, "z"))[: 3 if self.periodic_z else 2]:
            if self.box[axis] < 2.0 * cutoff:
                raise NeighborError(
                    f"box {name} = {self.box[axis]:g} nm is below twice the largest neighbour cutoff "
                    f"2 (2 r_max + reach + skin) = {2 * cutoff:g} nm; widen the box or use smaller particles")
        self.ncell = np.maximum(1, np.floor(self.box / cutoff).astype(np.int32))
        c = self.capacity
        for name, size in (("cell_of", c), ("cell_items", c), ("row_count", c), ("row_start", c + 1),
                           ("row_fill", c), ("replica", c), ("block_sum", SCAN_BLOCKS), ("n_found", ())):
            setattr(self, name, fieldpool.field(self, f"nlist.{name}", ti.i32, size))
        self.replica.fill(0)
        self._cells(1)
        self.sorted_pr = fieldpool.field(self, "nlist.sorted_pr", real, c, 4)
        self.pos_at_build = fieldpool.field(self, "nlist.pos_at_build", real, c, 3)
        self.reallocations = 0
        self.overflow = False
        self._allocate_pairs(fieldpool.rounded(math.ceil(pairs_per_particle * c)))
        self.n = 0
        self.n_pairs = 0

    def _cells(self, layers: int) -> None:
        """The cell arrays of a grid of `layers` layers (one per replica), pooled by size: they
        are sized by the larger of cells and particles, so lists of one capacity share them
        whatever the box."""
        self.layers = int(layers)
        self.n_cells = self.layers * int(np.prod(self.ncell))
        cells = fieldpool.rounded(max(self.n_cells, self.capacity) + 1)
        for name in ("cell_count", "cell_start", "cell_fill"):
            setattr(self, name, fieldpool.field(self, f"nlist.{name}", ti.i32, cells))

    def set_replicas(self, counts) -> None:
        """Treat the particles as replicas of counts[r] particles each, in order (replica r the
        range after those of 0..r-1): pairs are listed within a replica only. Takes effect at
        the next `build`."""
        counts = np.asarray(counts, dtype=np.int64)
        if counts.sum() > self.capacity or (counts < 0).any():
            raise NeighborError(f"replicas of {counts.tolist()} particles do not fit the capacity {self.capacity}")
        self.replica.from_numpy(fieldpool.padded(np.repeat(np.arange(len(counts)), counts), self.capacity))
        self._cells(len(counts))

    @classmethod
    def for_state(cls, state: ParticleState, reach: float, skin: float,
                  pairs_per_particle: float = 16.0, periodic_z: bool = False) -> "NeighborList":
        """A list sized for `state`: its capacity, box and largest radius."""
        return cls(state.capacity, state.box, _max_radius(state.radius, state.n), reach, skin,
                   pairs_per_particle, periodic_z)

    def _allocate_pairs(self, capacity: int) -> None:
        self.pair_capacity = int(capacity)
        self.scratch = fieldpool.field(self, "nlist.scratch", ti.i32, self.pair_capacity, 2)
        self.pairs = fieldpool.field(self, "nlist.pairs", ti.i32, self.pair_capacity, 2)

    def build(self, state: ParticleState) -> int:
        """Rebuild the list for the live particles of `state`; returns the number of pairs."""
        n = state.n
        if n > self.capacity:
            raise NeighborError(f"{n} particles exceed the neighbour-list capacity {self.capacity}")
        r_max = _max_radius(state.radius, n)
        if r_max > self.r_max * (1 + 1e-6):
            raise NeighborError(f"largest radius {r_max:g} nm exceeds the r_max {self.r_max:g} nm "
                                "the cell grid was built for; make a new NeighborList")
        box = tuple(float(b) for b in self.box)
        ncell = tuple(int(c) for c in self.ncell)
        _bin_particles(state.pos, n, box, ncell, self.layers, self.replica, self.cell_of, self.cell_count,
                       self.periodic_z)
        exclusive_scan(self.cell_count, self.cell_start, self.n_cells, self.block_sum)
        _scatter(state.pos, state.radius, n, box, self.cell_of, self.cell_start, self.cell_fill,
                 self.cell_items, self.sorted_pr, self.n_cells, self.periodic_z)
        found = self._find(n, box, ncell)
        self.overflow = found > self.pair_capacity
        if self.overflow:
            new = fieldpool.rounded(math.ceil(found * GROWTH))
            log.warning("neighbour pair list overflow: %d pairs do not fit the capacity %d; "
                        "re-allocating to %d (raise neighbors.pairs_per_particle to avoid this)",
                        found, self.pair_capacity, new)
            self._allocate_pairs(new)
            self.reallocations += 1
            found = self._find(n, box, ncell)
        exclusive_scan(self.row_count, self.row_start, n, self.block_sum)
        _order_pairs(found, n, self.scratch, self.row_start, self.row_fill, self.pairs, state.pos,
                     self.pos_at_build)
        self.n, self.n_pairs = n, found
        return found

    def _find(self, n: int, box: tuple, ncell: tuple) -> int:
        _find_pairs(n, box, ncell, self.margin, self.r_max, self.cell_of, self.cell_start, self.cell_items,
                    self.sorted_pr, self.row_count, self.scratch, self.n_found, self.periodic_z)
        return int(self.n_found[None])

    def needs_rebuild(self, state: ParticleState) -> bool:
        """True once a particle has moved more than skin/2 since the last build."""
        if state.n != self.n:
            return True
        box = tuple(float(b) for b in self.box)
        return _max_displacement_sq(state.pos, self.pos_at_build, state.n, box, self.periodic_z) > \
            (0.5 * self.skin) ** 2

    def touching(self, state: ParticleState, factor: float) -> np.ndarray:
        """Listed pairs whose centre distance is below factor x (R_i + R_j): (M, 2), sorted.
        The list must have been built with reach >= 2 (factor - 1) r_max."""
        pairs = self.pairs_numpy().astype(np.int64)
        pos = state.positions()
        radius = state.radius.to_numpy()[: self.n].astype(np.float64)
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        periodic = 3 if self.periodic_z else 2
        d[:, :periodic] -= self.box[:periodic] * np.round(d[:, :periodic] / self.box[:periodic])
        return pairs[np.linalg.norm(d, axis=1) < factor * (radius[pairs[:, 0]] + radius[pairs[:, 1]])]

    def build_columns(self) -> None:
        """The transposed index of the last build: for particle j, the pairs (i, j) in which it is
        the second particle, `col_items[col_start[j]:col_start[j + 1]]` in ascending pair order.
        With the rows this lets a per-particle sum visit every pair in a fixed order."""
        if getattr(self, "col_items", None) is None or self.col_items.shape[0] != self.pair_capacity:
            self.col_start = fieldpool.field(self, "nlist.col_start", ti.i32, self.capacity + 1)
            self.col_items = fieldpool.field(self, "nlist.col_items", ti.i32, self.pair_capacity)
        # the row scratch fields (free after a build) hold the column counts and fill levels
        _count_columns(self.n_pairs, self.n, self.pairs, self.row_fill)
        exclusive_scan(self.row_fill, self.col_start, self.n, self.block_sum)
        _fill_columns(self.n_pairs, self.n, self.pairs, self.col_start, self.row_count, self.col_items)

    def pairs_numpy(self) -> np.ndarray:
        """The pair list as an (M, 2) int array sorted by (i, j)."""
        return self.pairs.to_numpy()[: self.n_pairs]

"""Exact squared Euclidean distance transform of a 3D grid in Taichi kernels (Felzenszwalb and
Huttenlocher, "Distance transforms of sampled functions", Theory of Computing 8, 2012).

For every pore point, the squared distance (grid spacings squared, an integer) to the nearest solid
point; 0 in the solid. Separable: one pass along z (1D distances, two sweeps per column), then the
lower envelope of parabolas along y and along x, in runs of consecutive lines, four side by side.
Periodic axes take the parabolas of the images within half a period on each side (the nearest
image of every solid point is among them), and of those only the ones within the square root of
the largest value of the four lines (no other can be the minimum anywhere on them), so
periodicity costs no padding.
Boundary conditions: x and y periodic or open; below z = 0 a solid plane (the substrate) or open;
the top is open. "Open" means the outside holds no solid: a pore touching it is bounded only by
the solid inside.

Kernels take ndarrays, so they compile once per process whatever the grid.
"""
import numpy as np
import taichi as ti

from taichi_dem.analysis.pages import small_pages

UNREACHED = 2**31 - 1  # squared distance of a point no solid point reaches (a grid without solid)
_ENVELOPE_INF = 1e30  # beyond any bound (a representable f32 too)
_RUNS_PER_THREAD = 32  # runs of lines (columns) a thread in a pass, each with its own scratch row (counts)


def threads() -> int:
    """The CPU threads Taichi runs kernels on."""
    return max(1, ti.lang.impl.current_cfg().cpu_max_num_threads)


def parallel_runs() -> int:
    """Iterations an outer kernel loop needs to keep every CPU thread busy: Taichi's CPU backend
    hands out at least 512 iterations a task (a loop of fewer runs on one thread), so 1024 per
    thread, two tasks each."""
    return 1024 * threads()


def worker_runs(items: int) -> int:
    """Runs to cut `items` (lines, columns) into: a few per thread, each with its own scratch."""
    return min(items, _RUNS_PER_THREAD * threads())


def spread(items):
    """Iterations per item of work (int or array of counts) so that a loop over `items` of them,
    every spread-th iteration taking one, makes eight tasks a thread (`parallel_runs`)."""
    return -(-4 * parallel_runs() // np.maximum(items, 1))


@ti.func
def _is_solid(pore: ti.template(), column: ti.i32, window: ti.i32, r: ti.i32, packed: ti.template()) -> ti.i32:
    """Whether slice r of the column is solid: a byte per slice, or (packed) a bit, 8 a byte."""
    solid = 0
    if ti.static(packed):
        solid = ((pore[column * (window >> 3) + (r >> 3)] >> (r & 7)) & 1) == 0
    else:
        solid = pore[column * window + r] == 0
    return solid


@ti.kernel
def _along_z(pore: ti.types.ndarray(), d2: ti.types.ndarray(), columns: ti.i32, window: ti.i32, first: ti.i32,
             slices: ti.i32, ahead: ti.i32, gap_below: ti.types.ndarray(), carry: ti.i32, packed: ti.template()):
    """d2 = squared distance to the nearest solid point of the column, for `slices` consecutive
    slices of every column (d2: columns x slices, C order). pore: columns x `window` slices (pore
    flags, a byte or a bit each), a ring: the first output slice at ring slice `first`, the slices
    above it following (wrapping to 0), `ahead` >= `slices` of them in the ring. gap_below[column]:
    the 1D distance below the first output slice (0: solid there; UNREACHED: none), replaced by
    that of slice `carry` (none where carry < 0) for the next slab. Solid further above than the
    ring holds is not seen (the distance comes out too large, never too small). Grids are flat
    (C order) in the kernels: Taichi's multi-index costs more than the work here."""
    for column in range(columns):
        out = column * slices
        gap = gap_below[column]
        r = first
        for k in range(slices):
            if _is_solid(pore, column, window, r, packed):
                gap = 0
            elif gap < UNREACHED:
                gap += 1
            d2[out + k] = gap
            if k == carry:
                gap_below[column] = gap
            r += 1
            if r == window:
                r = 0
        gap = UNREACHED
        r = (first + ahead - 1) % window
        for kk in range(ahead):
            k = ahead - 1 - kk
            if _is_solid(pore, column, window, r, packed):
                gap = 0
            elif gap < UNREACHED:
                gap += 1
            if k < slices:
                g = ti.min(gap, d2[out + k])
                d2[out + k] = g * g if g < 46341 else UNREACHED  # 46341^2 > 2^31
            r -= 1
            if r < 0:
                r = window - 1


@ti.kernel
def _pack(pore: ti.types.ndarray(), columns: ti.i32, slices: ti.i32, ring: ti.types.ndarray(), window: ti.i32,
          first: ti.i32):
    """Stores the pore flags (columns x slices, a byte each) as bits of the ring (columns x window
    bits, 8 a byte), slice q at ring slice (first + q) % window."""
    for column in range(columns):
        r = first
        for q in range(slices):
            byte, bit = column * (window >> 3) + (r >> 3), ti.cast(1 << (r & 7), ti.u8)
            if pore[column * slices + q]:
                ring[byte] |= bit
            else:
                ring[byte] &= ~bit
            r += 1
            if r == window:
                r = 0


_LANES = 4  # lines a run takes side by side: their envelopes' dependency chains overlap in the CPU


@ti.func
def _push(p: ti.i32, f: ti.f64, row: ti.i32, top: ti.i32, vertex: ti.template(), value: ti.template(),
          bound: ti.template()) -> ti.i32:
    """Adds the parabola (q - p)^2 + f to the lower envelope in the scratch row (vertex, value at
    the vertex, left bound of its part; top: the index of its last parabola, -1 when empty) and
    returns the new top."""
    placed = False
    while not placed:
        if top < 0:
            top = 0
            vertex[row], value[row], bound[row] = p, f, -_ENVELOPE_INF
            placed = True
        else:
            v = ti.cast(vertex[row + top], ti.f64)
            num, den = (f + p * p) - (value[row + top] + v * v), 2.0 * (p - v)  # meet at num / den
            if num <= bound[row + top] * den:
                top -= 1
            else:
                top += 1
                vertex[row + top], value[row + top], bound[row + top] = p, f, num / den
                placed = True
    return top


@ti.kernel
def _along_line(d2: ti.types.ndarray(), n: ti.i32, stride: ti.i32, outer: ti.i32, nz: ti.i32, periodic: ti.i32,
                lines: ti.i32, length: ti.i32, vertex: ti.types.ndarray(), value: ti.types.ndarray(),
                bound: ti.types.ndarray(), line_values: ti.types.ndarray(), every: ti.i32):
    """d2 <- min over p of d2[p] + (q - p)^2 along the lines of n points `stride` apart (x: stride
    ny nz, outer nz; y: stride nz, outer ny nz), line l starting at (l // nz) outer + l % nz, in
    runs of consecutive lines, `_LANES` lines at a time, each lane with its scratch row (of
    `length`) for the lower envelope of the parabolas rooted at p (`_push`; f64: the bounds are
    rationals with denominators up to twice the line length). The lanes' values are first
    gathered into line_values (n per lane) in a loop of independent loads, so the far-strided
    reads of the x lines overlap instead of stalling the envelope one by one."""
    runs = vertex.shape[0] // (length * _LANES)
    for it in range(runs * every):
        if it % every == 0:  # run w (`spread`)
            w = it // every
            first = ti.cast(ti.cast(w, ti.i64) * lines // runs, ti.i32)
            end = ti.cast(ti.cast(w + 1, ti.i64) * lines // runs, ti.i32)
            for group in range((end - first + _LANES - 1) // _LANES):
                line0 = first + _LANES * group
                lanes = ti.min(_LANES, end - line0)
                start = ti.Vector([0] * _LANES)
                top = ti.Vector([-1] * _LANES)  # index of the last parabola of each lane's envelope
                ext = 0
                for lane in ti.static(range(_LANES)):
                    if lane < lanes:
                        line = line0 + lane
                        start[lane] = (line // nz) * outer + line % nz
                for q in range(n):
                    for lane in ti.static(range(_LANES)):
                        if lane < lanes:
                            line_values[(w * _LANES + lane) * n + q] = d2[start[lane] + q * stride]
                if periodic:  # images within half a period, and only those the lines' parabolas reach
                    largest = 0
                    for q in range(lanes * n):
                        largest = ti.max(largest, line_values[w * _LANES * n + q])
                    ext = ti.min(n // 2 + 1, ti.cast(ti.sqrt(ti.cast(largest, ti.f64)), ti.i32) + 1)
                for p in range(-ext, n + ext):
                    pp = p  # the image's point on the line, without a division
                    if p < 0:
                        pp = p + n
                    elif p >= n:
                        pp = p - n
                    for lane in ti.static(range(_LANES)):
                        if lane < lanes:
                            fp = line_values[(w * _LANES + lane) * n + pp]
                            if fp < UNREACHED:
                                top[lane] = _push(p, ti.cast(fp, ti.f64), (w * _LANES + lane) * length, top[lane],
                                                  vertex, value, bound)
                m = ti.Vector([0] * _LANES)
                for lane in ti.static(range(_LANES)):
                    if lane < lanes and top[lane] >= 0:
                        bound[(w * _LANES + lane) * length + top[lane] + 1] = _ENVELOPE_INF
                for q in range(n):
                    for lane in ti.static(range(_LANES)):
                        if lane < lanes and top[lane] >= 0:
                            row = (w * _LANES + lane) * length
                            while bound[row + m[lane] + 1] < q:
                                m[lane] += 1
                            dq = q - vertex[row + m[lane]]
                            d2[start[lane] + q * stride] = ti.cast(dq * dq + value[row + m[lane]], ti.i32)


def pore_flags(pore: np.ndarray) -> np.ndarray:
    """The pore flags of a grid, flat uint8 (1: pore), as the kernels read them: a bool grid in C
    order is not copied."""
    flags = np.ascontiguousarray(pore)
    return (flags.view(np.uint8) if flags.dtype == np.bool_ else (flags != 0).astype(np.uint8)).reshape(-1)


@small_pages()
def squared_distance(pore: np.ndarray, periodic_xy: bool = True, solid_below: bool = True) -> np.ndarray:
    """Squared Euclidean distance (grid spacings^2, int32) from every point of the bool grid `pore`
    (nx, ny, nz) to the nearest solid point; 0 in the solid. Raises ValueError when no solid bounds
    the pores."""
    nx, ny, nz = pore.shape
    if pore.size >= 2**31:
        raise ValueError(f"a grid of {pore.shape} points: at most 2^31 are supported")
    d2 = np.empty(pore.shape, np.int32)
    flags = pore_flags(pore)
    below = np.full(nx * ny, 0 if solid_below else UNREACHED, np.int32)
    _along_z(flags, d2.reshape(-1), nx * ny, nz, 0, nz, nz, below, -1, False)
    _lateral_passes(d2, periodic_xy)
    if pore.size and d2.max() == UNREACHED:
        raise ValueError("the grid holds no solid point: every pore is unbounded")
    return d2


def _lateral_passes(d2: np.ndarray, periodic_xy: bool) -> None:
    """The y and x passes of the distance transform, in place, on squared distances along z
    (int32, nx x ny x nz, C order): each slice on its own."""
    nx, ny, nz = d2.shape
    flat = d2.reshape(-1)
    for n, stride, outer, lines in ((ny, nz, ny * nz, nx * nz), (nx, ny * nz, nz, ny * nz)):  # y, then x
        length = n + 2 * (n // 2 + 1) + 2
        runs = worker_runs(lines)
        vertex = np.empty(runs * _LANES * length, np.int32)
        value, bound = np.empty(runs * _LANES * length), np.empty(runs * _LANES * length)
        line_values = np.empty(runs * _LANES * n, np.int32)
        _along_line(flat, n, stride, outer, nz, int(periodic_xy), lines, length, vertex, value, bound, line_values,
                    int(spread(runs)))


class PoreRing:
    """The pore flags of `window` consecutive slices of a grid too large to hold (nx x ny), a bit
    a point: slice z at ring slice z % window (window a multiple of 8)."""

    def __init__(self, nx: int, ny: int, slices: int):
        self.shape, self.window = (nx, ny), -(-slices // 8) * 8
        self.bits = np.zeros(nx * ny * self.window // 8, np.uint8)

    def store(self, z: int, pore: np.ndarray) -> None:
        """Pore flags (bool, nx x ny x n) of the slices z..z+n-1, over those a window below."""
        _pack(pore_flags(pore), self.bits.size * 8 // self.window, pore.shape[2], self.bits, self.window,
              z % self.window)

    @small_pages()
    def squared_distance(self, z: int, slices: int, ahead: int, gap_below: np.ndarray, carry: int,
                         periodic_xy: bool) -> np.ndarray:
        """Squared distances (int32, nx x ny x slices) of the slices z..z+slices-1 from the
        ring's slices z..z+ahead-1 and the 1D distances below z per column (`_along_z`, which also
        carries them on to slice z + carry). Exact where the distance is at most the solid the
        ring holds above the slab, ahead - slices slices (or where the grid's top lies within the
        ring); too large elsewhere."""
        d2 = np.empty((*self.shape, slices), np.int32)
        _along_z(self.bits, d2.reshape(-1), self.shape[0] * self.shape[1], self.window, z % self.window, slices,
                 ahead, gap_below, carry, True)
        _lateral_passes(d2, periodic_xy)
        return d2

"""Exact squared Euclidean distance transform of a 3D grid in Taichi kernels (Felzenszwalb and
Huttenlocher, "Distance transforms of sampled functions", Theory of Computing 8, 2012).

For every pore point, the squared distance (grid spacings squared, an integer) to the nearest solid
point; 0 in the solid. Separable: one pass along z (1D distances, two sweeps per column), then the
lower envelope of parabolas along y and along x, one line per thread. Periodic axes take the
parabolas of the images within half a period on each side (the nearest image of every solid point
is among them), so periodicity costs no padding. Boundary conditions: x and y periodic or open;
below z = 0 a solid plane (the substrate) or open; the top is open. "Open" means the outside holds
no solid: a pore touching it is bounded only by the solid inside.

Kernels take ndarrays, so they compile once per process whatever the grid.
"""
import numpy as np
import taichi as ti

UNREACHED = 2**31 - 1  # squared distance of a point no solid point reaches (a grid without solid)
_SCRATCH_BYTES = 64 << 20  # per line pass: envelope scratch of the lines processed at once


@ti.kernel
def _along_z(pore: ti.types.ndarray(), d2: ti.types.ndarray(), solid_below: ti.i32):
    """d2[i, j, k] = squared distance to the nearest solid point of the column (i, j)."""
    nx, ny, nz = pore.shape[0], pore.shape[1], pore.shape[2]
    for i, j in ti.ndrange(nx, ny):
        gap = UNREACHED
        if solid_below:
            gap = 0
        for k in range(nz):
            if pore[i, j, k] == 0:
                gap = 0
            elif gap < UNREACHED:
                gap += 1
            d2[i, j, k] = gap
        gap = UNREACHED
        for kk in range(nz):
            k = nz - 1 - kk
            if pore[i, j, k] == 0:
                gap = 0
            elif gap < UNREACHED:
                gap += 1
            g = ti.min(gap, d2[i, j, k])
            d2[i, j, k] = g * g if g < 46341 else UNREACHED  # 46341^2 > 2^31


@ti.func
def _read(d2: ti.template(), axis: ti.template(), a: ti.i32, b: ti.i32, q: ti.i32) -> ti.i32:
    v = 0
    if ti.static(axis == 0):
        v = d2[q, a, b]
    else:
        v = d2[a, q, b]
    return v


@ti.func
def _write(d2: ti.template(), axis: ti.template(), a: ti.i32, b: ti.i32, q: ti.i32, value: ti.i32):
    if ti.static(axis == 0):
        d2[q, a, b] = value
    else:
        d2[a, q, b] = value


@ti.func
def _meet(vertex: ti.template(), value: ti.template(), line: ti.i32, a: ti.i32, b: ti.i32):
    """Where the parabolas a < b of the envelope (value + (q - vertex)^2) meet: the abscissa as a
    fraction num / den, den > 0, in integers (exact)."""
    va, vb = ti.cast(vertex[line, a], ti.i64), ti.cast(vertex[line, b], ti.i64)
    num = (ti.cast(value[line, b], ti.i64) + vb * vb) - (ti.cast(value[line, a], ti.i64) + va * va)
    return num, 2 * (vb - va)


@ti.kernel
def _along_line(d2: ti.types.ndarray(), axis: ti.template(), periodic: ti.i32, first: ti.i32, count: ti.i32,
                vertex: ti.types.ndarray(), value: ti.types.ndarray()):
    """d2 <- min over p of d2[p] + (q - p)^2 along the lines first..first+count-1 of `axis` (0: x,
    1: y), line l = (other lateral index) * nz + k. The lower envelope of the parabolas rooted at p
    (vertex and value at the vertex) lives in scratch rows; where neighbours on it meet is worked
    out when needed, as integer fractions, so no division and no rounding."""
    n, nz = d2.shape[axis], d2.shape[2]
    ext = 0
    if periodic:
        ext = n // 2 + 1
    for line in range(count):
        a, b = (first + line) // nz, (first + line) % nz
        top = -1  # index of the last parabola of the envelope
        for p in range(-ext, n + ext):
            f = _read(d2, axis, a, b, (p + n) % n)
            if f < UNREACHED:
                top += 1
                vertex[line, top], value[line, top] = p, f
                while top > 1:  # the new parabola hides the one below it from where they meet on
                    num1, den1 = _meet(vertex, value, line, top - 1, top)
                    num0, den0 = _meet(vertex, value, line, top - 2, top - 1)
                    if num1 * den0 > num0 * den1:
                        break
                    top -= 1
                    vertex[line, top], value[line, top] = p, f
        if top >= 0:
            m = 0
            for q in range(n):
                while m < top:
                    num, den = _meet(vertex, value, line, m, m + 1)
                    if num >= q * den:
                        break
                    m += 1
                dq = q - vertex[line, m]
                _write(d2, axis, a, b, q, dq * dq + value[line, m])


def squared_distance(pore: np.ndarray, periodic_xy: bool = True, solid_below: bool = True) -> np.ndarray:
    """Squared Euclidean distance (grid spacings^2, int32) from every point of the bool grid `pore`
    (nx, ny, nz) to the nearest solid point; 0 in the solid. Raises ValueError when no solid bounds
    the pores."""
    nx, ny, nz = pore.shape
    d2 = np.empty(pore.shape, np.int32)
    _along_z(np.ascontiguousarray(pore, dtype=np.uint8), d2, int(solid_below))
    for axis, lines in ((1, nx * nz), (0, ny * nz)):
        n = pore.shape[axis]
        length = n + 2 * (n // 2 + 1)
        batch = max(1, min(lines, _SCRATCH_BYTES // (8 * length)))
        vertex, value = np.empty((batch, length), np.int32), np.empty((batch, length), np.int32)
        for first in range(0, lines, batch):
            _along_line(d2, axis, int(periodic_xy), first, min(batch, lines - first), vertex, value)
    if pore.size and d2.max() == UNREACHED:
        raise ValueError("the grid holds no solid point: every pore is unbounded")
    return d2

"""Projections of particles onto a pixel grid with a z-buffer (docs/viewing.md): which particle
is seen at each pixel and how far behind the view plane its surface is, as a microscope or a
camera sees the film; the side views and the compaction movie are drawn from them.

The view looks along `direction` w; the image axes are u = w x up and v = u x w, with up = z
(up = y when looking along z), so the side view along +y has u = x, v = z and the top view along
-z has u = x, v = y. A particle of centre c and radius R covers the pixels whose centre (u, v)
lies within R of (c.u, c.v); its surface there is at depth

    d = c.w - sqrt(R^2 - (u - c.u)^2 - (v - c.v)^2),

and a pixel shows the particle of the smallest d (ties: the lowest index, so the image does not
depend on the order in which threads run). The kernel runs over particles (two passes: the
smallest depth per pixel by an atomic min, then the lowest index at that depth); coordinates
enter relative to the image corner in pixels, so float32 holds them far from the origin. A
laterally periodic film wraps in u (`period_u`).
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

_FAR = np.float32(3.0e38)


@dataclass(frozen=True)
class Projection:
    """A z-buffered view. `label` (nv, nu) int32: the particle seen at each pixel (-1: none);
    `depth` (nv, nu) float32: its surface's depth behind the nearest particle surface, m (inf
    where none); `facing` (nv, nu) float32: the component of its surface normal towards the
    viewer, 1 at the disc centre and 0 at its rim (0 where none). Row k holds v from v0 + k pixel
    (row 0 is the lowest v), column j u from u0 + j pixel; `pixel` and the corner (u0, v0) in m."""

    label: np.ndarray
    depth: np.ndarray
    facing: np.ndarray
    pixel: float
    u0: float
    v0: float

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(u0, u1, v0, v1), m."""
        nv, nu = self.label.shape
        return self.u0, self.u0 + nu * self.pixel, self.v0, self.v0 + nv * self.pixel


def view_axes(direction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal (u, v, w) for a view along `direction` (module docstring)."""
    w = np.asarray(direction, dtype=np.float64)
    if w.shape != (3,) or not np.linalg.norm(w) > 0:
        raise ValueError(f"view direction {direction!r}: expected three numbers, not all zero")
    w = w / np.linalg.norm(w)
    up = np.array([0.0, 1.0, 0.0]) if abs(w[2]) > 0.999 else np.array([0.0, 0.0, 1.0])
    u = np.cross(w, up)
    u /= np.linalg.norm(u)
    return u, np.cross(u, w), w


@ti.func
def _surface(du, dv, r, w):
    """Depth (float32, pixels) of a sphere's surface at offset (du, dv) from its centre."""
    return ti.cast(w - ti.sqrt(ti.max(r * r - du * du - dv * dv, 0.0)), ti.f32)


@ti.kernel
def _zbuffer(uvw: ti.types.ndarray(), radius: ti.types.ndarray(), n: ti.i32, nu: ti.i32, nv: ti.i32,
             wrap: ti.i32, depth: ti.types.ndarray(), label: ti.types.ndarray(), second: ti.i32):
    for i in range(n):
        u, v, w, r = uvw[i, 0], uvw[i, 1], uvw[i, 2], radius[i]
        a0, a1 = ti.cast(ti.floor(u - r), ti.i32), ti.cast(ti.ceil(u + r), ti.i32)
        b0 = ti.max(ti.cast(ti.floor(v - r), ti.i32), 0)
        b1 = ti.min(ti.cast(ti.ceil(v + r), ti.i32), nv)
        for a in range(a0, a1):
            col = a
            if wrap:
                col = a % nu  # Python's modulo: in [0, nu)
            if 0 <= col < nu:
                for b in range(b0, b1):
                    du, dv = a + 0.5 - u, b + 0.5 - v
                    if du * du + dv * dv < r * r:
                        z = _surface(du, dv, r, w)
                        if second == 0:
                            ti.atomic_min(depth[b, col], z)
                        elif z == depth[b, col]:
                            ti.atomic_min(label[b, col], i)


def project(pos: np.ndarray, radius: np.ndarray, direction=(0.0, 1.0, 0.0), pixel: float | None = None,
            bounds: tuple[float, float, float, float] | None = None, period_u: float = 0.0,
            max_pixels: int = 1000) -> Projection:
    """Project spheres (centres `pos` (N, 3) and `radius` (N,), m) along `direction`.

    bounds: the image's (u0, u1, v0, v1) in m (default: the particles' extent); pixel: its size
    in m (default: the longer side over max_pixels); period_u > 0: the particles repeat with that
    period in u (a periodic film's width seen from the side; the image then spans one period
    from u0 and the pixel is adjusted to fit it a whole number of times)."""
    pos, radius = np.asarray(pos, dtype=np.float64).reshape(-1, 3), np.asarray(radius, dtype=np.float64)
    u_ax, v_ax, w_ax = view_axes(direction)
    u, v, w = pos @ u_ax, pos @ v_ax, pos @ w_ax
    if bounds is None:
        bounds = (float((u - radius).min()), float((u + radius).max()), float((v - radius).min()),
                  float((v + radius).max())) if len(pos) else (0.0, 1.0, 0.0, 1.0)
    u0, u1, v0, v1 = (float(b) for b in bounds)
    if period_u > 0:
        u1 = u0 + period_u
    if not (u1 > u0 and v1 > v0):
        raise ValueError(f"projection bounds {bounds!r}: expected u0 < u1 and v0 < v1")
    pixel = float(pixel) if pixel is not None else max(u1 - u0, v1 - v0) / max_pixels
    nu, nv = max(int(math.ceil((u1 - u0) / pixel - 1e-9)), 1), max(int(math.ceil((v1 - v0) / pixel - 1e-9)), 1)
    if period_u > 0:
        pixel = period_u / nu
    near = float((w - radius).min()) if len(pos) else 0.0
    uvw = np.ascontiguousarray(np.column_stack([(u - u0) / pixel, (v - v0) / pixel, (w - near) / pixel]),
                               dtype=np.float32)
    r_px = np.ascontiguousarray(radius / pixel, dtype=np.float32)
    depth = np.full((nv, nu), _FAR, dtype=np.float32)
    label = np.full((nv, nu), np.iinfo(np.int32).max, dtype=np.int32)
    for second in (0, 1):
        _zbuffer(uvw, r_px, len(pos), nu, nv, int(period_u > 0), depth, label, second)
    seen = label != np.iinfo(np.int32).max
    label = np.where(seen, label, -1).astype(np.int32)
    hit = label[seen]
    facing = np.zeros((nv, nu), np.float32)
    facing[seen] = np.clip((uvw[hit, 2] - depth[seen]) / r_px[hit], 0.0, 1.0)
    depth = np.where(seen, depth * np.float32(pixel), np.float32(np.inf)).astype(np.float32)
    return Projection(label, depth, facing, pixel, u0, v0)


def shaded(proj: Projection, colours: np.ndarray, depth_range: float | None = None,
           background=(255, 255, 255)) -> np.ndarray:
    """An RGB image (nv, nu, 3) uint8 of a projection, row 0 at the top (highest v): each
    particle in its colour (`colours` (N, 3), 0..1), lit from the viewer (brightness
    0.35 + 0.65 x facing) and dimmed with depth (to 60 % at `depth_range` m behind the nearest
    surface; default the deepest one seen)."""
    seen = proj.label >= 0
    out = np.empty(proj.label.shape + (3,), np.float32)
    out[:] = np.asarray(background, np.float32) / 255.0
    if seen.any():
        span = float(proj.depth[seen].max()) if depth_range is None else float(depth_range)
        cue = 1.0 - 0.4 * np.clip(proj.depth[seen] / max(span, 1e-300), 0.0, 1.0)
        light = (0.35 + 0.65 * proj.facing[seen]) * cue
        out[seen] = np.asarray(colours, np.float32)[proj.label[seen]] * light[:, None]
    return np.ascontiguousarray((np.clip(out, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)[::-1])


COMPONENT_COLOURS = np.array([[0.27, 0.51, 0.71], [0.93, 0.55, 0.17]])  # A blue, B orange


def particle_colours(component: np.ndarray, aggregate: np.ndarray) -> np.ndarray:
    """(N, 3) colours, 0..1: by component when the particles have two, else by aggregate
    (matplotlib's tab20, aggregate ids scattered over its colours; grey for no aggregate)."""
    from matplotlib import colormaps

    component, aggregate = np.asarray(component), np.asarray(aggregate)
    if len(component) and component.max() > component.min():
        return COMPONENT_COLOURS[np.clip(component, 0, 1)]
    colours = colormaps["tab20"]((aggregate.astype(np.int64) * 7919 % 20) / 19.0)[:, :3]
    colours[aggregate < 0] = 0.6
    return colours


def side_view(pos: np.ndarray, radius: np.ndarray, width: float, z_top: float, colours: np.ndarray,
              max_pixels: int = 1000) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """A periodic film (width `width` in x, m) seen from the side along +y from the substrate to
    z_top (m): the shaded RGB image (row 0 at the top) and its extent (x0, x1, z0, z1) in m."""
    proj = project(pos, radius, (0.0, 1.0, 0.0), bounds=(0.0, width, 0.0, z_top), period_u=width,
                   max_pixels=max_pixels)
    return shaded(proj, colours), proj.extent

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
laterally periodic film wraps in u and v (`period`).
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

_FAR = np.float32(3.0e38)
TILE = 32  # pixels: the particles go to the kernel tile by tile


@dataclass(frozen=True)
class Projection:
    """A z-buffered view. `label` (nv, nu) int32: the particle seen at each pixel (-1: none);
    `depth` (nv, nu) float32: its surface's depth behind the nearest particle surface, m (inf
    where none); `facing` (nv, nu) float32: the component of its surface normal towards the
    viewer, 1 at the disc centre and 0 at its rim (0 where none); `thickness` (nv, nu) float32:
    the summed chord length of all particles along the view through the pixel, m. Row k holds v
    from v0 + k pixel (row 0 is the lowest v), column j u from u0 + j pixel; `pixel` and the
    corner (u0, v0) in m. Per particle: `centres` (N, 2) its (u, v) in m, `radius` (N,) m, and
    `projected` (N,) the pixels its disc covers, hidden or not; `period` (u, v) the periods the
    image wraps with (0: none)."""

    label: np.ndarray
    depth: np.ndarray
    facing: np.ndarray
    thickness: np.ndarray
    pixel: float
    u0: float
    v0: float
    centres: np.ndarray
    radius: np.ndarray
    projected: np.ndarray
    period: tuple[float, float] = (0.0, 0.0)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(u0, u1, v0, v1), m."""
        nv, nu = self.label.shape
        return self.u0, self.u0 + nu * self.pixel, self.v0, self.v0 + nv * self.pixel

    @property
    def visible(self) -> np.ndarray:
        """(N,) the pixels where each particle is seen."""
        seen = self.label[self.label >= 0]
        return np.bincount(seen, minlength=len(self.radius))

    @property
    def visible_fraction(self) -> np.ndarray:
        """(N,) visible over projected pixels (0 for a disc outside the image)."""
        return self.visible / np.maximum(self.projected, 1)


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
def _pixels(uvw: ti.types.ndarray(), radius: ti.types.ndarray(), index: ti.types.ndarray(), n: ti.i32, nu: ti.i32,
            nv: ti.i32, wrap_u: ti.i32, wrap_v: ti.i32, depth: ti.types.ndarray(), label: ti.types.ndarray(),
            cover: ti.types.ndarray(), thick: ti.types.ndarray(), second: ti.i32):
    """One pass over every particle's disc (particle i is number index[i] of the caller's). The
    first: the smallest surface depth per pixel, the chord lengths summed per pixel (pixels) and
    the pixels of each disc; the second: the lowest number at each pixel's smallest depth."""
    for i in range(n):
        u, v, w, r = uvw[i, 0], uvw[i, 1], uvw[i, 2], radius[i]
        a0, a1 = ti.cast(ti.floor(u - r), ti.i32), ti.cast(ti.ceil(u + r), ti.i32)
        b0, b1 = ti.cast(ti.floor(v - r), ti.i32), ti.cast(ti.ceil(v + r), ti.i32)
        covered = 0
        for a in range(a0, a1):
            col = a % nu if wrap_u else a  # Python's modulo: in [0, nu)
            for b in range(b0, b1):
                row = b % nv if wrap_v else b
                du, dv = a + 0.5 - u, b + 0.5 - v
                if 0 <= col < nu and 0 <= row < nv and du * du + dv * dv < r * r:
                    z = _surface(du, dv, r, w)
                    if second == 0:
                        ti.atomic_min(depth[row, col], z)
                        ti.atomic_add(thick[row, col], ti.cast(2.0 * (w - z), ti.f32))
                        covered += 1
                    elif z == depth[row, col]:
                        ti.atomic_min(label[row, col], index[i])
        if second == 0:
            cover[i] = covered


def project(pos: np.ndarray, radius: np.ndarray, direction=(0.0, 1.0, 0.0), pixel: float | None = None,
            bounds: tuple[float, float, float, float] | None = None, period: tuple[float, float] = (0.0, 0.0),
            max_pixels: int = 1000) -> Projection:
    """Project spheres (centres `pos` (N, 3) and `radius` (N,), m) along `direction`.

    bounds: the image's (u0, u1, v0, v1) in m (default: the particles' extent); pixel: its size
    in m (default: the longer side over max_pixels); period (p_u, p_v), > 0: the particles repeat
    with that period in u or v (a periodic film's width from the side, its cell from the top; the
    image then spans one period from u0 or v0 and the pixel is adjusted to fit it a whole number
    of times, the same number along both when both wrap)."""
    pos, radius = np.asarray(pos, dtype=np.float64).reshape(-1, 3), np.asarray(radius, dtype=np.float64)
    u_ax, v_ax, w_ax = view_axes(direction)
    u, v, w = pos @ u_ax, pos @ v_ax, pos @ w_ax
    if bounds is None:
        bounds = (float((u - radius).min()), float((u + radius).max()), float((v - radius).min()),
                  float((v + radius).max())) if len(pos) else (0.0, 1.0, 0.0, 1.0)
    u0, u1, v0, v1 = (float(b) for b in bounds)
    pu, pv = (float(p) for p in period)
    u1, v1 = (u0 + pu if pu > 0 else u1), (v0 + pv if pv > 0 else v1)
    if not (u1 > u0 and v1 > v0):
        raise ValueError(f"projection bounds {bounds!r}: expected u0 < u1 and v0 < v1")
    pixel = float(pixel) if pixel is not None else max(u1 - u0, v1 - v0) / max_pixels
    nu, nv = max(int(math.ceil((u1 - u0) / pixel - 1e-9)), 1), max(int(math.ceil((v1 - v0) / pixel - 1e-9)), 1)
    if pu > 0:
        pixel = pu / nu
        if pv > 0:
            nv = max(int(round(pv / pixel)), 1)
            nu = max(int(round(pu / (pv / nv))), 1)
            pixel = pv / nv
    elif pv > 0:
        pixel = pv / nv
    near = float((w - radius).min()) if len(pos) else 0.0
    uvw = np.column_stack([(u - u0) / pixel, (v - v0) / pixel, (w - near) / pixel])
    # the particles in tiles of TILE x TILE pixels, row by row: neighbouring threads then touch
    # neighbouring pixels (1.7x faster on 600,000 particles than in their own order)
    tile = np.floor(np.mod(uvw[:, :2], [nu if pu > 0 else np.inf, nv if pv > 0 else np.inf]) / TILE)
    order = np.lexsort((tile[:, 0], tile[:, 1])).astype(np.int32)
    sorted_uvw = np.ascontiguousarray(uvw[order], dtype=np.float32)
    r_px = np.ascontiguousarray(radius[order] / pixel, dtype=np.float32)
    depth = np.full((nv, nu), _FAR, dtype=np.float32)
    label = np.full((nv, nu), np.iinfo(np.int32).max, dtype=np.int32)
    covered = np.zeros(len(pos), np.int32)
    thick = np.zeros((nv, nu), np.float32)
    for second in (0, 1):
        _pixels(sorted_uvw, r_px, order, len(pos), nu, nv, int(pu > 0), int(pv > 0), depth, label, covered, thick,
                second)
    cover = np.empty_like(covered)
    cover[order] = covered
    uvw = uvw.astype(np.float32)
    seen = label != np.iinfo(np.int32).max
    label = np.where(seen, label, -1).astype(np.int32)
    hit = label[seen]
    facing = np.zeros((nv, nu), np.float32)
    facing[seen] = np.clip((uvw[hit, 2] - depth[seen]) / (radius[hit] / pixel).astype(np.float32), 0.0, 1.0)
    depth = np.where(seen, depth * np.float32(pixel), np.float32(np.inf)).astype(np.float32)
    return Projection(label, depth, facing, thick * np.float32(pixel), pixel, u0, v0, np.column_stack([u, v]),
                      radius, cover, (pu, pv))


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
    proj = project(pos, radius, (0.0, 1.0, 0.0), bounds=(0.0, width, 0.0, z_top), period=(width, 0.0),
                   max_pixels=max_pixels)
    return shaded(proj, colours), proj.extent


def accessible(proj: Projection, psi: float) -> np.ndarray:
    """(N,) bool: the particles a 2D measurement can use: seen (at least one visible pixel) with a
    visible fraction of at least psi (0: every visible particle; 1: only fully visible ones).
    The others are invisible (no visible pixel) or inaccessible (seen, below psi)."""
    if not 0.0 <= psi <= 1.0:
        raise ValueError(f"psi = {psi!r}: the visible fraction a particle needs, between 0 and 1")
    visible = proj.visible
    return (visible > 0) & (visible >= psi * proj.projected)


def measure_2d(centres: np.ndarray, radius: np.ndarray, component: np.ndarray, period=(0.0, 0.0),
               contact_factor: float = 1.01) -> dict:
    """2D mixing parameters of particles as an image shows them (docs/mixing.md, "2D"): discs of
    `radius` at `centres` (M, 2), m, of `component` (0 = A, 1 = B); `period` (u, v) > 0 where
    the image wraps. Two discs are in 2D contact when their centres are within contact_factor x
    (r_i + r_j) (they touch or overlap). Returns the particle and contact counts, the 2D
    coordination c_2D = 2 contacts / M, the 2D heterogeneous coordination c_Het,2D (A-B contacts,
    2 x their count / M), its ratio to c_2D, and the 2D clusters: groups of one component joined
    by 2D contacts (count, mean size)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    centres, radius = np.asarray(centres, dtype=np.float64).reshape(-1, 2), np.asarray(radius, dtype=np.float64)
    component = np.asarray(component)
    m = len(centres)
    pairs = np.zeros((0, 2), np.int64)
    if m > 1:
        reach = contact_factor * 2.0 * float(radius.max())
        wrap = np.array(period, dtype=np.float64) > 0
        points, box = centres - centres.min(axis=0), np.zeros(2)
        for k in range(2):  # a periodic axis wraps into [0, period); the other one gets a box it never reaches across
            points[:, k] = centres[:, k] % period[k] if wrap[k] else points[:, k]
            box[k] = period[k] if wrap[k] else float(points[:, k].max()) + 4.0 * reach + 1.0
        pairs = cKDTree(points, boxsize=box).query_pairs(reach, output_type="ndarray")
        d = points[pairs[:, 1]] - points[pairs[:, 0]]
        d -= np.where(wrap, box * np.round(d / box), 0.0)
        pairs = pairs[np.linalg.norm(d, axis=1) <= contact_factor * (radius[pairs[:, 0]] + radius[pairs[:, 1]])]
    het = component[pairs[:, 0]] != component[pairs[:, 1]]
    same = pairs[~het]
    graph = coo_matrix((np.ones(len(same)), (same[:, 0], same[:, 1])), shape=(m, m))
    clusters, labels = connected_components(graph, directed=False) if m else (0, np.zeros(0, int))
    c_2d = 2.0 * len(pairs) / m if m else float("nan")
    c_het = 2.0 * float(het.sum()) / m if m else float("nan")
    return {"particles": m, "contacts": int(len(pairs)), "heterogeneous_contacts": int(het.sum()),
            "coordination": c_2d, "c_het": c_het, "c_het_normalised": c_het / c_2d if c_2d > 0 else float("nan"),
            "clusters": int(clusters), "cluster_size": m / clusters if clusters else float("nan")}


def tem_image(proj: Projection, attenuation_length: float = 50e-9) -> np.ndarray:
    """A grey TEM-like bright-field image (nv, nu) uint8, row 0 at the top: the transmitted
    intensity exp(-t / attenuation_length) of the summed particle thickness t along the view
    (mass-thickness contrast; attenuation_length in m)."""
    return np.ascontiguousarray((255.0 * np.exp(-proj.thickness / attenuation_length) + 0.5).astype(np.uint8)[::-1])


def write_images(folder, stem: str, proj: Projection, colours: np.ndarray, attenuation_length: float = 50e-9
                 ) -> list:
    """`<stem>_component.png` (shaded, in the particles' colours), `<stem>_tem.png` (`tem_image`)
    and `<stem>_labels.npy` (the particle seen at each pixel, -1 none; row 0 the lowest v) in
    `folder`; returns the paths."""
    from pathlib import Path

    from PIL import Image

    from taichi_dem.files import atomic_path

    folder = Path(folder)
    out = []
    for name, image in (("component", shaded(proj, colours)), ("tem", tem_image(proj, attenuation_length))):
        path = folder / f"{stem}_{name}.png"
        with atomic_path(path) as tmp:
            Image.fromarray(image).save(tmp, format="png")
        out.append(path)
    path = folder / f"{stem}_labels.npy"
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, proj.label)
    return out + [path]

"""Ballistic deposition of aggregates into a laterally periodic film (hit and stick).

Each aggregate, randomly rotated, enters at a random (x, y) above the film and falls straight
down until its first touch with the film or the substrate z = 0. For a falling particle q and a
film particle j at lateral distance rho < s = placement_factor (R_q + R_j) the touch puts q's
centre at z_j + sqrt(s^2 - rho^2) (exact, periodic in x and y); on the substrate q's centre is
at R_q. The aggregate stops at the highest of these over all its particles: it touches the film
(or the substrate) and overlaps nothing. It is then fixed.

The film lives in a bucket grid of columns x layers whose cell edge is at least the largest
radius sum, so a particle can only touch film particles in the 3 x 3 columns around it. Each
falling particle scans those columns from the top layer down and stops as soon as no deeper
layer can raise its touch height, so the cost per aggregate depends on the roughness of the
film surface, not on the film's size. Buckets have a fixed capacity with an overflow flag; an
overflow re-allocates the grid once (logged) and rebuilds it from the film, never dropping a
particle. Kernel lengths are nm. The grid fields are passed to the kernels as arguments, so kernels
follow a re-allocated grid (attributes of a data-oriented object are fixed at compile time), and
the box, cells, placement factor and seed live in a field (`GridT`), so a process keeps one
depositor per grid size (`depositor_for`) and compiles its kernels once.
"""
import logging
import math
from typing import Callable

import numpy as np
import taichi as ti

from taichi_dem.fieldpool import rounded
from taichi_dem.generation.tunable import _random_rotation, _uniform
from taichi_dem.measure import film_height, unwrapped_positions
from taichi_dem.snapshot import Snapshot

log = logging.getLogger(__name__)


def grid_columns(width_x: float, width_y: float, r_max: float, placement_factor: float,
                 margin: float = 0.0) -> tuple[int, int]:
    """Columns of the bucket grid along x and y: cells at least one largest contact distance
    2 r_max placement_factor (+ margin, nm) wide; at least three each."""
    reach = 2.0 * r_max * placement_factor + margin
    ncx, ncy = int(width_x // reach), int(width_y // reach)
    if ncx < 3 or ncy < 3:
        raise ValueError(f"film box {width_x:g} x {width_y:g} nm is narrower than three largest radius sums "
                         f"({3 * reach:g} nm); widen film.width")
    return ncx, ncy


# a depositor's runtime geometry (nm; `Depositor.configure`)
GridT = ti.types.struct(box=ti.types.vector(2, ti.f64), cell=ti.types.vector(3, ti.f64), ncx=ti.i32, ncy=ti.i32,
                        placement=ti.f64, seed=ti.i32)


@ti.data_oriented
class Depositor:
    """Film particles and their bucket grid (nm). The box, the cells, the placement factor and the
    seed are runtime values (`configure`), so one depositor (and its compiled kernels) serves every
    film that fits (`depositor_for`)."""

    def __init__(self, capacity: int, width_x: float, width_y: float, r_max: float,
                 placement_factor: float = 1.0055, seed: int = 0, bucket: int = 32, layers: int = 64,
                 margin: float = 0.0, columns: tuple[int, int] | None = None):
        """Room for `capacity` particles and a grid of `columns` (at least the box's) columns of
        `layers` layers of `bucket` particles, configured for the box (`configure`)."""
        self.capacity = int(capacity)
        self.pos = ti.Vector.field(3, ti.f64, shape=self.capacity)
        self.rad = ti.field(ti.f64, shape=self.capacity)
        self.agg_pos = ti.Vector.field(3, ti.f64, shape=4096)
        self.agg_rad = ti.field(ti.f64, shape=4096)
        self.drop = ti.field(ti.f64, shape=())
        self.overflow = ti.field(ti.i32, shape=())
        self.grid = GridT.field(shape=())
        ncx, ncy = grid_columns(width_x, width_y, r_max, placement_factor, margin)
        self.columns = columns or (ncx, ncy)
        self.col_top = ti.field(ti.i32, shape=self.columns)
        self.reallocations = 0
        self._allocate(bucket, layers)
        self.configure(width_x, width_y, r_max, placement_factor, seed, margin)

    def fits(self, capacity: int, columns: tuple[int, int]) -> bool:
        return capacity <= self.capacity and all(c <= have for c, have in zip(columns, self.columns))

    def configure(self, width_x: float, width_y: float, r_max: float, placement_factor: float, seed: int,
                  margin: float = 0.0) -> None:
        """A film of box width_x x width_y (nm) of particles of radius at most r_max, touching at
        placement_factor x the radius sum; cells one largest contact distance (+ margin, nm)."""
        self.placement = float(placement_factor)
        self.box = (float(width_x), float(width_y))
        reach = 2.0 * r_max * self.placement + margin  # cells: the largest contact distance (+ a step, nm)
        self.ncx, self.ncy = grid_columns(width_x, width_y, r_max, placement_factor, margin)
        if not self.fits(self.capacity, (self.ncx, self.ncy)):
            raise ValueError(f"a film of {self.ncx} x {self.ncy} columns exceeds the depositor's {self.columns}")
        self.cell = (width_x / self.ncx, width_y / self.ncy, reach)
        self.r_max = float(r_max)
        self.seed = (seed ^ (seed >> 32)) & 0x7FFFFFFF
        self.grid[None] = GridT(box=self.box, cell=self.cell, ncx=self.ncx, ncy=self.ncy, placement=self.placement,
                                seed=self.seed)
        self.n = 0

    def _allocate(self, bucket: int, layers: int) -> None:
        self.bucket, self.layers = int(bucket), int(layers)
        self.count = ti.field(ti.i32, shape=(*self.columns, self.layers))
        self.items = ti.field(ti.i32, shape=(*self.columns, self.layers, self.bucket))

    @ti.func
    def _column(self, x: ti.f64, y: ti.f64):
        g = self.grid[None]
        xw = x - g.box[0] * ti.floor(x / g.box[0])
        yw = y - g.box[1] * ti.floor(y / g.box[1])
        return ti.min(ti.cast(xw / g.cell[0], ti.i32), g.ncx - 1), ti.min(ti.cast(yw / g.cell[1], ti.i32), g.ncy - 1)

    @ti.kernel
    def _place_aggregate(self, m: ti.i32, k: ti.i32, x_at: ti.f64, y_at: ti.f64):
        """Random rotation and lateral position of aggregate number k (particles about their
        centre of mass; x_at, y_at >= 0 fix the position instead); z stays relative."""
        g = self.grid[None]
        s = ti.cast(g.seed, ti.u32)
        rot = _random_rotation(_uniform(s, k, 0, 0, 0, 1), _uniform(s, k, 0, 0, 0, 2), _uniform(s, k, 0, 0, 0, 3))
        x0 = _uniform(s, k, 0, 0, 0, 4) * g.box[0]
        y0 = _uniform(s, k, 0, 0, 0, 5) * g.box[1]
        if x_at >= 0.0:
            x0, y0 = x_at, y_at
            rot = ti.Matrix.identity(ti.f64, 3)
        for q in range(m):
            self.agg_pos[q] = rot @ self.agg_pos[q] + ti.Vector([x0, y0, 0.0])

    @ti.kernel
    def _fall(self, m: ti.i32, count: ti.template(), items: ti.template()):
        """Highest offset that puts every particle of the aggregate at or above its touch height:
        drop = max_q (h_q - z_q), h_q = max(R_q, max_j z_j + sqrt(s^2 - rho^2))."""
        self.drop[None] = -ti.math.inf
        g = self.grid[None]
        for q in range(m):
            p = self.agg_pos[q]
            r = self.agg_rad[q]
            h = r  # the substrate
            cx, cy = self._column(p[0], p[1])
            for ox, oy in ti.static(ti.ndrange((-1, 2), (-1, 2))):
                x = (cx + ox + g.ncx) % g.ncx
                y = (cy + oy + g.ncy) % g.ncy
                layer = self.col_top[x, y]
                while layer >= 0:
                    # a film particle in this layer sits below (layer + 1) * cell, so it can lift
                    # q to at most that plus the largest contact distance
                    if (layer + 1) * g.cell[2] + g.cell[2] <= h:
                        break
                    for b in range(ti.min(count[x, y, layer], items.shape[3])):
                        j = items[x, y, layer, b]
                        d = self.pos[j] - p
                        d[0] -= g.box[0] * ti.round(d[0] / g.box[0])
                        d[1] -= g.box[1] * ti.round(d[1] / g.box[1])
                        s_ = g.placement * (r + self.rad[j])
                        rho2 = d[0] * d[0] + d[1] * d[1]
                        if rho2 < s_ * s_:
                            h = ti.max(h, self.pos[j][2] + ti.sqrt(s_ * s_ - rho2))
                    layer -= 1
            ti.atomic_max(self.drop[None], h - p[2])

    @ti.kernel
    def _commit(self, m: ti.i32, start: ti.i32, count: ti.template(), items: ti.template()):
        """Fix the aggregate at its touch height and file its particles into the grid. One
        aggregate is at most a few hundred particles: a serial loop beats a parallel launch."""
        ti.loop_config(serialize=True)
        for q in range(m):
            i = start + q
            p = self.agg_pos[q] + ti.Vector([0.0, 0.0, self.drop[None]])
            self.pos[i] = p
            self.rad[i] = self.agg_rad[q]
            self._file(i, count, items)

    @ti.func
    def _file(self, i: ti.i32, count: ti.template(), items: ti.template()):
        p = self.pos[i]
        cx, cy = self._column(p[0], p[1])
        cz = ti.cast(p[2] / self.grid[None].cell[2], ti.i32)
        if cz >= count.shape[2]:
            self.overflow[None] = 1
        else:
            # parallel filing: the order inside a bucket varies between runs, but the touch
            # height is a maximum over the bucket, so results do not
            slot = ti.atomic_add(count[cx, cy, cz], 1)
            if slot < items.shape[3]:
                items[cx, cy, cz, slot] = i
            else:
                self.overflow[None] = 1  # count stays above capacity until the grid is regrown
            ti.atomic_max(self.col_top[cx, cy], cz)

    @ti.kernel
    def _top(self, m: ti.i32) -> ti.f64:
        """Highest particle top z + R of the aggregate just fixed."""
        top = -ti.math.inf
        for q in range(m):
            ti.atomic_max(top, self.agg_pos[q][2] + self.drop[None] + self.agg_rad[q])
        return top

    @ti.kernel
    def _refile_all(self, n: ti.i32, count: ti.template(), items: ti.template()):
        for x, y in self.col_top:
            self.col_top[x, y] = -1
        for x, y, z in count:
            count[x, y, z] = 0
        for i in range(n):
            self._file(i, count, items)

    def _grow_grid(self) -> None:
        """One re-allocation with room for the film as it is, then every particle re-filed."""
        pos = self.pos.to_numpy()[: self.n]
        layers_needed = int(pos[:, 2].max() // self.cell[2]) + 1 if self.n else 1
        columns = (np.floor((pos[:, 0] % self.box[0]) / self.cell[0]).clip(0, self.ncx - 1) * self.ncy +
                   np.floor((pos[:, 1] % self.box[1]) / self.cell[1]).clip(0, self.ncy - 1)).astype(np.int64)
        per_cell = np.bincount(columns * (layers_needed + 1) + (pos[:, 2] // self.cell[2]).astype(np.int64),
                               minlength=1).max(initial=1)
        bucket = max(self.bucket, int(per_cell * 1.5) + 1)
        layers = max(self.layers, 2 * layers_needed)
        log.warning("deposition grid overflow (bucket %d, layers %d): re-allocating to bucket %d, layers %d",
                    self.bucket, self.layers, bucket, layers)
        self._allocate(bucket, layers)
        self.reallocations += 1
        self.overflow[None] = 0
        self._refile_all(self.n, self.count, self.items)
        if self.overflow[None]:
            raise RuntimeError("deposition grid still overflows after re-allocation")

    def reset(self) -> None:
        self.n = 0
        self.col_top.fill(-1)
        self.count.fill(0)
        self.overflow[None] = 0

    def deposit(self, pos_nm: np.ndarray, radius_nm: np.ndarray, index: int,
                at: tuple[float, float] | None = None) -> float:
        """Drop one aggregate (positions about its centre of mass), number `index` of the run
        (its rotation and lateral position derive from the seed and the index; `at` = (x, y)
        drops it unrotated there instead); returns the height of its highest particle top (nm)."""
        m = len(radius_nm)
        if m > self.agg_rad.shape[0]:
            raise ValueError(f"aggregate of {m} particles exceeds the depositor's 4096")
        if self.n + m > self.capacity:
            raise ValueError(f"film capacity {self.capacity} exceeded")
        buf = np.zeros((self.agg_rad.shape[0], 3))
        buf[:m] = pos_nm
        self.agg_pos.from_numpy(buf)
        rb = np.zeros(self.agg_rad.shape[0])
        rb[:m] = radius_nm
        self.agg_rad.from_numpy(rb)
        self._place_aggregate(m, index, *(at if at is not None else (-1.0, -1.0)))
        self._fall(m, self.count, self.items)
        self._commit(m, self.n, self.count, self.items)
        self.n += m
        if self.overflow[None]:
            self._grow_grid()
        return float(self._top(m))

    def positions(self) -> np.ndarray:
        return self.pos.to_numpy()[: self.n]


_DEPOSITORS: list[Depositor] = []  # this process's ballistic depositors, reused (`depositor_for`)


def depositor_for(capacity: int, width_x: float, width_y: float, r_max: float, placement_factor: float,
                  seed: int) -> Depositor:
    """The smallest ballistic depositor of this process with room for the film, configured for it
    and reset, else a new one (capacity rounded up to a power of two, columns to a multiple of 8),
    kept for later calls: its kernels compile once (about 4 s), as `tunable.grower_for`'s."""
    columns = grid_columns(width_x, width_y, r_max, placement_factor)
    fitting = [d for d in _DEPOSITORS if d.fits(capacity, columns)]
    if fitting:
        dep = min(fitting, key=lambda d: (d.columns, d.capacity))
        dep.configure(width_x, width_y, r_max, placement_factor, seed)
    else:
        dep = Depositor(rounded(capacity), width_x, width_y, r_max, placement_factor, seed,
                        columns=tuple(-(-c // 8) * 8 for c in columns))
        _DEPOSITORS.append(dep)
    dep.reset()
    return dep


def deposit_film(aggregates: list[tuple[np.ndarray, np.ndarray]], width_x: float, width_y: float,
                 placement_factor: float, seed: int, progress=None,
                 max_height: float | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Deposit aggregates (each (positions about the centre, radii), nm) in order, or
    until a particle top reaches `max_height` (nm); returns film positions and radii (nm),
    aggregate-major, and the number of aggregates deposited."""
    _check_fits(aggregates, width_x, width_y)
    radius = np.concatenate([r for _, r in aggregates])
    dep = depositor_for(len(radius), width_x, width_y, float(radius.max()), placement_factor, seed)
    used = 0
    for k, (p, r) in enumerate(aggregates):
        top = dep.deposit(p, r, k)
        used = k + 1
        if progress is not None:
            progress(used)
        if max_height is not None and top >= max_height:
            break
    return dep.positions(), radius[: dep.n], used


def ballistic(pieces: list[tuple[np.ndarray, np.ndarray]], width_x: float, width_y: float, placement_factor: float,
              seed: int, progress=None, max_height: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`deposit_film` as a transport of `film_of_aggregates`: (positions, radii, the aggregates in the
    order they were deposited)."""
    pos, radius, used = deposit_film(pieces, width_x, width_y, placement_factor, seed, progress, max_height)
    return pos, radius, np.arange(used)


class FilmWidthError(ValueError):
    """An aggregate is wider than the periodic film box."""


def aggregate_pieces(snap: Snapshot) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """(order, pieces): the particles aggregate-major (`snap`'s indices, aggregates by their number)
    and each aggregate made contiguous, its positions about its centre (the mean of its particle
    centres) and radii, nm."""
    order = np.argsort(snap.aggregate, kind="stable")
    pos = unwrapped_positions(snap)[order] * 1e9
    radius = snap.radius[order] * 1e9
    bounds = np.flatnonzero(np.diff(snap.aggregate[order])) + 1
    return order, [(p - p.mean(axis=0), r) for p, r in zip(np.split(pos, bounds), np.split(radius, bounds))]


def film_of_aggregates(snap: Snapshot, width_nm: tuple[float, float], placement_factor: float, seed: int,
                       height_quantile: float, max_height_nm: float | None = None,
                       progress: Callable[[int], None] | None = None,
                       transport: Callable = ballistic) -> tuple[Snapshot, float, int, int]:
    """(film, film height in nm, aggregates deposited, aggregates offered): the aggregates of `snap`
    (`aggregate_pieces`) deposited by `transport` (`ballistic`, or a callable of the same
    signature such as Langevin transport) into a box of width_nm; those above max_height_nm are
    left out with their bridges; the film keeps components, clusters and bonds (renumbered), its
    particles in the order their aggregates arrived; its box is as high as the film plus two largest
    diameters."""
    order, pieces = aggregate_pieces(snap)
    wx, wy = width_nm
    film_pos, film_r, arrived = transport(pieces, wx, wy, placement_factor, seed, progress=progress,
                                          max_height=max_height_nm)
    starts = np.concatenate([[0], np.cumsum([len(r) for _, r in pieces])])
    order = np.concatenate([order[starts[k]:starts[k + 1]] for k in arrived]) if len(arrived) else order[:0]
    n = len(order)
    rank = np.full(snap.n, n, dtype=np.int64)
    rank[order] = np.arange(n)
    keep = (rank[snap.bonds] < n).all(axis=1)
    height = film_height(film_pos, film_r, height_quantile)
    box_z = float((film_pos[:, 2] + film_r).max()) + 2.0 * float(film_r.max())
    film = Snapshot(pos=film_pos * 1e-9, radius=film_r * 1e-9, box=[wx * 1e-9, wy * 1e-9, box_z * 1e-9],
                    component=snap.component[order], aggregate=snap.aggregate[order], cluster=snap.cluster[order],
                    bonds=np.sort(rank[snap.bonds[keep]], axis=1), bond_intact=snap.bond_intact[keep],
                    bond_r=snap.bond_r[keep], bond_length0=snap.bond_length0[keep],
                    meta={**snap.meta, "film_height_m": height * 1e-9})
    return film, height, len(arrived), len(pieces)


def _check_fits(aggregates: list[tuple[np.ndarray, np.ndarray]], width_x: float, width_y: float) -> None:
    """Every aggregate must fit in the box laterally; a wider one would overlap its own periodic image."""
    spans = np.array([np.ptp(p[:, :2], axis=0) + 2.0 * r.max() for p, r in aggregates])
    too_wide = np.flatnonzero((spans[:, 0] > width_x) | (spans[:, 1] > width_y))
    if len(too_wide):
        k = int(too_wide[0])
        raise FilmWidthError(
            f"film.width = [{width_x:g} nm, {width_y:g} nm]: aggregate {k} spans {spans[k, 0]:.1f} nm x "
            f"{spans[k, 1]:.1f} nm and would overlap its own periodic image ({len(too_wide)} aggregates are too "
            f"wide); widen film.width to at least {spans[:, 0].max():.0f} nm x {spans[:, 1].max():.0f} nm or "
            "grow smaller aggregates")


def monte_carlo_porosity(pos_nm: np.ndarray, radius_nm: np.ndarray, box_xy: tuple[float, float], height: float,
                         samples: int, seed: int) -> tuple[float, float]:
    """Porosity of the slab [0, height] by random points: the fraction of points inside no
    sphere, and its binomial standard error. Periodic k-d trees (set-up glue, vectorised)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng([seed, 13])
    pts = rng.uniform(0.0, 1.0, (samples, 3)) * [box_xy[0], box_xy[1], height]
    r_max = float(radius_nm.max())
    lo = min(0.0, float(pos_nm[:, 2].min())) - r_max
    zbox = max(float(pos_nm[:, 2].max()), height) - lo + 3.0 * r_max  # larger than any reach: z never wraps
    wrap = lambda p: np.column_stack([p[:, 0] % box_xy[0], p[:, 1] % box_xy[1], p[:, 2] - lo])  # noqa: E731
    boxsize = [box_xy[0], box_xy[1], zbox]
    near = cKDTree(wrap(pts), boxsize=boxsize).sparse_distance_matrix(
        cKDTree(wrap(pos_nm), boxsize=boxsize), r_max, output_type="ndarray")
    inside = np.zeros(samples, bool)
    hit = near["v"] < radius_nm[near["j"]]
    inside[near["i"][hit]] = True
    phi = 1.0 - inside.mean()
    return float(phi), float(math.sqrt(max(phi * (1 - phi), 1e-300) / samples))

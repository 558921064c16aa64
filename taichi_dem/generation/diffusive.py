"""Diffusive (Brownian) off-lattice cluster-cluster aggregation in a periodic box (DLCA).

Monomers start at random, non-overlapping positions in a cubic box periodic in x, y and z.
Every sweep, each cluster draws a random direction and a step of length

    l_c = l_0 n_c^(-1/(2 Df_ref)),  Df_ref = 1.8

(diffusion coefficient falling as 1/R_c ~ n_c^(-1/Df_ref), step ~ sqrt(D)). Clusters that are
near one another (within the neighbour-list reach of 2 l_0 plus the contact range) do not move in
the same sweep: of each such group only the one with the lowest random priority moves (a
Luby-style independent set), so a moving cluster meets only standing ones. A move is cut at the
first contact, found exactly by ray-casting every particle of the mover against its neighbours
(no tunnelling), where the two spheres are `placement_factor` x (R_i + R_j) apart. Clusters
closer than `contact_factor` x the radius sum stick: each sweep every cluster merges with at
most one other (mutual nearest label, a matching), the non-root shifted by the box vector that
makes the merged cluster contiguous. The run stops when `target_clusters` or fewer remain. The
fractal dimension is an output.

All random numbers come from the counter-based hash of `tunable` (deterministic: same seed, same
result, whatever the thread scheduling). Kernel lengths are nm.
"""
import logging
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti
from scipy.spatial import cKDTree

from taichi_dem.generation.tunable import _uniform, _unit_vector
from taichi_dem.neighbors import NeighborList, separation
from taichi_dem.physics.sinter_bridge import bridge_radius
from taichi_dem.snapshot import Snapshot
from taichi_dem.state import ParticleState

log = logging.getLogger(__name__)
NONE = 2**31 - 1
DF_REF = 1.8


class DiffusionError(RuntimeError):
    """The diffusive aggregation could not reach its target."""


@dataclass(frozen=True)
class DiffusionParams:
    volume_fraction: float = 0.02
    target_clusters: int = 10
    step: float | None = None  # l_0 in nm; None: the mean radius
    placement_factor: float = 1.0055
    contact_factor: float = 1.01
    max_sweeps: int = 200_000
    seed: int = 0


def initial_positions(radius: np.ndarray, box: float, placement: float, seed: int) -> np.ndarray:
    """Uniform random centres in the periodic cube without overlaps: overlapping particles are
    redrawn until none overlaps (vectorised; a dilute box needs a few rounds)."""
    rng = np.random.default_rng([seed, 7])
    pos = rng.uniform(0.0, box, (len(radius), 3))
    for _ in range(1000):
        tree = cKDTree(pos, boxsize=box)
        pairs = tree.query_pairs(2.0 * radius.max() * placement, output_type="ndarray")
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        d -= box * np.round(d / box)
        close = np.linalg.norm(d, axis=1) < placement * (radius[pairs[:, 0]] + radius[pairs[:, 1]])
        redo = np.unique(pairs[close, 1])
        if len(redo) == 0:
            return pos
        pos[redo] = rng.uniform(0.0, box, (len(redo), 3))
    raise DiffusionError("could not place the monomers without overlap: lower the volume fraction")


@ti.data_oriented
class DiffusiveAggregator:
    """Cluster labels and per-cluster move data over a ParticleState (fully periodic box)."""

    def __init__(self, state: ParticleState, params: DiffusionParams, step: float):
        self.state, self.p, self.step = state, params, float(step)
        n = state.capacity
        self.n = state.n
        self.label, self.size, self.prio, self.minprio, self.partner, self.link = \
            (ti.field(ti.i32, shape=n) for _ in range(6))
        self.t_hit = ti.field(ti.f64, shape=n)
        self.direction = ti.Vector.field(3, ti.f64, shape=n)
        self.shift = ti.Vector.field(3, ti.f64, shape=n)
        r_max = float(state.radius.to_numpy()[: self.n].max())
        contact = 2.0 * (params.contact_factor - 1.0) * r_max
        self.nlist = NeighborList.for_state(state, reach=2.0 * self.step + contact, skin=self.step,
                                            pairs_per_particle=8.0, periodic_z=True)
        self._init_labels()

    @ti.kernel
    def _init_labels(self):
        for i in range(self.n):
            self.label[i] = i
            self.size[i] = 1

    @ti.kernel
    def _propose(self, sweep: ti.i32, seed: ti.u32, box: ti.types.vector(3, ti.f64)):
        for c in range(self.n):
            if self.label[c] == c:
                u1 = _uniform(seed, sweep, c, 0, 0, 1)
                u2 = _uniform(seed, sweep, c, 0, 0, 2)
                self.direction[c] = _unit_vector(u1, u2)
                self.t_hit[c] = self.step * ti.pow(ti.cast(self.size[c], ti.f64), -0.5 / DF_REF)
                self.prio[c] = ti.cast(_uniform(seed, sweep, c, 0, 0, 3) * 2147483000.0, ti.i32)
                self.minprio[c] = NONE
                self.partner[c] = NONE
                self.link[c] = NONE

    @ti.kernel
    def _near(self, n_pairs: ti.i32):
        for p in range(n_pairs):
            ci = self.label[self.nlist.pairs[p][0]]
            cj = self.label[self.nlist.pairs[p][1]]
            if ci != cj:
                ti.atomic_min(self.minprio[ci], self.prio[cj])
                ti.atomic_min(self.minprio[cj], self.prio[ci])

    @ti.func
    def _moves(self, c: ti.i32) -> ti.i32:
        return self.prio[c] < self.minprio[c]

    @ti.func
    def _ray(self, xi, u, xj, sigma: ti.f64, box) -> ti.f64:
        """Distance along u at which a sphere from xi first comes within sigma of xj (inf: never)."""
        d = separation(xi, xj, box, True)
        b = d.dot(u)
        c0 = d.dot(d) - sigma * sigma
        t = ti.math.inf
        if b > 0.0:
            disc = b * b - c0
            if disc >= 0.0:
                t = ti.max(b - ti.sqrt(disc), 0.0)
        return t

    @ti.kernel
    def _hits(self, n_pairs: ti.i32, box: ti.types.vector(3, ti.f64)):
        for p in range(n_pairs):
            i, j = self.nlist.pairs[p][0], self.nlist.pairs[p][1]
            ci, cj = self.label[i], self.label[j]
            if ci != cj:
                sigma = self.p.placement_factor * (self.state.radius[i] + self.state.radius[j])
                xi, xj = self.state.pos[i], self.state.pos[j]
                if self._moves(ci):
                    ti.atomic_min(self.t_hit[ci], self._ray(xi, self.direction[ci], xj, sigma, box))
                if self._moves(cj):
                    ti.atomic_min(self.t_hit[cj], self._ray(xj, self.direction[cj], xi, sigma, box))

    @ti.kernel
    def _move(self):
        for i in range(self.n):
            c = self.label[i]
            if self._moves(c):
                self.state.pos[i] += self.t_hit[c] * self.direction[c]

    @ti.func
    def _touch(self, p: ti.i32, box) -> ti.i32:
        i, j = self.nlist.pairs[p][0], self.nlist.pairs[p][1]
        d = separation(self.state.pos[i], self.state.pos[j], box, True)
        return self.label[i] != self.label[j] and \
            d.norm() < self.p.contact_factor * (self.state.radius[i] + self.state.radius[j])

    @ti.kernel
    def _touching(self, n_pairs: ti.i32, box: ti.types.vector(3, ti.f64)) -> ti.i32:
        """Nearest touching label of every cluster; returns the number of touching pairs."""
        count = 0
        for p in range(n_pairs):
            if self._touch(p, box):
                ci = self.label[self.nlist.pairs[p][0]]
                cj = self.label[self.nlist.pairs[p][1]]
                ti.atomic_min(self.partner[ci], cj)
                ti.atomic_min(self.partner[cj], ci)
                count += 1
        return count

    @ti.func
    def _mutual(self, c: ti.i32) -> ti.i32:
        q = self.partner[c]
        return q != NONE and self.partner[q] == c

    @ti.kernel
    def _link(self, n_pairs: ti.i32, box: ti.types.vector(3, ti.f64)):
        """For each mutual pair (root a < b): the lowest touching particle pair, and the box
        vector by which b's particles move to sit next to a's."""
        for p in range(n_pairs):
            if self._touch(p, box):
                ci = self.label[self.nlist.pairs[p][0]]
                cj = self.label[self.nlist.pairs[p][1]]
                if self.partner[ci] == cj and self.partner[cj] == ci:
                    ti.atomic_min(self.link[ti.min(ci, cj)], p)
        for a in range(self.n):
            if self.label[a] == a and self._mutual(a) and a < self.partner[a] and self.link[a] != NONE:
                i, j = self.nlist.pairs[self.link[a]][0], self.nlist.pairs[self.link[a]][1]
                d = self.state.pos[j] - self.state.pos[i]
                image = d - separation(self.state.pos[i], self.state.pos[j], box, True)
                # j's cluster is b when i is in a, otherwise i's is: move b by -image or +image
                self.shift[a] = -image if self.label[i] == a else image

    @ti.kernel
    def _merge(self):
        for i in range(self.n):
            c = self.label[i]
            q = self.partner[c]
            if self._mutual(c) and q < c and self.link[q] != NONE:
                self.state.pos[i] += self.shift[q]
                self.label[i] = q

    @ti.kernel
    def _count(self) -> ti.i32:
        for c in range(self.n):
            self.size[c] = 0
        for i in range(self.n):
            ti.atomic_add(self.size[self.label[i]], 1)
        roots = 0
        for c in range(self.n):
            if self.label[c] == c:
                roots += 1
        return roots

    def run(self, progress=None) -> int:
        """Sweep until at most target_clusters remain; returns the number of sweeps."""
        box = tuple(float(b) for b in self.state.box)
        seed = (self.p.seed ^ (self.p.seed >> 32)) & 0x7FFFFFFF
        clusters = self.n
        for sweep in range(self.p.max_sweeps):
            if clusters <= self.p.target_clusters:
                return sweep
            if sweep == 0 or self.nlist.needs_rebuild(self.state):
                self.nlist.build(self.state)
            m = self.nlist.n_pairs
            self._propose(sweep, seed, box)
            self._near(m)
            self._hits(m, box)
            self._move()
            if self._touching(m, box):
                self._link(m, box)
                self._merge()
                clusters = self._count()
                if progress is not None:
                    progress(self.n - clusters)
        raise DiffusionError(f"{clusters} clusters left after {self.p.max_sweeps} sweeps (target "
                             f"{self.p.target_clusters}); raise aggregates.diffusive.max_sweeps or the volume fraction")


def diffuse(radius_nm: np.ndarray, params: DiffusionParams, progress=None) -> tuple[Snapshot, dict]:
    """Run DLCA for monomers of the given radii (nm); returns the state (SI: aggregate = cluster,
    positions contiguous per cluster, box = the periodic cube) and run statistics."""
    radius_nm = np.asarray(radius_nm, np.float64)
    volume = (4.0 / 3.0 * math.pi * radius_nm**3).sum() / params.volume_fraction
    box = volume ** (1.0 / 3.0)
    pos = initial_positions(radius_nm, box, params.placement_factor, params.seed)
    state = ParticleState.from_snapshot(Snapshot(pos=pos * 1e-9, radius=radius_nm * 1e-9, box=[box * 1e-9] * 3))
    step = params.step if params.step is not None else float(radius_nm.mean())
    agg = DiffusiveAggregator(state, params, step)
    sweeps = agg.run(progress)
    label = agg.label.to_numpy()[: agg.n]
    _, aggregate = np.unique(label, return_inverse=True)
    agg.nlist.build(state)
    bonds = agg.nlist.touching(state, params.contact_factor)
    bonds = bonds[label[bonds[:, 0]] == label[bonds[:, 1]]]
    snap = state.to_snapshot()
    return Snapshot(pos=snap.pos, radius=snap.radius, box=snap.box, aggregate=aggregate.astype(np.int32),
                    bonds=bonds, bond_r=bridge_radius(snap.radius[bonds[:, 0]], snap.radius[bonds[:, 1]]),
                    meta={"generator": "diffusive", "seed": params.seed}), \
        {"sweeps": sweeps, "box_nm": box, "step_nm": step}

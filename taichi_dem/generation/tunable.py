"""Tunable particle-cluster + cluster-cluster aggregation (Filippov et al. 2000), in Taichi kernels.

Each aggregate of N_p particles (radii sampled beforehand, mean radius a) is split into
N_c = ceil(N_p / N_pc) clusters of nearly equal size. The target law is

    N = kf (Rg / a)^Df,   Rg^2 = (1/N) sum |r_i - r_cm|^2 + a^2

(point-mass radius of gyration plus a^2, README, Aggregates). Both stages place the newcomer at
the centre distance that makes the grown object obey the law exactly, using the *actual* radius of
gyration of what is already there (so errors of earlier steps never accumulate):

- PCA, particle n joining a cluster of n-1 (point-mass Rg^2 = p):
  Gamma^2 = n/(n-1) [n a^2 (n/kf)^(2/Df) - (n-1) p - n a^2]; particles 1 and 2 simply touch.
- CCA, cluster 2 (N2, Rg2) joining aggregate 1 (N1, Rg1), clusters in order:
  Gamma^2 = a^2 (N1+N2)^2/(N1 N2) ((N1+N2)/kf)^(2/Df) - (N1+N2)/N2 Rg1^2 - (N1+N2)/N1 Rg2^2.

A trial picks a contact partner (and, for CCA, an orientation and a partner in cluster 2) and puts
the newcomer where it touches that partner at `placement_factor` x the radius sum while its centre
of mass lies at Gamma; it is valid when no pair is closer than `overlap_factor` x the radius sum.
Many trials of every growing cluster or aggregate run in one kernel launch; the lowest-numbered
valid trial wins, so the result does not depend on thread scheduling. Random numbers come from a
counter-based hash of (seed, attempt, item, step, round, trial), never from a shared generator.
An aggregate whose step finds no valid trial within `max_rounds` launches is regrown from scratch
(a restart, counted); after `max_restarts` the target is declared unreachable.
"""
import logging
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from taichi_dem.fieldpool import padded, rounded
from taichi_dem.state import CapacityError

log = logging.getLogger(__name__)

TRIAL_NONE = 2**30  # "no valid trial" in the per-item minimum
PENDING, DONE, FAILED = 0, 1, 2


class GrowthError(RuntimeError):
    """The requested fractal law cannot be met (within the bounded number of restarts)."""


@dataclass(frozen=True)
class GrowthParams:
    """Static parameters of one growth run (lengths in the caller's unit, consistently)."""

    fractal_dimension: float = 1.8
    prefactor: float = 1.3
    placement_factor: float = 1.0055
    overlap_factor: float = 1.001
    trials: int = 32
    max_rounds: int = 64
    max_restarts: int = 20
    seed: int = 0


# ----------------------------------------------------------------------------- random numbers

@ti.func
def _mix(x: ti.u32) -> ti.u32:
    """lowbias32 integer hash (Wellons)."""
    x ^= x >> ti.u32(16)
    x *= ti.u32(0x7FEB352D)
    x ^= x >> ti.u32(15)
    x *= ti.u32(0x846CA68B)
    x ^= x >> ti.u32(16)
    return x


@ti.func
def _uniform(seed: ti.u32, a: ti.i32, b: ti.i32, c: ti.i32, d: ti.i32, e: ti.i32) -> ti.f64:
    """Uniform number in [0, 1) from the counter (seed, a, b, c, d, e): 53 random bits."""
    h = _mix(seed ^ ti.u32(0x9E3779B9))
    h = _mix(h ^ ti.cast(a, ti.u32))
    h = _mix(h ^ ti.cast(b, ti.u32))
    h = _mix(h ^ ti.cast(c, ti.u32))
    h = _mix(h ^ ti.cast(d, ti.u32))
    hi = _mix(h ^ ti.cast(e, ti.u32))
    lo = _mix(hi ^ ti.u32(0x68E31DA4))
    return (ti.cast(hi >> ti.u32(5), ti.f64) * 67108864.0 + ti.cast(lo >> ti.u32(6), ti.f64)) / 9007199254740992.0


# ----------------------------------------------------------------------------- geometry

@ti.func
def _perpendicular_basis(e):
    a = ti.Vector([1.0, 0.0, 0.0], dt=ti.f64)
    if ti.abs(e[0]) > 0.9:
        a = ti.Vector([0.0, 1.0, 0.0], dt=ti.f64)
    e1 = (a - a.dot(e) * e).normalized()
    return e1, e.cross(e1)


@ti.func
def _unit_vector(u1: ti.f64, u2: ti.f64):
    z = 2.0 * u1 - 1.0
    s = ti.sqrt(ti.max(0.0, 1.0 - z * z))
    phi = 2.0 * math.pi * u2
    return ti.Vector([s * ti.cos(phi), s * ti.sin(phi), z], dt=ti.f64)


@ti.func
def _circle_point(c1, r1: ti.f64, c2, r2: ti.f64, phi: ti.f64):
    """A point at distance r1 from c1 and r2 from c2 (on the circle where the two spheres meet),
    at angle phi around the line c1-c2. The caller guarantees |r1 - r2| <= |c2 - c1| <= r1 + r2."""
    dv = c2 - c1
    d = dv.norm()
    e = dv / d
    x = (d * d + r1 * r1 - r2 * r2) / (2.0 * d)
    h = ti.sqrt(ti.max(r1 * r1 - x * x, 0.0))
    e1, e2 = _perpendicular_basis(e)
    return c1 + x * e + h * (ti.cos(phi) * e1 + ti.sin(phi) * e2)


@ti.func
def _random_rotation(u1: ti.f64, u2: ti.f64, u3: ti.f64):
    """Uniformly distributed rotation matrix (Shoemake's quaternion method)."""
    a = ti.sqrt(1.0 - u1)
    b = ti.sqrt(u1)
    x, y = a * ti.sin(2.0 * math.pi * u2), a * ti.cos(2.0 * math.pi * u2)
    z, w = b * ti.sin(2.0 * math.pi * u3), b * ti.cos(2.0 * math.pi * u3)
    return ti.Matrix([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]], dt=ti.f64)


@ti.func
def _rotation_between(u, v):
    """Rotation matrix taking unit vector u onto unit vector v (Rodrigues)."""
    k = u.cross(v)
    s2 = k.dot(k)
    c = u.dot(v)
    eye = ti.Matrix.identity(ti.f64, 3)
    r = eye
    if s2 > 1e-24:
        kx = ti.Matrix([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]], dt=ti.f64)
        r = eye + kx + kx @ kx * ((1.0 - c) / s2)
    elif c < 0.0:  # opposite: half turn about any perpendicular axis
        e1, _ = _perpendicular_basis(u)
        r = 2.0 * e1.outer_product(e1) - eye
    return r


# ----------------------------------------------------------------------------- the grower

@ti.data_oriented
class TunableGrower:
    """Fields for growing many aggregates at once; kernel lengths in the caller's unit (nm)."""

    def __init__(self, particles: int, clusters: int, aggregates: int):
        """Fields for up to `particles` particles in `clusters` clusters and `aggregates`
        aggregates. Counts and parameters are runtime values, so one grower (and its compiled
        kernels) serves any ensemble that fits (`fits`, `load`)."""
        f64, i32 = ti.f64, ti.i32
        self.capacity = (max(int(particles), 1), max(int(clusters), 1), max(int(aggregates), 1))
        p, c, a = self.capacity
        q = c  # pairs of a level: at most half the clusters
        self.pos = ti.Vector.field(3, f64, shape=p)
        self.rad = ti.field(f64, shape=p)
        self.c_start, self.c_size, self.c_agg, self.c_n, self.c_best = (ti.field(i32, shape=c) for _ in range(5))
        self.c_cm = ti.Vector.field(3, f64, shape=c)
        self.c_pm, self.c_dev = (ti.field(f64, shape=c) for _ in range(2))
        self.a_start, self.a_size, self.a_status, self.a_attempt = (ti.field(i32, shape=a) for _ in range(4))
        self.a_mean_r = ti.field(f64, shape=a)
        self.a_cm = ti.Vector.field(3, f64, shape=a)
        self.q_agg, self.q_start, self.q_size_a, self.q_size_b, self.q_best, self.q_done = \
            (ti.field(i32, shape=q) for _ in range(6))
        self.q_cm_a, self.q_cm_b = (ti.Vector.field(3, f64, shape=q) for _ in range(2))
        self.q_pm_a, self.q_pm_b, self.q_dev = (ti.field(f64, shape=q) for _ in range(3))
        # runtime counts and parameters
        self.nc, self.na, self.nt, self.seed = (ti.field(i32, shape=()) for _ in range(4))
        self.df, self.kf, self.place, self.overlap = (ti.field(f64, shape=()) for _ in range(4))
        self.pair_capacity = q
        self.a_touching = ti.field(i32, shape=a)
        self.a_touch_start = ti.field(i32, shape=a)
        self._allocate_touching(4 * p)

    def _allocate_touching(self, capacity: int) -> None:
        self.touch_capacity = int(capacity)
        self.touching = ti.Vector.field(2, ti.i32, shape=self.touch_capacity)

    def fits(self, n_particles: int, n_clusters: int, n_aggregates: int) -> bool:
        return all(x <= cap for x, cap in zip((n_particles, n_clusters, n_aggregates), self.capacity))

    def load(self, radius: np.ndarray, cluster_sizes: list[np.ndarray], params: GrowthParams) -> None:
        """Set up an ensemble: radii (aggregate-major, cluster-major) and each aggregate's
        cluster sizes."""
        n_clusters = np.array([len(c) for c in cluster_sizes])
        sizes = np.concatenate(cluster_sizes).astype(np.int64)
        agg_sizes = np.array([c.sum() for c in cluster_sizes], dtype=np.int64)
        n, nc, na = len(radius), len(sizes), len(cluster_sizes)
        if not self.fits(n, nc, na):
            raise CapacityError(f"{n} particles, {nc} clusters, {na} aggregates exceed the grower's "
                                f"capacity {self.capacity}")
        self.p = params
        self.n, self.n_clusters, self.n_aggregates = n, nc, na
        self.max_cluster = int(sizes.max())
        agg_start = np.concatenate([[0], np.cumsum(agg_sizes)[:-1]])
        aggregate_of = np.repeat(np.arange(na), agg_sizes)
        p_cap, c_cap, a_cap = self.capacity
        self.rad.from_numpy(padded(radius, p_cap, np.float64))
        self.c_start.from_numpy(padded(np.concatenate([[0], np.cumsum(sizes)[:-1]]), c_cap))
        self.c_size.from_numpy(padded(sizes, c_cap))
        self.c_agg.from_numpy(padded(np.repeat(np.arange(na), n_clusters), c_cap))
        self.a_start.from_numpy(padded(agg_start, a_cap))
        self.a_size.from_numpy(padded(agg_sizes, a_cap))
        self.a_mean_r.from_numpy(padded(np.bincount(aggregate_of, radius, minlength=na) / agg_sizes, a_cap,
                                         np.float64))
        self.a_status.fill(PENDING)
        self.a_attempt.fill(0)
        self.levels = pairing_levels(cluster_sizes)
        self.nc[None], self.na[None], self.nt[None] = nc, na, params.trials
        self.seed[None] = (params.seed ^ (params.seed >> 32)) & 0x7FFFFFFF
        self.df[None], self.kf[None] = params.fractal_dimension, params.prefactor
        self.place[None], self.overlap[None] = params.placement_factor, params.overlap_factor
        self.restarts = np.zeros(na, np.int64)

    # --- shared parameters of the law
    @ti.func
    def _law_rg2(self, n: ti.f64, a: ti.f64) -> ti.f64:
        """Target Rg^2 = a^2 (n/kf)^(2/Df)."""
        return a * a * ti.pow(n / self.kf[None], 2.0 / self.df[None])

    @ti.func
    def _seed(self) -> ti.u32:
        return ti.cast(self.seed[None], ti.u32)

    # --- PCA
    @ti.kernel
    def _reset(self):
        """Clusters of pending aggregates back to one particle at the origin."""
        for c in range(self.nc[None]):
            if self.a_status[self.c_agg[c]] == PENDING:
                self.c_n[c] = 1
                self.pos[self.c_start[c]] = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
                self.c_cm[c] = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
                self.c_pm[c] = 0.0

    @ti.func
    def _pca_gamma2(self, c: ti.i32, n: ti.i32) -> ti.f64:
        a = self.a_mean_r[self.c_agg[c]]
        nf = ti.cast(n, ti.f64)
        return nf / (nf - 1.0) * (nf * self._law_rg2(nf, a) - (nf - 1.0) * self.c_pm[c] - nf * a * a)

    @ti.func
    def _pca_candidate(self, c: ti.i32, n: ti.i32, rnd: ti.i32, t: ti.i32):
        """Trial t of placing particle n of cluster c: (|Gamma - Gamma_law|, position).

        The newcomer touches a random partner k at dc, so its distance from the centre of mass
        lies in [|rho_k - dc|, rho_k + dc]. Every fourth trial takes the law distance (clamped to
        that range), the others a random distance in it; the valid trial nearest the law wins.
        Clusters thus follow the law as far as their sizes allow (a cluster of particles much
        larger or smaller than the aggregate's mean radius cannot follow it exactly); the CCA
        steps use actual radii of gyration, so every aggregate of two or more clusters obeys it."""
        agg = self.c_agg[c]
        att = self.a_attempt[agg]
        s = self._seed()
        start = self.c_start[c]
        new = start + n - 1
        key = n * 4096 + rnd
        u0 = _uniform(s, att, start, key, t, 0)
        u1 = _uniform(s, att, start, key, t, 1)
        u2 = _uniform(s, att, start, key, t, 2)
        u3 = _uniform(s, att, start, key, t, 3)
        dev = 0.0
        p = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        if n == 2:  # particles 1 and 2 touch
            p = self.pos[start] + self.place[None] * (self.rad[start] + self.rad[new]) * _unit_vector(u0, u1)
        else:
            g_law = ti.sqrt(ti.max(self._pca_gamma2(c, n), 0.0))
            k = start + ti.min(ti.cast(u0 * (n - 1), ti.i32), n - 2)
            dc = self.place[None] * (self.rad[k] + self.rad[new])
            rho = (self.pos[k] - self.c_cm[c]).norm()
            g_lo, g_hi = ti.abs(rho - dc), rho + dc
            g = ti.min(ti.max(g_law, g_lo), g_hi)
            if t % 4 != 0:
                g = g_lo + u3 * (g_hi - g_lo)
            dev = ti.abs(g - g_law)
            p = _circle_point(self.c_cm[c], g, self.pos[k], dc, 2.0 * math.pi * u2)
        return dev, p

    @ti.func
    def _free_of_overlap(self, p, r: ti.f64, lo: ti.i32, hi: ti.i32) -> ti.i32:
        ok = 1
        for m in range(lo, hi):
            d = (p - self.pos[m]).norm()
            if d < self.overlap[None] * (r + self.rad[m]):
                ok = 0
                break
        return ok

    @ti.func
    def _pca_active(self, c: ti.i32, n: ti.i32) -> ti.i32:
        return self.a_status[self.c_agg[c]] == PENDING and self.c_size[c] >= n and self.c_n[c] == n - 1

    @ti.func
    def _pca_valid(self, c: ti.i32, n: ti.i32, p) -> ti.i32:
        start = self.c_start[c]
        return self._free_of_overlap(p, self.rad[start + n - 1], start, start + n - 1)

    @ti.kernel
    def _pca_trials(self, n: ti.i32, rnd: ti.i32):
        """Per cluster: the smallest law deviation of a valid trial, then the lowest trial number
        with that deviation (two order-independent minima: deterministic)."""
        for c in range(self.nc[None]):
            self.c_best[c] = TRIAL_NONE
            self.c_dev[c] = ti.math.inf
        for c, t in ti.ndrange(self.nc[None], self.nt[None]):
            if self._pca_active(c, n):
                dev, p = self._pca_candidate(c, n, rnd, t)
                if self._pca_valid(c, n, p):
                    ti.atomic_min(self.c_dev[c], dev)
        for c, t in ti.ndrange(self.nc[None], self.nt[None]):
            if self._pca_active(c, n):
                dev, p = self._pca_candidate(c, n, rnd, t)
                if dev == self.c_dev[c] and self._pca_valid(c, n, p):
                    ti.atomic_min(self.c_best[c], t)

    @ti.kernel
    def _pca_commit(self, n: ti.i32, rnd: ti.i32, last_round: ti.i32) -> ti.i32:
        """Place the winners; returns how many clusters still wait for particle n."""
        waiting = 0
        for c in range(self.nc[None]):
            if self._pca_active(c, n):
                if self.c_best[c] < TRIAL_NONE:
                    _, p = self._pca_candidate(c, n, rnd, self.c_best[c])
                    start = self.c_start[c]
                    self.pos[start + n - 1] = p
                    self.c_n[c] = n
                    cm = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
                    for m in range(start, start + n):
                        cm += self.pos[m]
                    cm /= n
                    pm = 0.0
                    for m in range(start, start + n):
                        pm += (self.pos[m] - cm).norm_sqr()
                    self.c_cm[c] = cm
                    self.c_pm[c] = pm / n
                elif last_round == 1:
                    self.a_status[self.c_agg[c]] = FAILED
                else:
                    waiting += 1
        return waiting

    # --- CCA: hierarchical pairing of neighbouring groups (clusters, then merged pairs)
    def _load_pairs(self, pairs: "Pairs") -> None:
        m = len(pairs.agg)
        for field, values in ((self.q_agg, pairs.agg), (self.q_start, pairs.start), (self.q_size_a, pairs.size_a),
                              (self.q_size_b, pairs.size_b)):
            field.from_numpy(padded(values, self.pair_capacity))
        self.n_pairs = m

    @ti.func
    def _group_stats(self, lo: ti.i32, size: ti.i32):
        cm = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        for m in range(lo, lo + size):
            cm += self.pos[m]
        cm /= size
        pm = 0.0
        for m in range(lo, lo + size):
            pm += (self.pos[m] - cm).norm_sqr()
        return cm, pm / size

    @ti.kernel
    def _pair_stats(self, n_pairs: ti.i32):
        for q in range(n_pairs):
            lo = self.q_start[q]
            self.q_cm_a[q], self.q_pm_a[q] = self._group_stats(lo, self.q_size_a[q])
            self.q_cm_b[q], self.q_pm_b[q] = self._group_stats(lo + self.q_size_a[q], self.q_size_b[q])

    @ti.func
    def _cca_candidate(self, q: ti.i32, level: ti.i32, rnd: ti.i32, t: ti.i32):
        """Trial t of joining group B of pair q onto group A: (|Gamma - Gamma_law|, rotation of B,
        new centre of mass of B); the deviation is +inf for a trial without a geometry.

        A random orientation of B and random partners i in A and j in B; B is put where j
        touches i at dc and the centres of mass are Gamma apart. Gamma is the law distance;
        below the last level three trials in four take a random distance that the chosen
        partners can reach, so that pairs whose law distance is out of reach (two single
        particles, or small groups of particles much smaller than the aggregate's mean radius)
        join as near the law as they can. The last level, which makes the aggregate, is exact."""
        agg = self.q_agg[q]
        a = self.a_mean_r[agg]
        n1 = ti.cast(self.q_size_a[q], ti.f64)
        n2 = ti.cast(self.q_size_b[q], ti.f64)
        nt = n1 + n2
        g2 = a * a * nt * nt / (n1 * n2) * ti.pow(nt / self.kf[None], 2.0 / self.df[None]) \
            - nt / n2 * (self.q_pm_a[q] + a * a) - nt / n1 * (self.q_pm_b[q] + a * a)
        g_law = ti.sqrt(ti.max(g2, 0.0))
        st = self._seed()
        key = (level + 64) * 4096 + rnd
        u = ti.Vector([_uniform(st, self.a_attempt[agg], self.q_start[q], key, t, 8 + k)
                       for k in ti.static(range(9))])
        rot = _random_rotation(u[0], u[1], u[2])
        lo_b = self.q_start[q] + self.q_size_a[q]
        i = self.q_start[q] + ti.min(ti.cast(u[3] * n1, ti.i32), self.q_size_a[q] - 1)
        j = lo_b + ti.min(ti.cast(u[4] * n2, ti.i32), self.q_size_b[q] - 1)
        cm1 = self.q_cm_a[q]
        xi = self.pos[i]
        bj = rot @ (self.pos[j] - self.q_cm_b[q])
        rho1 = (xi - cm1).norm()
        rho2 = bj.norm()
        dc = self.place[None] * (self.rad[i] + self.rad[j])
        # reachable centre distances for these partners
        g_min = ti.max(0.0, ti.max(rho1 - dc - rho2, ti.max(dc - rho1 - rho2, rho2 - rho1 - dc)))
        g_max = rho1 + dc + rho2
        exact_only = self.q_size_a[q] + self.q_size_b[q] == self.a_size[agg]  # this pair makes the aggregate
        g = g_law
        if not exact_only and t % 4 != 0:
            g = g_min + u[8] * (g_max - g_min)
        dev = ti.math.inf
        cm2 = ti.Vector([0.0, 0.0, 0.0], dt=ti.f64)
        full = rot
        t_lo = ti.max(ti.abs(rho1 - dc), ti.abs(g - rho2))
        t_hi = ti.min(rho1 + dc, g + rho2)
        if (g2 > 0.0 or not exact_only) and t_lo <= t_hi:
            dist = t_lo + u[5] * (t_hi - t_lo)  # |P - cm1|, P the new centre of particle j
            p = xi + dc * _unit_vector(u[5], u[6])
            if rho1 > 1e-12 * a:
                p = _circle_point(cm1, dist, xi, dc, 2.0 * math.pi * u[6])
            if (p - cm1).norm() > 1e-12 * a:
                dev = ti.abs(g - g_law)
                cm2 = p
                if rho2 > 1e-12 * a:
                    cm2 = _circle_point(cm1, g, p, rho2, 2.0 * math.pi * u[7])
                    full = _rotation_between(bj / rho2, (p - cm2).normalized()) @ rot
        return dev, full, cm2

    @ti.func
    def _cca_active(self, q: ti.i32) -> ti.i32:
        return self.a_status[self.q_agg[q]] == PENDING and self.q_done[q] == 0

    @ti.func
    def _cca_valid(self, q: ti.i32, rot, cm2) -> ti.i32:
        """No particle of the moved group B overlaps group A."""
        ok = 1
        lo = self.q_start[q]
        lo_b = lo + self.q_size_a[q]
        for m in range(lo_b, lo_b + self.q_size_b[q]):
            if ok == 1:
                ok = self._free_of_overlap(cm2 + rot @ (self.pos[m] - self.q_cm_b[q]), self.rad[m], lo, lo_b)
        return ok

    @ti.kernel
    def _cca_trials(self, n_pairs: ti.i32, level: ti.i32, rnd: ti.i32):
        """Per pair: smallest deviation of a valid trial, then the lowest trial with it."""
        for q in range(n_pairs):
            self.q_best[q] = TRIAL_NONE
            self.q_dev[q] = ti.math.inf
        for q, t in ti.ndrange(n_pairs, self.nt[None]):
            if self._cca_active(q):
                dev, rot, cm2 = self._cca_candidate(q, level, rnd, t)
                if dev < ti.math.inf and self._cca_valid(q, rot, cm2) == 1:
                    ti.atomic_min(self.q_dev[q], dev)
        for q, t in ti.ndrange(n_pairs, self.nt[None]):
            if self._cca_active(q):
                dev, rot, cm2 = self._cca_candidate(q, level, rnd, t)
                if dev == self.q_dev[q] and dev < ti.math.inf and self._cca_valid(q, rot, cm2) == 1:
                    ti.atomic_min(self.q_best[q], t)

    @ti.kernel
    def _cca_commit(self, n_pairs: ti.i32, level: ti.i32, rnd: ti.i32, last_round: ti.i32) -> ti.i32:
        waiting = 0
        for q in range(n_pairs):
            if self._cca_active(q):
                if self.q_best[q] < TRIAL_NONE:
                    _, rot, cm2 = self._cca_candidate(q, level, rnd, self.q_best[q])
                    lo_b = self.q_start[q] + self.q_size_a[q]
                    for m in range(lo_b, lo_b + self.q_size_b[q]):
                        self.pos[m] = cm2 + rot @ (self.pos[m] - self.q_cm_b[q])
                    self.q_done[q] = 1
                elif last_round == 1:
                    self.a_status[self.q_agg[q]] = FAILED
                else:
                    waiting += 1
        return waiting

    @ti.kernel
    def _finish(self):
        """Pending aggregates that got through every step are done (their centre of mass kept);
        failed ones go back to pending for a restart."""
        for a in range(self.na[None]):
            if self.a_status[a] == PENDING:
                self.a_status[a] = DONE
                self.a_cm[a], _ = self._group_stats(self.a_start[a], self.a_size[a])
            elif self.a_status[a] == FAILED:
                self.a_status[a] = PENDING
                self.a_attempt[a] += 1

    # --- contacts
    @ti.func
    def _touches(self, i: ti.i32, j: ti.i32, factor: ti.f64) -> ti.i32:
        return (self.pos[i] - self.pos[j]).norm() < factor * (self.rad[i] + self.rad[j])

    @ti.kernel
    def _count_touching(self, factor: ti.f64):
        for a in range(self.na[None]):
            lo = self.a_start[a]
            hi = lo + self.a_size[a]
            count = 0
            for i in range(lo, hi):
                for j in range(i + 1, hi):
                    count += self._touches(i, j, factor)
            self.a_touching[a] = count

    @ti.kernel
    def _fill_touching(self, factor: ti.f64, touching: ti.template()):
        for a in range(self.na[None]):
            lo = self.a_start[a]
            hi = lo + self.a_size[a]
            k = self.a_touch_start[a]
            for i in range(lo, hi):
                for j in range(i + 1, hi):
                    if self._touches(i, j, factor):
                        touching[k] = ti.Vector([i, j])
                        k += 1

    def touching_pairs(self, factor: float) -> np.ndarray:
        """Pairs (i < j, sorted) of the same aggregate whose centre distance is below factor x the
        radius sum: the sinter bridges. All pairs of each aggregate, aggregates in parallel."""
        self._count_touching(factor)
        counts = self.a_touching.to_numpy()[: self.n_aggregates].astype(np.int64)
        total = int(counts.sum())
        if total > self.touch_capacity:
            log.warning("touching-pair buffer overflow: %d pairs for capacity %d; re-allocating", total,
                        self.touch_capacity)
            self._allocate_touching(2 * total)
        self.a_touch_start.from_numpy(padded(np.concatenate([[0], np.cumsum(counts)[:-1]]), self.capacity[2]))
        self._fill_touching(factor, self.touching)
        return self.touching.to_numpy()[:total].astype(np.int64)

    # --- driver
    def _rounds(self, trials, commit, *args) -> None:
        for rnd in range(self.p.max_rounds):
            trials(*args, rnd)
            if commit(*args, rnd, int(rnd == self.p.max_rounds - 1)) == 0:
                break

    def grow(self, progress=None) -> np.ndarray:
        """Grow every aggregate; returns positions (n, 3), each aggregate centred on its centre
        of mass. Raises GrowthError when an aggregate cannot be grown within the restarts."""
        for attempt in range(self.p.max_restarts + 1):
            pending = self.a_status.to_numpy()[: self.n_aggregates] == PENDING
            if not pending.any():
                break
            if attempt:
                self.restarts[pending] += 1
            self._reset()
            for n in range(2, self.max_cluster + 1):
                self._rounds(self._pca_trials, self._pca_commit, n)
            for level, pairs in enumerate(self.levels):
                self._load_pairs(pairs)
                self.q_done.fill(0)
                self._pair_stats(self.n_pairs)
                self._rounds(self._cca_trials, self._cca_commit, self.n_pairs, level)
            self._finish()
            if progress is not None:
                progress(int((self.a_status.to_numpy()[: self.n_aggregates] == DONE).sum()))
        status = self.a_status.to_numpy()[: self.n_aggregates]
        if (status != DONE).any():
            bad = np.flatnonzero(status != DONE)
            sizes = self.a_size.to_numpy()[bad]
            raise GrowthError(
                f"{len(bad)} of {self.n_aggregates} aggregates (sizes {sorted(set(sizes.tolist()))[:8]}) could not be "
                f"grown with Df = {self.p.fractal_dimension}, kf = {self.p.prefactor} after {self.p.max_restarts} "
                "restarts: the law N = kf (Rg/a)^Df cannot be met by touching spheres of these sizes. "
                "Choose Df and kf nearer the usual 1.6-2.2 and 1.0-2.0, or raise aggregates.max_restarts")
        pos = self.pos.to_numpy()[: self.n]
        na = self.n_aggregates
        return pos - np.repeat(self.a_cm.to_numpy()[:na], self.a_size.to_numpy()[:na], axis=0)


@dataclass(frozen=True)
class Pairs:
    """One CCA level: pair q joins group B (the `size_b` particles after group A) onto group A
    (`size_a` particles from `start`) of aggregate `agg`."""

    agg: np.ndarray
    start: np.ndarray
    size_a: np.ndarray
    size_b: np.ndarray


def pairing_levels(cluster_sizes: list[np.ndarray]) -> list[Pairs]:
    """CCA levels: at each level neighbouring groups of an aggregate are joined in pairs
    (0+1, 2+3, ...; an odd last group waits), until each aggregate is one group. Vectorised
    over aggregates."""
    agg = np.repeat(np.arange(len(cluster_sizes)), [len(c) for c in cluster_sizes])
    size = np.concatenate(cluster_sizes).astype(np.int64) if cluster_sizes else np.zeros(0, np.int64)
    start = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    levels = []
    while len(agg) and np.any(agg[1:] == agg[:-1]):
        first = np.concatenate([[True], agg[1:] != agg[:-1]])
        rank = np.arange(len(agg)) - np.maximum.accumulate(np.where(first, np.arange(len(agg)), 0))
        has_next = np.concatenate([agg[1:] == agg[:-1], [False]])
        a_side = (rank % 2 == 0) & has_next
        idx = np.flatnonzero(a_side)
        levels.append(Pairs(agg[idx].astype(np.int32), start[idx].astype(np.int32),
                            size[idx].astype(np.int32), size[idx + 1].astype(np.int32)))
        keep = ~np.concatenate([[False], a_side[:-1]])  # drop the B side of every pair
        merged = size.copy()
        merged[idx] += size[idx + 1]
        agg, start, size = agg[keep], start[keep], merged[keep]
    return levels


_GROWERS: list["TunableGrower"] = []  # this process's growers, reused (`grower_for`)


def grower_for(particles: int, clusters: int, aggregates: int) -> TunableGrower:
    """The smallest grower of this process with room for the ensemble, else a new one (capacities
    rounded up to powers of two, at least 64), kept for later calls. A grower's kernels compile
    (or load from the offline cache: about 20 s of AST transformation and compilation) once per
    grower, and its counts and parameters are runtime values, so every later ensemble that fits
    reuses them; which grower grows an ensemble does not change the result (each load resets
    what the kernels read)."""
    fitting = [g for g in _GROWERS if g.fits(particles, clusters, aggregates)]
    if fitting:
        return min(fitting, key=lambda g: g.capacity)
    grower = TunableGrower(*(rounded(max(int(x), 64)) for x in (particles, clusters, aggregates)))
    _GROWERS.append(grower)
    return grower


def split_clusters(n_particles: int, cluster_size: int) -> np.ndarray:
    """Sizes of the ceil(N_p / N_pc) nearly equal PCA clusters of an aggregate (larger first)."""
    n_c = -(-n_particles // cluster_size)
    base, extra = divmod(n_particles, n_c)
    return np.array([base + 1] * extra + [base] * (n_c - extra), dtype=np.int64)


def grow_aggregates(radius_nm: np.ndarray, aggregate_sizes: np.ndarray, cluster_size: int,
                    params: GrowthParams, contact_factor: float = 1.01,
                    progress=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Grow aggregates of the given sizes from the radii (nm, aggregate-major, cluster-major).
    Returns positions (nm, each aggregate about its centre of mass), the touching pairs inside
    aggregates (centre distance < contact_factor x radius sum) and restarts per aggregate (a
    copy: the grower, this process's `grower_for`, serves later calls)."""
    clusters = [split_clusters(int(n), cluster_size) for n in aggregate_sizes]
    n_clusters = sum(len(c) for c in clusters)
    grower = grower_for(len(radius_nm), n_clusters, len(clusters))
    grower.load(np.asarray(radius_nm, np.float64), clusters, params)
    pos = grower.grow(progress)
    return pos, grower.touching_pairs(contact_factor), grower.restarts.copy()

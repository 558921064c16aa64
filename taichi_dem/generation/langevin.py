"""Langevin deposition (docs/deposition.md): aggregates travel to the film as rigid
bodies under drift and Brownian motion and stick where they first touch it.

Each aggregate k has a translational friction f (kg/s), mass m, moment of inertia I (isotropic,
about its centre of mass) and mobility radius r_m; in a gas at temperature T its velocity u
relaxes to the drift v (toward the substrate) in tau = m / f with thermal spread sigma = sqrt(kT / m)
(an Ornstein-Uhlenbeck process, D = kT / f), its angular velocity likewise in tau_r = I / f_r,
f_r = (4/3) r_m^2 f (the ratio of a sphere's rotational to translational friction). Each step is the
exact solution of that process over dt (Chandrasekhar 1943; `ou_coefficients`): with w = tau u
(nm) and h = dt / tau,

    x <- x + v dt + (1 - e^-h) w + a xi_1,          w <- e^-h w + b_1 xi_1 + b_2 xi_2,

a^2 = s^2 (2h - 3 + 4e^-h - e^-2h), b_1 = s (1 - e^-h)^2 / sqrt(.), b_1^2 + b_2^2 = s^2 (1 - e^-2h),
s = sigma tau, so any dt is exact for the free motion and dt only sets how finely the path is
checked for contacts: near the film, dt is the largest with an RMS displacement of every particle
(translation, and rotation at the farthest particle) of at most `step` smallest radii; away from
it, steps grow by factors of 4 while their displacement stays below a quarter of the clearance
above the highest film particle under the aggregate (a height map of the columns) and of two
columns. Each step's straight per-particle segments are swept against the film (the bucket grid
of `Depositor`, exact first contact of a segment with a sphere s = placement (R_i + R_j) or with the
substrate z = R), and the rigid pose at the contact is found by bisection, so the aggregate
touches without overlap.

`batch` aggregates are in the gas at once, one GPU/CPU thread each, stepped `steps_per_launch` at a
time; between launches the arrived ones stick in the order (launch, index), which is the arrival
order and makes the film deterministic. They do not meet in flight (a dilute aerosol); one that
finds itself inside an aggregate stuck since the last launch, or that arrives on top of one stuck
in the same launch, is launched again on its next random stream (counted as `relaunches`).
Aggregates enter at random (x, y) with a uniformly random orientation (for attempt 0 the draws of
the ballistic `Depositor`), their lowest point `gap` above the film's highest top, and are
reflected at that height (it rises with the film). With zero temperature and batch 1 the
aggregates fall straight down and the film is the ballistic film (tested).
"""
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import taichi as ti

from taichi_dem.generation.deposition import Depositor
from taichi_dem.generation.tunable import _mix, _random_rotation, _uniform
from taichi_dem.units import BOLTZMANN

LEVELS = 12  # step sizes dt_0 x 4^j far from the film
MARGIN = 16  # the grid's reach beyond contact, in shortest steps' RMS particle displacement (2 step)
COEFFICIENTS = 12  # per level: dt, e, a, b1, b2, drift, reach; rotation e, a, b1, b2, reach
FLYING, ARRIVED, INSIDE, IDLE, LOST = 0, 1, 2, 3, 4
STEP, PROBE, BISECT = 0, 1, 2  # what an iteration of `_fly` does


@dataclass(frozen=True)
class Transport:
    """The aggregates' transport, one entry per aggregate (SI): friction f (kg/s), mass (kg), moment of
    inertia about the centre of mass (kg m^2, the mean of the tensor's diagonal), mobility radius
    r_m (m); drift speed toward the substrate (m/s); gas temperature (K)."""

    friction: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    radius: np.ndarray
    drift: np.ndarray
    temperature: float

    @property
    def diffusion(self) -> np.ndarray:
        """D = kT / f, m^2/s."""
        return BOLTZMANN * self.temperature / self.friction

    @property
    def peclet(self) -> np.ndarray:
        """Pe = v r_m / D: drift against diffusion over one mobility radius (infinite at T = 0)."""
        with np.errstate(divide="ignore"):
            return self.drift * self.radius / self.diffusion

    @property
    def relaxation_time(self) -> np.ndarray:
        """tau = m / f, s."""
        return self.mass / self.friction


def _g(h: np.ndarray) -> np.ndarray:
    """2h - 3 + 4 e^-h - e^-2h without its cancellation at small h (series below h = 0.05)."""
    h = np.asarray(h, dtype=np.float64)
    series = h**3 * (2 / 3 + h * (-1 / 2 + h * (7 / 30 + h * (-1 / 12 + h * (31 / 1260 - h / 160)))))
    em = np.expm1(-np.maximum(h, 0.05))
    direct = 2.0 * np.maximum(h, 0.05) + 2.0 * em - em * em
    return np.where(h < 0.05, series, direct)


def mean_square_step(scale: np.ndarray, tau: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Mean square displacement per component over dt of the stationary process:
    2 s^2 (h - 1 + e^-h), s = sigma tau (the square of `scale`'s unit)."""
    h = np.asarray(dt) / np.asarray(tau)
    small = h < 1e-4
    hs = np.where(small, 1.0, h)
    value = np.where(small, h * h / 2 - h**3 / 6, hs + np.expm1(-hs))
    return 2.0 * np.asarray(scale) ** 2 * value


def ou_coefficients(scale: np.ndarray, tau: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, ...]:
    """(e^-h, a, b_1, b_2) of the exact step (module docstring); a, b in `scale`'s unit."""
    h = np.asarray(dt, dtype=np.float64) / np.asarray(tau, dtype=np.float64)
    e = np.exp(-h)
    g = _g(h)
    one_e = -np.expm1(-h)
    b1 = np.where(g > 0, scale * one_e**2 / np.sqrt(np.where(g > 0, g, 1.0)), 0.0)
    b2_sq = -np.expm1(-2.0 * h) - np.where(g > 0, one_e**4 / np.where(g > 0, g, 1.0), 0.0)
    return e, scale * np.sqrt(g), b1, scale * np.sqrt(np.maximum(b2_sq, 0.0))


def _largest_dt(rms: Callable[[np.ndarray], np.ndarray], limit: float, size: int) -> np.ndarray:
    """Per aggregate the largest dt in [1e-18, 1e3] s with rms(dt) <= limit (rms rises with dt): bisection
    on ln dt, vectorised over the aggregates."""
    lo, hi = np.full(size, math.log(1e-18)), np.full(size, math.log(1e3))
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        ok = rms(np.exp(mid)) <= limit
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    return np.exp(lo)


def step_table(transport: Transport, rho_max_nm: np.ndarray, step_nm: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, LEVELS, COEFFICIENTS) per-aggregate step coefficients in nm, s and rad, and (K, 2) the scales
    s = sigma tau of translation (nm) and rotation (rad): dt_0 the largest
    step whose RMS displacement plus drift (translation) and whose RMS rotation times the farthest
    particle's distance rho_max are each at most step_nm; level j steps dt_0 4^j, its `reach` the RMS
    displacement plus drift and that of the rotation at rho_max (for choosing levels)."""
    kt = BOLTZMANN * transport.temperature
    tau = transport.relaxation_time
    scale = np.sqrt(kt / transport.mass) * tau * 1e9  # nm
    tau_r = transport.inertia / (4.0 / 3.0 * transport.radius**2 * transport.friction)
    scale_r = np.sqrt(kt / transport.inertia) * tau_r  # rad
    drift = transport.drift * 1e9  # nm/s
    rms = lambda dt: np.sqrt(3.0 * mean_square_step(scale, tau, dt)) + drift * dt  # noqa: E731
    rms_rot = lambda dt: rho_max_nm * np.sqrt(3.0 * mean_square_step(scale_r, tau_r, dt))  # noqa: E731
    k = len(tau)
    if np.any((scale == 0) & (drift == 0)):
        raise ValueError("an aggregate has neither drift nor diffusion: it would never arrive")
    dt0 = np.minimum(_largest_dt(rms, step_nm, k), _largest_dt(rms_rot, step_nm, k))
    table = np.zeros((k, LEVELS, COEFFICIENTS))
    for j in range(LEVELS):
        dt = dt0 * 4.0**j
        e, a, b1, b2 = ou_coefficients(scale, tau, dt)
        er, ar, br1, br2 = ou_coefficients(scale_r, tau_r, dt)
        table[:, j] = np.column_stack([dt, e, a, b1, b2, drift * dt, rms(dt), er, ar, br1, br2, rms_rot(dt)])
    return table, np.column_stack([scale, scale_r])


@ti.func
def _stream(s: ti.u32, k: ti.i32, attempt: ti.i32, n: ti.i32) -> ti.u32:
    """The hash of the counter (seed, aggregate, attempt, step): the root of a step's random numbers."""
    return _mix(_mix(_mix(_mix(s ^ ti.u32(0x9E3779B9)) ^ ti.cast(k, ti.u32)) ^ ti.cast(attempt, ti.u32)) ^
                ti.cast(n, ti.u32))


@ti.func
def _unit(h: ti.u32, d: ti.i32) -> ti.f64:
    """Uniform number in [0, 1) number d of the stream h: 53 random bits from two more hashes."""
    hi = _mix(h ^ (ti.cast(d, ti.u32) * ti.u32(0x85EBCA6B) + ti.u32(0x27D4EB2F)))
    lo = _mix(hi ^ ti.u32(0x68E31DA4))
    return (ti.cast(hi >> ti.u32(5), ti.f64) * 67108864.0 + ti.cast(lo >> ti.u32(6), ti.f64)) / 9007199254740992.0


@ti.func
def _normal(h: ti.u32, d: ti.i32) -> ti.math.vec2:
    """Two independent standard normals, numbers 2d and 2d + 1 of the stream h (Box-Muller)."""
    u1, u2 = _unit(h, 2 * d), _unit(h, 2 * d + 1)
    rad = ti.sqrt(-2.0 * ti.log(1.0 - u1))
    return ti.Vector([rad * ti.cos(2.0 * math.pi * u2), rad * ti.sin(2.0 * math.pi * u2)], dt=ti.f64)


@ti.func
def _normals3(h: ti.u32, d: ti.i32):
    """Two independent standard normal 3-vectors (pairs d, d + 1, d + 2 of the stream h)."""
    p, q, r = _normal(h, d), _normal(h, d + 1), _normal(h, d + 2)
    return ti.Vector([p[0], p[1], q[0]], dt=ti.f64), ti.Vector([q[1], r[0], r[1]], dt=ti.f64)


@ti.func
def _rotation(theta):
    """Rotation matrix of the rotation vector theta (Rodrigues; series below 1e-6 rad)."""
    angle = theta.norm()
    k = ti.Matrix([[0.0, -theta[2], theta[1]], [theta[2], 0.0, -theta[0]], [-theta[1], theta[0], 0.0]], dt=ti.f64)
    sa, ca = 1.0 - angle * angle / 6.0, 0.5 - angle * angle / 24.0
    if angle > 1e-6:
        sa, ca = ti.sin(angle) / angle, (1.0 - ti.cos(angle)) / (angle * angle)
    return ti.Matrix.identity(ti.f64, 3) + sa * k + ca * (k @ k)


@ti.data_oriented
class LangevinDepositor(Depositor):
    """A `Depositor` whose aggregates arrive by Langevin transport (module docstring). Kernel units
    nm, s, rad."""

    def __init__(self, bodies: list[tuple[np.ndarray, np.ndarray]], bounds: np.ndarray, table: np.ndarray,
                 scales: np.ndarray, width_x: float,
                 width_y: float, placement_factor: float, seed: int, batch: int, gap_nm: float, step_nm: float):
        radius = np.concatenate([r for _, r in bodies])
        # the grid sees every film particle `margin` beyond contact: cells one contact distance + margin
        self.margin = MARGIN * 2.0 * step_nm
        super().__init__(len(radius), width_x, width_y, float(radius.max()), placement_factor, seed,
                         margin=self.margin)
        k = len(bodies)
        counts = np.array([len(r) for _, r in bodies])
        self.gap = float(gap_nm)
        self.batch = int(batch)
        self.body = ti.Vector.field(3, ti.f64, shape=len(radius))
        self.body_r = ti.field(ti.f64, shape=len(radius))
        self.body.from_numpy(np.concatenate([p for p, _ in bodies]))
        self.body_r.from_numpy(radius)
        self.start = ti.field(ti.i32, shape=k)
        self.count_of = ti.field(ti.i32, shape=k)
        self.start.from_numpy(np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int32))
        self.count_of.from_numpy(counts.astype(np.int32))
        self.bound = ti.field(ti.f64, shape=k)
        self.bound.from_numpy(np.asarray(bounds, dtype=np.float64))  # bounding radii about the centres
        self.coef = ti.field(ti.f64, shape=(k, LEVELS, COEFFICIENTS))
        self.coef.from_numpy(table)
        self.scale = ti.field(ti.f64, shape=(k, 2))  # s = sigma tau of translation (nm) and rotation (rad)
        self.scale.from_numpy(scales)
        self.top = ti.field(ti.f64, shape=())  # the film's highest particle top (0: the substrate)
        self.col_z = ti.field(ti.f64, shape=(self.ncx, self.ncy))  # each column's highest particle top
        self.reach = 2 * max(self.cell[0], self.cell[1])  # how far a long step may go: two columns
        # Taichi's CPU backend hands a parallel loop out in blocks of a few hundred iterations (measured:
        # 256 iterations run on one thread, 1024 on two), so a batch of 20 would fly on one thread: on
        # CPU the slot loop runs over `spread` iterations per slot, the first of them doing the work
        self.spread = 256 if ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64) else 1
        w = self.batch
        self.agg = ti.field(ti.i32, shape=w)
        self.attempt = ti.field(ti.i32, shape=w)
        self.status = ti.field(ti.i32, shape=w)
        self.steps = ti.field(ti.i32, shape=w)
        self.time = ti.field(ti.f64, shape=w)
        self.launch_z = ti.field(ti.f64, shape=w)
        self.com = ti.Vector.field(3, ti.f64, shape=w)
        self.w = ti.Vector.field(3, ti.f64, shape=w)
        self.psi = ti.Vector.field(3, ti.f64, shape=w)
        self.rot = ti.Matrix.field(3, 3, ti.f64, shape=w)
        self.fallbacks = ti.field(ti.i32, shape=())
        self.gap_min = ti.field(ti.f64, shape=())

    # ------------------------------------------------------------------ per-particle geometry
    @ti.func
    def _layers(self, z: ti.f64, count: ti.template()):
        cz = ti.cast(ti.floor(z / self.cell[2]), ti.i32)
        return ti.max(cz - 1, 0), ti.min(cz + 1, count.shape[2] - 1)

    @ti.func
    def _sweep(self, p0, d, r: ti.f64, t_best: ti.f64, g_best: ti.f64, count: ti.template(), items: ti.template()):
        """(t, g): the first t in [0, 1] at which the sphere of radius r moving p0 -> p0 + d touches the
        film or the substrate (t_best if none earlier; 0 if it starts inside), and its clearance at
        p0 + d (at most g_best)."""
        # beyond the 27 cells around p0 no film particle is nearer to p0 + d than margin - |d|
        t_min, g = t_best, ti.min(g_best, ti.min(p0[2] + d[2] - r, self.margin - d.norm()))
        if p0[2] < r:
            t_min = 0.0
        elif p0[2] + d[2] < r:
            t_min = ti.min(t_min, (p0[2] - r) / -d[2])
        a = d.dot(d)
        cx, cy = self._column(p0[0], p0[1])
        z_lo, z_hi = self._layers(p0[2], count)
        for o in range(9):  # the 3 x 3 columns around (a loop, not unrolled: compile time)
            x = (cx + o // 3 - 1 + self.ncx) % self.ncx
            y = (cy + o % 3 - 1 + self.ncy) % self.ncy
            for layer in range(z_lo, ti.min(z_hi, self.col_top[x, y]) + 1):
                for b in range(ti.min(count[x, y, layer], items.shape[3])):
                    j = items[x, y, layer, b]
                    e = p0 - self.pos[j]
                    e[0] -= self.box[0] * ti.round(e[0] / self.box[0])
                    e[1] -= self.box[1] * ti.round(e[1] / self.box[1])
                    s_ = self.placement * (r + self.rad[j])
                    g = ti.min(g, (e + d).norm() - s_)
                    c = e.dot(e) - s_ * s_
                    bq = 2.0 * d.dot(e)
                    if c < 0.0:
                        t_min = 0.0
                    elif bq < 0.0 and a > 0.0:
                        disc = bq * bq - 4.0 * a * c
                        if disc >= 0.0:
                            t_min = ti.min(t_min, (-bq - ti.sqrt(disc)) / (2.0 * a))
        return t_min, g

    @ti.func
    def _first_touch(self, k: ti.i32, com, rot, com1, rot1, count: ti.template(), items: ti.template()):
        """(t, g): the first t of the step's straight per-particle segments touching the film (2 if
        none) and the particles' clearance at the step's end."""
        t, g = 2.0, ti.math.inf
        for q in range(self.start[k], self.start[k] + self.count_of[k]):
            p0 = com + rot @ self.body[q]
            t, g = self._sweep(p0, com1 + rot1 @ self.body[q] - p0, self.body_r[q], t, g, count, items)
        return t, g

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _launch(self, slot: ti.i32, k: ti.i32, attempt: ti.i32):
        """Aggregate k enters: random orientation and (x, y) (attempt 0: the ballistic draws), lowest
        point `gap` above the film top, Maxwellian velocity and angular velocity."""
        s = ti.cast(self.seed, ti.u32)
        rot = _random_rotation(_uniform(s, k, attempt, 0, 0, 1), _uniform(s, k, attempt, 0, 0, 2),
                               _uniform(s, k, attempt, 0, 0, 3))
        x0 = _uniform(s, k, attempt, 0, 0, 4) * self.box[0]
        y0 = _uniform(s, k, attempt, 0, 0, 5) * self.box[1]
        self.rot[slot] = rot
        self.com[slot] = ti.Vector([x0, y0, self.top[None] + self.gap + self.bound[k]])
        self.launch_z[slot] = self.com[slot][2]
        v, om = _normals3(_stream(s, k, attempt, -1), 0)
        self.w[slot] = v * self.scale[k, 0]
        self.psi[slot] = om * self.scale[k, 1]
        self.agg[slot], self.attempt[slot] = k, attempt
        self.status[slot], self.steps[slot], self.time[slot] = FLYING, 0, 0.0

    @ti.func
    def _level(self, k: ti.i32, clearance: ti.f64) -> ti.i32:
        """The longest step whose displacement is at most a quarter of the clearance and of `reach`."""
        j = 0
        for i in range(1, LEVELS):
            if self.coef[k, i, 6] <= 0.25 * ti.min(clearance, self.reach):
                j = i
        return j

    @ti.func
    def _near_level(self, k: ti.i32, gap: ti.f64) -> ti.i32:
        """Near the film: the longest step whose particle displacement (translation and rotation) is
        at most a quarter of the particles' clearance `gap` (known up to the grid's margin)."""
        j = 0
        for i in range(1, LEVELS):
            if self.coef[k, i, 6] + self.coef[k, i, 11] <= 0.25 * ti.min(gap, self.margin):
                j = i
        return j

    @ti.func
    def _surface(self, k: ti.i32, com) -> ti.f64:
        """The film's highest particle top under the disc of radius bound + `reach` around com: a
        step of at most `reach` keeps the aggregate over it."""
        h = 0.0
        span = self.bound[k] + self.reach + self.cell[2]  # + a contact distance: spheres filed next door
        x0, y0 = self._column(com[0] - span, com[1] - span)
        nx = ti.min(ti.cast(2.0 * span / self.cell[0], ti.i32) + 2, self.ncx)
        ny = ti.min(ti.cast(2.0 * span / self.cell[1], ti.i32) + 2, self.ncy)
        for o in range(nx * ny):
            h = ti.max(h, self.col_z[(x0 + o // ny) % self.ncx, (y0 + o % ny) % self.ncy])
        return h

    @ti.kernel
    def _fly(self, steps: ti.i32, max_steps: ti.i32, count: ti.template(), items: ti.template()):
        """Up to `steps` iterations of every flying slot (one thread per slot). An iteration takes a step,
        or near the film first probes the particles' clearance, or takes one bisection halving toward the
        rigid pose of a contact; the three share one call of `_first_touch` (one inlined copy of the grid
        search: a third of the compile time)."""
        s = ti.cast(self.seed, ti.u32)
        touch = (self.placement - 1.0) * 2.0 * self.r_max  # a particle touches below top + this
        for slot in range(self.batch):
            if self.status[slot] == FLYING:
                k, attempt = self.agg[slot], self.attempt[slot]
                com, w, psi, rot = self.com[slot], self.w[slot], self.psi[slot], self.rot[slot]
                n, time, status = self.steps[slot], self.time[slot], FLYING
                gap = -1.0  # the particles' clearance at the current pose, when known
                mode, lo, hi, halvings, t_line = STEP, 0.0, 0.0, 0, 0.0
                j = 0
                dx, dtheta, w1, psi1 = ti.math.vec3(0.0), ti.math.vec3(0.0), w, psi
                com1, rot1 = com, rot
                for _ in range(steps):
                    a_com, a_rot, b_com, b_rot = com, rot, com, rot  # the segment `_first_touch` sweeps
                    search = True
                    if mode == STEP:
                        top = self._surface(k, com)  # the film under the aggregate (0: the substrate)
                        j = self._level(k, com[2] - self.bound[k] - top - touch)
                        h = _stream(s, k, attempt, n)
                        near, fell_back = j == 0, False
                        if not near and com[2] + (1.0 - self.coef[k, j, 1]) * w[2] + \
                                self.coef[k, j, 2] * _normal(h, 1)[0] - self.coef[k, j, 5] - self.bound[k] < top + touch:
                            # a long step that would end at the film: taken again near it, on fresh draws
                            near, fell_back = True, True
                        xi1, xi2 = _normals3(h, ti.select(fell_back, 6, 0))  # _normal(h, 1)[0] is xi1[2]
                        z1, z2 = _normals3(h, ti.select(fell_back, 9, 3))
                        if near and gap < 0.0:
                            mode = PROBE  # this iteration: the clearance at the pose (a null segment)
                        else:
                            if near:  # as long as a quarter of the particles' clearance allows
                                j = self._near_level(k, gap)
                            if fell_back:
                                ti.atomic_add(self.fallbacks[None], 1)
                            dx = (1.0 - self.coef[k, j, 1]) * w + self.coef[k, j, 2] * xi1
                            dx[2] -= self.coef[k, j, 5]
                            w1 = self.coef[k, j, 1] * w + self.coef[k, j, 3] * xi1 + self.coef[k, j, 4] * xi2
                            dtheta = (1.0 - self.coef[k, j, 7]) * psi + self.coef[k, j, 8] * z1
                            psi1 = self.coef[k, j, 7] * psi + self.coef[k, j, 9] * z1 + self.coef[k, j, 10] * z2
                            com1, rot1 = com + dx, _rotation(dtheta) @ rot
                            b_com, b_rot = com1, rot1
                            search = near
                    else:  # BISECT: the rigid pose at t (first the straight segments' t, then 1)
                        t = 0.5 * (lo + hi)
                        if halvings == 0:
                            t = t_line
                        elif halvings == 1:
                            t = 1.0
                        a_com, a_rot = com + t * dx, _rotation(t * dtheta) @ rot
                        b_com, b_rot = a_com, a_rot
                        t_line = t
                    take = not search  # take the step now
                    if search:
                        t_hit, g = self._first_touch(k, a_com, a_rot, b_com, b_rot, count, items)
                        if mode == PROBE:
                            gap, mode = g, STEP
                            if g <= 0.0 or t_hit == 0.0:  # inside an aggregate that stuck since the last launch
                                status = INSIDE
                                break
                        elif mode == STEP:
                            if t_hit == 0.0:
                                status = INSIDE
                                break
                            if t_hit <= 1.0:
                                mode, halvings, t_line, lo, hi = BISECT, 0, t_hit, 0.0, 0.0
                            else:
                                take, gap = True, g
                        else:  # bisection: clear at lo, touching at hi
                            clear = g > 0.0
                            if halvings >= 2:
                                if clear:
                                    lo = t_line
                                else:
                                    hi = t_line
                            elif not clear:
                                hi, halvings = t_line, 1  # touching at t_line (or at 1): halve from here
                            elif halvings == 1:
                                take, mode, gap = True, STEP, -1.0  # the rigid motion misses: a plain step
                            halvings += 1
                            if halvings >= 42 and mode == BISECT:
                                time += lo * self.coef[k, j, 0]
                                com, rot = com + lo * dx, _rotation(lo * dtheta) @ rot
                                status = ARRIVED
                                break
                    if take:
                        n += 1
                        time += self.coef[k, j, 0]
                        com, rot, w, psi = com1, rot1, w1, psi1
                        ceiling = self.top[None] + self.gap + self.bound[k]
                        if com[2] > ceiling:
                            com[2] = 2.0 * ceiling - com[2]
                            w[2] = -w[2]
                            gap = -1.0
                        if not search:
                            gap = -1.0
                        com[0] -= self.box[0] * ti.floor(com[0] / self.box[0])
                        com[1] -= self.box[1] * ti.floor(com[1] / self.box[1])
                        if n >= max_steps:
                            status = LOST
                            break
                # an unfinished probe or bisection is done again from the saved pose at the next launch
                self.com[slot], self.w[slot], self.psi[slot], self.rot[slot] = com, w, psi, rot
                self.steps[slot], self.time[slot], self.status[slot] = n, time, status

    @ti.kernel
    def _clearance(self, slot: ti.i32, count: ti.template(), items: ti.template()) -> ti.f64:
        """Clearance of the slot's pose from the film as it is now (negative: it overlaps)."""
        _, g = self._first_touch(self.agg[slot], self.com[slot], self.rot[slot], self.com[slot], self.rot[slot],
                                 count, items)
        return g

    @ti.kernel
    def _stick(self, slot: ti.i32, start: ti.i32, count: ti.template(), items: ti.template()):
        """Fix the slot's aggregate in its pose and file its particles (serial: a few hundred)."""
        ti.loop_config(serialize=True)
        k = self.agg[slot]
        for q in range(self.count_of[k]):
            i = start + q
            b = self.start[k] + q
            self.pos[i] = self.com[slot] + self.rot[slot] @ self.body[b]
            self.rad[i] = self.body_r[b]
            ti.atomic_max(self.top[None], self.pos[i][2] + self.rad[i])
            cx, cy = self._column(self.pos[i][0], self.pos[i][1])
            ti.atomic_max(self.col_z[cx, cy], self.pos[i][2] + self.rad[i])
            self._file(i, count, items)

    # ------------------------------------------------------------------ host loop
    def run(self, steps_per_launch: int, max_steps: int, max_height: float | None = None,
            progress: Callable[[int], None] | None = None) -> "Arrivals":
        """Deposit every aggregate (or until a particle top reaches max_height, nm); the arrivals in
        the order they stuck."""
        k_total = self.start.shape[0]
        self.reset()
        self.top[None] = 0.0
        self.col_z.fill(0.0)
        self.status.fill(IDLE)
        order, steps, time, relaunches = [], np.zeros(k_total, np.int64), np.zeros(k_total), np.zeros(k_total, int)
        launch_z = np.zeros(k_total)
        next_k, attempts, slot_of = 0, np.zeros(k_total, np.int32), {}
        done = False
        while not done:
            status = self.status.to_numpy()
            for slot in np.flatnonzero(status == IDLE):
                if next_k < k_total:
                    self._launch(int(slot), next_k, 0)
                    slot_of[int(slot)] = next_k
                    next_k += 1
            if not slot_of:
                break
            self._fly(int(steps_per_launch), int(max_steps), self.count, self.items)
            status, agg = self.status.to_numpy(), self.agg.to_numpy()
            if (status == LOST).any():
                k = int(agg[np.flatnonzero(status == LOST)[0]])
                raise LostAggregateError(k, max_steps)
            for slot in sorted(np.flatnonzero((status == ARRIVED) | (status == INSIDE)), key=lambda s: agg[s]):
                slot, k = int(slot), int(agg[slot])
                if status[slot] == ARRIVED and self._clearance(slot, self.count, self.items) >= -1e-9:
                    steps[k] += int(self.steps[slot])
                    time[k] += float(self.time[slot])
                    launch_z[k] = float(self.launch_z[slot])
                    self._stick(slot, self.n, self.count, self.items)
                    self.n += int(self.count_of[k])
                    if self.overflow[None]:
                        self._grow_grid()
                    order.append(k)
                    self.status[slot] = IDLE
                    del slot_of[slot]
                    if progress is not None:
                        progress(len(order))
                    if max_height is not None and self.top[None] >= max_height:
                        done = True
                        break
                else:  # inside an aggregate that stuck since the last launch: a fresh start
                    steps[k] += int(self.steps[slot])
                    attempts[k] += 1
                    relaunches[k] += 1
                    self._launch(slot, k, int(attempts[k]))
        return Arrivals(np.array(order, dtype=np.int64), steps, time, relaunches, launch_z,
                        int(self.fallbacks[None]), self.batch)


@dataclass(frozen=True)
class Arrivals:
    """The aggregates in the order they stuck, and per aggregate (by index) its steps, its flight
    time (s, the last attempt's), how often it was launched again and the height of its centre at
    its (last) launch (nm); `fallbacks`: long steps
    taken again as short ones; `batch`: aggregates that were in the gas at once."""

    order: np.ndarray
    steps: np.ndarray
    time: np.ndarray
    relaunches: np.ndarray
    launch_z: np.ndarray
    fallbacks: int
    batch: int


class LostAggregateError(RuntimeError):
    """An aggregate did not reach the film within film.langevin.max_steps."""

    def __init__(self, k: int, max_steps: int):
        super().__init__(f"film.langevin.max_steps = {max_steps}: aggregate {k} had not reached the film after "
                         f"{max_steps} steps; raise max_steps, raise the drift (peclet, velocity or "
                         "temperature_gradient) or lower film.langevin.gap")


def bounding_radii(aggregates: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Each aggregate's bounding radius about its centre, max |p| + R (nm)."""
    return np.array([(np.linalg.norm(p, axis=1) + r).max() for p, r in aggregates])


def auto_batch(bounds: np.ndarray, width_x: float, width_y: float) -> int:
    """Aggregates in the gas at once: as many as cover 5 % of the box's area with the disc of the
    median bounding radius (`bounds`, nm), so that one rarely lands on another still in flight;
    1 to 4096."""
    return int(np.clip(0.05 * width_x * width_y / (math.pi * float(np.median(bounds)) ** 2), 1, 4096))


def deposit_langevin(aggregates: list[tuple[np.ndarray, np.ndarray]], transport: Transport, width_x: float,
                     width_y: float, placement_factor: float, seed: int, *, batch: int | None = None, step: float = 0.25,
                     gap_nm: float | None = None, steps_per_launch: int = 2000, max_steps: int = 100_000_000,
                     progress: Callable[[int], None] | None = None, max_height: float | None = None
                     ) -> tuple[np.ndarray, np.ndarray, Arrivals]:
    """Deposit aggregates (each (positions about the centre of mass, radii), nm) by Langevin transport
    (module docstring) into a periodic box width_x x width_y (nm): the film's positions and radii (nm) in
    the order the aggregates stuck, and the arrivals. `step`: the RMS displacement per step near the
    film in smallest radii; `gap_nm`: the entry height above the film (default: the largest aggregate
    diameter, its bounding sphere's); `batch`: aggregates in the gas at once (default `auto_batch`)."""
    from taichi_dem.generation.deposition import _check_fits

    _check_fits(aggregates, width_x, width_y)
    radius = np.concatenate([r for _, r in aggregates])
    step_nm = step * float(radius.min())
    rho = np.array([np.linalg.norm(p, axis=1).max() for p, _ in aggregates])
    table, scales = step_table(transport, rho, step_nm)
    bounds = bounding_radii(aggregates)
    batch = auto_batch(bounds, width_x, width_y) if batch is None else batch
    dep = LangevinDepositor(aggregates, bounds, table, scales, width_x, width_y, placement_factor, seed, batch,
                            2.0 * float(bounds.max()) if gap_nm is None else gap_nm, step_nm)
    arrivals = dep.run(steps_per_launch, max_steps, max_height, progress)
    return dep.positions(), dep.rad.to_numpy()[: dep.n], arrivals

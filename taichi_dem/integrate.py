"""Time integration: velocity Verlet for translation and rotation of spheres, optional viscous
background damping and deterministic diagnostics (docs/dem.md); the time step: `time_step.py`.

One step (the force functions live in `taichi_dem.forces`, the kernels that step in `taichi_dem.fused`):

    v += dt/2 F/m,  w += dt/2 T/I      (first half kick, with the forces of the last step)
    x += dt v                          (drift)
    F, T = forces(x, v, w)
    v += dt/2 F/m,  w += dt/2 T/I      (second half kick, at the end of `forces.gather_particle`)

Background damping (`decay`) multiplies v by exp(-(zeta + gamma/m) dt/2) and w by
exp(-zeta_r dt/2) in each half kick (the exact decay of the drag over the half step:
unconditionally stable): zeta the background rate, zeta_r its rotational rate (the same unless
[damping] rotational says otherwise), gamma a per-particle drag F = -gamma v (LIGGGHTS's `fix
viscous`, spins undamped; docs/models/background_damping.md). Frozen particles do not move;
driven particles move with their own v and w whatever the forces. Sums (kinetic energy, wall
forces) run over fixed blocks in a fixed order, so they do not depend on thread scheduling.
Kernel units (nm, ps, ag).
"""
import math
from dataclasses import dataclass

import taichi as ti

from taichi_dem.state import FLAG_DRIVEN, FLAG_FROZEN

SUM_BLOCKS = 256
DecayT = ti.types.vector(3, ti.f64)  # (exp(-zeta dt/2), exp(-zeta_r dt/2), gamma dt/2): `decay`


def decay(dt: float, rate: float, rotational: float, drag: float) -> ti.Vector:
    """The kernels' `DecayT` of a half kick of the step dt (ps): rate zeta (1/ps) on velocities,
    zeta_r = `rotational` on spins (NaN: zeta), drag gamma (ag/ps) per particle, F = -gamma v."""
    rotational = rate if math.isnan(rotational) else rotational
    return ti.Vector([math.exp(-0.5 * rate * dt), math.exp(-0.5 * rotational * dt), 0.5 * drag * dt], dt=ti.f64)


NO_DECAY = (1.0, 1.0, 0.0)


@dataclass
class Damping:
    """The damping of one replica (of a scene of one: the scene's), as a scene sets it between
    runs: background rate zeta (1/ps) on velocities, `rotational` zeta_r on spins (NaN: zeta),
    drag gamma `viscous` (ag/ps) per particle."""

    background: float = 0.0
    rotational: float = math.nan
    viscous: float = 0.0

    def factors(self, dt: float) -> ti.Vector:
        """The half kicks' `DecayT` of a step dt (ps)."""
        return decay(dt, self.background, self.rotational, self.viscous)


@ti.func
def velocity_factor(decay, mass):
    """The half kick's velocity factor of a body of mass `mass` (ag) under drag: exp(-zeta dt/2)
    exp(-gamma dt / (2 m))."""
    f = decay[0]
    if decay[2] > 0.0:
        f *= ti.exp(-decay[2] / mass)
    return f


@ti.func
def half_kick(i, vel: ti.template(), omega: ti.template(), force: ti.template(), torque: ti.template(),
              mass: ti.template(), inertia: ti.template(), flags: ti.template(), dt, decay):
    """v += dt/2 F/m, w += dt/2 T/I for particle i (velocity and spin first decayed by `decay`,
    a `DecayT`), unless it is frozen or driven."""
    if flags[i] & (FLAG_FROZEN | FLAG_DRIVEN) == 0:
        vel[i] = vel[i] * velocity_factor(decay, mass[i]) + 0.5 * dt * force[i] / mass[i]
        omega[i] = omega[i] * decay[1] + 0.5 * dt * torque[i] / inertia[i]


@ti.func
def two_sum(a, b):
    """(s, e) with s = fl(a + b) and a + b = s + e exactly (Knuth's two-sum; needs strict IEEE
    arithmetic: the kernels compile without fast math, `backend`)."""
    s = a + b
    b_virtual = s - a
    return s, (a - (s - b_virtual)) + (b - b_virtual)


@ti.func
def drift(i, pos: ti.template(), pos_lo: ti.template(), step, compensated: ti.template()):
    """pos[i] += step; with `compensated` the position is the pair pos + pos_lo, advanced by a
    two-sum so no part of a small step is lost to the rounding of a large coordinate."""
    if ti.static(compensated):
        s, e = two_sum(pos[i], step + pos_lo[i])
        pos[i] = s
        pos_lo[i] = e
    else:
        pos[i] += step


@ti.func
def kick_drift_particle(i, pos: ti.template(), pos_lo: ti.template(), vel: ti.template(), omega: ti.template(),
                        force: ti.template(), torque: ti.template(), mass: ti.template(), inertia: ti.template(),
                        flags: ti.template(), dt, decay, pos_at_build: ti.template(), compensated: ti.template()):
    """First half kick and drift (`drift`) of particle i; returns its squared displacement (nm^2,
    f64) since the neighbour list was built (periodic images are not folded: positions are never
    wrapped)."""
    half_kick(i, vel, omega, force, torque, mass, inertia, flags, dt, decay)
    if flags[i] & FLAG_FROZEN == 0:
        drift(i, pos, pos_lo, ti.cast(dt, pos.dtype) * vel[i], compensated)
    d = pos[i] - pos_at_build[i]
    return ti.cast(d.dot(d), ti.f64)


@ti.kernel
def blocked_sum(src: ti.template(), start: ti.i32, n: ti.i32, blocks: ti.template()) -> ti.f64:
    """sum(src[start:start + n]) in a fixed order: one partial sum per entry of `blocks` (in
    parallel), then a serial total over the blocks; the same order for a range as for an array
    that holds only it (a replica sums as the scene alone)."""
    nb = blocks.shape[0]
    size = (n + nb - 1) // nb
    for b in range(nb):
        s = ti.cast(0.0, ti.f64)
        for k in range(b * size, ti.min((b + 1) * size, n)):
            s += ti.cast(src[start + k], ti.f64)
        blocks[b] = s
    total = ti.cast(0.0, ti.f64)
    ti.loop_config(serialize=True)
    for b in range(nb):
        total += blocks[b]
    return total


@ti.kernel
def count_nonzero(src: ti.template(), start: ti.i32, n: ti.i32) -> ti.i32:
    """Number of entries of src[start:start + n] that are not zero (an integer sum:
    order-independent)."""
    count = 0
    for k in range(start, start + n):
        if src[k] != 0:
            count += 1
    return count


@ti.kernel
def fill_range(dst: ti.template(), start: ti.i32, n: ti.i32, value: ti.f64):
    """dst[start:start + n] = value."""
    for k in range(start, start + n):
        dst[k] = value


@ti.kernel
def kinetic_energies(n: ti.i32, vel: ti.template(), omega: ti.template(), mass: ti.template(),
                     inertia: ti.template(), out: ti.template()):
    """out[i] = translational + rotational kinetic energy of particle i (ag nm^2/ps^2)."""
    for i in range(n):
        out[i] = 0.5 * mass[i] * vel[i].dot(vel[i]) + 0.5 * inertia[i] * omega[i].dot(omega[i])


@ti.kernel
def largest_net_force(start: ti.i32, n: ti.i32, force: ti.template(), flags: ti.template()) -> ti.f64:
    """Largest |F_i| (force units) over the particles start..start + n - 1 the integrator moves
    (not frozen or driven); a maximum, so independent of the thread order."""
    worst = ti.cast(0.0, ti.f64)
    for i in range(start, start + n):
        if flags[i] & (FLAG_FROZEN | FLAG_DRIVEN) == 0:
            ti.atomic_max(worst, ti.cast(force[i].norm(), ti.f64))
    return worst


@ti.kernel
def first_unhealthy(n: ti.i32, pos: ti.template(), vel: ti.template(), z_low: ti.f64, z_high: ti.f64,
                    plates: ti.template(), replica: ti.template(), plate: ti.template()) -> ti.types.vector(2, ti.i32):
    """(lowest index with a NaN or infinite position or velocity, lowest index outside
    z_low <= z <= z_high, z_high the height of the particle's plate plates[replica[i]] when
    `plate`); n where there is none."""
    bad = ti.Vector([n, n])
    for i in range(n):
        top = z_high
        if ti.static(plate):
            top = plates[replica[i]][0]
        finite = 1
        for a in ti.static(range(3)):
            if not (ti.abs(pos[i][a]) < 1e30 and ti.abs(vel[i][a]) < 1e30):
                finite = 0
        if finite == 0:
            ti.atomic_min(bad[0], i)
        elif pos[i][2] < z_low or pos[i][2] > top:
            ti.atomic_min(bad[1], i)
    return bad

"""The `rigid` model mode: each aggregate one rigid body (docs/dem.md, model modes).

A body's members keep their body-frame offsets b_k from its centre of mass exactly: every step
sets x_k = X + R(q) b_k, v_k = V + omega x R b_k and omega_k = omega from the body's centre X,
velocity V, orientation quaternion q and angular momentum L. Forces and torques on the members
(contacts with other bodies and the walls; pairs within one body exert nothing) are summed per
body in member order, so the sums are deterministic:

    F = sum f_k,  T = sum (R b_k x f_k + t_k).

Integration: velocity Verlet for V and L (half kicks with background damping), and for the
orientation a midpoint rotation q <- exp(omega(q_half) dt) q with omega = R I^-1 R^T L and
q_half = exp(omega(q) dt/2) q, I the principal moments (body frame). Particles that belong to no
aggregate are bodies of their own. Kernel units (nm, ps, ag).
"""
import numpy as np
import taichi as ti

from taichi.lang.field import Field

from taichi_dem import fieldpool
from taichi_dem.checkpoint import unprefixed
from taichi_dem.backend import active_backend
from taichi_dem.integrate import DecayT, velocity_factor
from taichi_dem.measure import minimum_image
from taichi_dem.state import FLAG_DRIVEN, ParticleState


@ti.func
def quat_mul(a, b):
    """Hamilton product of quaternions (w, x, y, z)."""
    return ti.Vector([a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                      a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                      a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                      a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]])


@ti.func
def quat_rotate(q, v):
    """v rotated by the unit quaternion q."""
    u = ti.Vector([q[1], q[2], q[3]])
    return v + 2.0 * u.cross(u.cross(v) + q[0] * v)


@ti.func
def quat_conj_rotate(q, v):
    """v rotated by the inverse of the unit quaternion q."""
    return quat_rotate(ti.Vector([q[0], -q[1], -q[2], -q[3]]), v)


@ti.func
def turned(q, omega, dt):
    """q turned by the rotation vector omega dt (exact exponential), renormalised."""
    angle = omega.norm() * dt
    out = q
    if angle > 0.0:
        axis = omega / omega.norm()
        h = 0.5 * angle
        out = quat_mul(ti.Vector([ti.cos(h), axis[0] * ti.sin(h), axis[1] * ti.sin(h), axis[2] * ti.sin(h)]), q)
    return out / out.norm()


@ti.func
def spin(q, angmom, inv_inertia):
    """Lab-frame angular velocity R I^-1 R^T L of a body."""
    return quat_rotate(q, inv_inertia * quat_conj_rotate(q, angmom))


@ti.kernel
def body_sums(n_bodies: ti.i32, start: ti.template(), members: ti.template(), offset: ti.template(),
              quat: ti.template(), force: ti.template(), torque: ti.template(), body_force: ti.template(),
              body_torque: ti.template()):
    """Force and torque on each body from its members' forces and torques, in member order."""
    for b in range(n_bodies):
        f = ti.Vector([0.0, 0.0, 0.0])
        t = ti.Vector([0.0, 0.0, 0.0])
        for k in range(start[b], start[b + 1]):
            i = members[k]
            f += force[i]
            t += quat_rotate(quat[b], offset[i]).cross(force[i]) + torque[i]
        body_force[b] = f
        body_torque[b] = t


@ti.func
def _place(b, start: ti.template(), members: ti.template(), offset: ti.template(), com: ti.template(),
           vel: ti.template(), quat: ti.template(), angmom: ti.template(), inv_inertia: ti.template(),
           pos: ti.template(), pvel: ti.template(), pomega: ti.template(), pos_at_build: ti.template()):
    """Members of body b placed from the body state; returns their largest squared displacement
    since the neighbour list was built."""
    w = spin(quat[b], angmom[b], inv_inertia[b])
    moved = ti.cast(0.0, ti.f64)
    for k in range(start[b], start[b + 1]):
        i = members[k]
        arm = quat_rotate(quat[b], offset[i])
        pos[i] = com[b] + arm
        pvel[i] = vel[b] + w.cross(arm)
        pomega[i] = w
        d = pos[i] - pos_at_build[i]
        moved = ti.max(moved, ti.cast(d.dot(d), ti.f64))
    return moved


@ti.kernel
def body_kick_drift(n_bodies: ti.i32, start: ti.template(), members: ti.template(), offset: ti.template(),
                    mass: ti.template(), inv_inertia: ti.template(), com: ti.template(), vel: ti.template(),
                    quat: ti.template(), angmom: ti.template(), body_force: ti.template(),
                    body_torque: ti.template(), pos: ti.template(), pvel: ti.template(), pomega: ti.template(),
                    pos_at_build: ti.template(), dt: ti.f64, decay: DecayT) -> ti.f64:
    """First half kick and drift of every body, members placed; returns the largest squared
    member displacement since the neighbour list was built (nm^2)."""
    moved = ti.cast(0.0, ti.f64)
    for b in range(n_bodies):
        vel[b] = vel[b] * velocity_factor(decay, mass[b] / (start[b + 1] - start[b])) + \
            0.5 * dt * body_force[b] / mass[b]
        angmom[b] = angmom[b] * decay[1] + 0.5 * dt * body_torque[b]
        com[b] += dt * vel[b]
        half = turned(quat[b], spin(quat[b], angmom[b], inv_inertia[b]), 0.5 * dt)
        quat[b] = turned(quat[b], spin(half, angmom[b], inv_inertia[b]), dt)
        ti.atomic_max(moved, _place(b, start, members, offset, com, vel, quat, angmom, inv_inertia, pos, pvel,
                                    pomega, pos_at_build))
    return moved


@ti.kernel
def body_kick(n_bodies: ti.i32, start: ti.template(), members: ti.template(), offset: ti.template(),
              mass: ti.template(), inv_inertia: ti.template(), com: ti.template(), vel: ti.template(),
              quat: ti.template(), angmom: ti.template(), body_force: ti.template(), body_torque: ti.template(),
              pos: ti.template(), pvel: ti.template(), pomega: ti.template(), pos_at_build: ti.template(),
              dt: ti.f64, decay: DecayT):
    """Second half kick of every body (its force and torque from `body_sums`), member velocities
    and spins updated."""
    for b in range(n_bodies):
        vel[b] = vel[b] * velocity_factor(decay, mass[b] / (start[b + 1] - start[b])) + \
            0.5 * dt * body_force[b] / mass[b]
        angmom[b] = angmom[b] * decay[1] + 0.5 * dt * body_torque[b]
        _place(b, start, members, offset, com, vel, quat, angmom, inv_inertia, pos, pvel, pomega, pos_at_build)


def _quaternion_of(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) of proper rotation matrices (..., 3, 3) (Shepperd's method)."""
    m = rot
    t = np.trace(m, axis1=-2, axis2=-1)
    cand = np.stack([t, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.zeros(m.shape[:-2] + (4,))
    s = np.sqrt(np.maximum(1.0 + 2.0 * np.take_along_axis(cand, k[..., None], -1)[..., 0] - t, 1e-300)) * 2.0
    w = [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]]
    xyz_pairs = {1: (m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0]),
                 2: (m[..., 0, 1] + m[..., 1, 0], m[..., 1, 2] + m[..., 2, 1]),
                 3: (m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1])}
    sel = k == 0
    q[sel] = np.stack([0.25 * s, w[0] / s, w[1] / s, w[2] / s], axis=-1)[sel]
    sel = k == 1
    q[sel] = np.stack([w[0] / s, 0.25 * s, xyz_pairs[1][0] / s, xyz_pairs[1][1] / s], axis=-1)[sel]
    sel = k == 2
    q[sel] = np.stack([w[1] / s, xyz_pairs[2][0] / s, 0.25 * s, xyz_pairs[2][1] / s], axis=-1)[sel]
    sel = k == 3
    q[sel] = np.stack([w[2] / s, xyz_pairs[3][0] / s, xyz_pairs[3][1] / s, 0.25 * s], axis=-1)[sel]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


class RigidBodies:
    """The bodies of a ParticleState: one per aggregate id >= 0, one per particle without one.

    Fields (kernel units): start/members (CSR of the members of each body, in index order),
    offset[i] (body-frame offset of particle i), mass, inv_inertia (principal, body frame), com,
    vel, quat, angmom (lab frame), body_force/body_torque. Members of one body must lie within
    half a box width of its first member (positions are unwrapped by the minimum image).
    """

    def __init__(self, state: ParticleState):
        n = state.n
        real = active_backend().real
        agg = state.aggregate.to_numpy()[:n].astype(np.int64)
        key = np.where(agg >= 0, agg, agg.max(initial=-1) + 1 + np.arange(n))
        _, body = np.unique(key, return_inverse=True)
        order = np.argsort(body, kind="stable")
        counts = np.bincount(body)
        self.n = len(counts)
        c, nb = state.capacity, fieldpool.rounded(self.n)
        start = np.zeros(nb + 1, np.int32)
        start[1:self.n + 1] = np.cumsum(counts)
        start[self.n + 1:] = n
        geometry = self._geometry(state, body, counts)
        self.start = fieldpool.field(self, "rigid.start", ti.i32, nb + 1)
        self.members = fieldpool.field(self, "rigid.members", ti.i32, c)
        self.start.from_numpy(start)
        self.members.from_numpy(fieldpool.padded(order, c, np.int32))
        for name, value in geometry.items():
            dims = value.shape[1] if value.ndim > 1 else None
            size = c if name == "offset" else nb
            setattr(self, name, fieldpool.field(self, f"rigid.{name}", real, size, dims))
            getattr(self, name).from_numpy(fieldpool.padded(value, size, np.float64).astype(_np(real)))
        for name in ("body_force", "body_torque"):
            setattr(self, name, fieldpool.field(self, f"rigid.{name}", real, nb, 3))
            getattr(self, name).fill(0)
        flags = state.flags.to_numpy()
        flags[:n] |= FLAG_DRIVEN  # the particle integrator leaves members alone: the bodies move them
        state.flags.from_numpy(flags)
        state.pos_lo.fill(0)  # the bodies write whole positions (plain float32 ones in the f32 mode)

    @staticmethod
    def _geometry(state: ParticleState, body: np.ndarray, counts: np.ndarray) -> dict[str, np.ndarray]:
        n, nb = state.n, len(counts)
        box = state.box
        pos = state.positions()
        vel = state.vel.to_numpy()[:n].astype(np.float64)
        omega = state.omega.to_numpy()[:n].astype(np.float64)
        m = state.mass.to_numpy()[:n].astype(np.float64)
        i_s = state.inertia.to_numpy()[:n].astype(np.float64)
        first = np.full(nb, n)
        np.minimum.at(first, body, np.arange(n))
        d = minimum_image(pos - pos[first[body]], box)
        unwrapped = pos[first[body]] + d
        mass = np.bincount(body, m, nb)
        com = np.stack([np.bincount(body, m * unwrapped[:, a], nb) for a in range(3)], axis=1) / mass[:, None]
        r = unwrapped - com[body]
        tensor = np.zeros((nb, 3, 3))
        local = (i_s + m * (r * r).sum(axis=1))[:, None, None] * np.eye(3) - m[:, None, None] * r[:, :, None] * r[:, None, :]
        np.add.at(tensor, body, local)
        moments, axes = np.linalg.eigh(tensor)
        axes[np.linalg.det(axes) < 0, :, 2] *= -1.0  # proper rotations
        offset = np.einsum("kji,kj->ki", axes[body], r)  # R^T r
        v_com = np.stack([np.bincount(body, m * vel[:, a], nb) for a in range(3)], axis=1) / mass[:, None]
        spin_l = m[:, None] * np.cross(r, vel - v_com[body]) + i_s[:, None] * omega
        angmom = np.stack([np.bincount(body, spin_l[:, a], nb) for a in range(3)], axis=1)
        return {"offset": offset, "mass": mass, "inv_inertia": 1.0 / np.maximum(moments, 1e-300), "com": com,
                "vel": v_com, "quat": _quaternion_of(axes), "angmom": angmom}

    def args(self) -> tuple:
        """The body fields in the order the kernels take them after n_bodies."""
        return (self.start, self.members, self.offset, self.mass, self.inv_inertia, self.com, self.vel, self.quat,
                self.angmom, self.body_force, self.body_torque)


def _np(real):
    return np.float32 if real == ti.f32 else np.float64


class RigidScheme:
    """The `rigid` mode's integrator, for `Simulation`: each aggregate one rigid body, moved by its
    summed force and torque; pairs within a body exert nothing (the pair kernel's RIGID mode), its
    bonds stay intact and carry no load. `first_half` (kick and drift of the bodies: the largest
    squared displacement since the list was built), `after_forces` (the body sums and the second
    half kick) and the arrays it carries between steps (`arrays`, `restore`)."""

    def __init__(self, state: ParticleState):
        self.bodies = RigidBodies(state)

    def first_half(self, sim, decay: ti.Vector) -> float:
        s, b = sim.state, self.bodies
        return body_kick_drift(b.n, *b.args(), s.pos, s.vel, s.omega, sim.nlist.pos_at_build, sim.dt, decay)

    def after_forces(self, sim, decay: ti.Vector, kick: bool) -> None:
        """Body sums of the particle forces, then (when `kick`) the bodies' second half kick."""
        s, b = sim.state, self.bodies
        body_sums(b.n, b.start, b.members, b.offset, b.quat, sim.force, sim.torque, b.body_force, b.body_torque)
        if kick:
            body_kick(b.n, *b.args(), s.pos, s.vel, s.omega, sim.nlist.pos_at_build, sim.dt, decay)

    def arrays(self) -> dict[str, np.ndarray]:
        """The bodies' fields (pose, momenta, body forces), prefixed "bodies."."""
        return {f"bodies.{name}": value.to_numpy() for name, value in vars(self.bodies).items()
                if isinstance(value, Field)}

    def restore(self, saved: dict[str, np.ndarray]) -> None:
        for name, value in unprefixed("bodies", saved).items():
            getattr(self.bodies, name).from_numpy(value)

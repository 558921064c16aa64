"""Force kernels: the non-bonded laws of `physics/nonbonded.py` composed for particle pairs and
for the walls, with only the terms in the `terms` bit mask compiled in (`ti.static`).

Pairs come from the half neighbour list (i < j, n from i to j); an intact sinter bridge
(`physics/sinter_bridge.py`) replaces the non-bonded laws of its pair. The pair kernel writes, per pair,
the force on j (i gets minus it) and the torques on i and j into pair buffers; `gather` sums them
per particle in list order, so the result does not depend on thread scheduling (no floating-point
atomics), then adds the wall contacts. Model parameters and the capillary table axes come as
0-d struct fields (`ContactModel.fields`), so a launch passes no per-call arguments for them.
Units: kernel units (nm, ps, ag).
"""
import taichi as ti

from taichi_dem.integrate import half_kick
from taichi_dem.model import BRIDGES, CAPILLARY, DAMPING, RIGID, ROLLING, SOLVATION, TANGENTIAL, VDW
from taichi_dem.neighbors import find_pair, separation
from taichi_dem.physics.adhesion import capillary
from taichi_dem.physics.nonbonded import (calibrated_stiffness, contact_area, hertz_repulsion, normal_damping,
                                          rolling_spring, rotate_into_plane, sawtooth_tangential, solvation,
                                          van_der_waals, wall_contact_area)
from taichi_dem.physics.sinter_bridge import SHEAR, TENSION, beam_update, bridge_energy, bridge_stresses
from taichi_dem.physics.walls import PLATE, SUBSTRATE

FRICTION = TANGENTIAL | ROLLING


@ti.func
def _size_class(core_radius, P: ti.template()) -> ti.i32:
    d = 2.0 * core_radius
    return ti.cast(d >= P.class_limit_0, ti.i32) + ti.cast(d >= P.class_limit_1, ti.i32) + \
        ti.cast(d >= P.class_limit_2, ti.i32)


@ti.func
def pair_shape(r_i, r_j, P: ti.template()):
    """(R* of the DEM radii, harmonic meniscus radius 2 r_1 r_2/(r_1 + r_2), harmonic core radius,
    surface-tension class of the smaller core) of two nominal radii (nm)."""
    d_i, d_j = r_i + P.contact_shell, r_j + P.contact_shell
    c_i, c_j = r_i - P.water_shell, r_j - P.water_shell
    w_i, w_j = c_i + P.water_layer, c_j + P.water_layer
    return d_i * d_j / (d_i + d_j), 2.0 * w_i * w_j / (w_i + w_j), 2.0 * c_i * c_j / (c_i + c_j), \
        _size_class(ti.min(c_i, c_j), P)


@ti.func
def wall_shape(r_i, P: ti.template()):
    """pair_shape for a sphere of nominal radius r_i and a flat wall (the other radius infinite)."""
    c_i = r_i - P.water_shell
    return r_i + P.contact_shell, 2.0 * (c_i + P.water_layer), 2.0 * c_i, _size_class(c_i, P)


@ti.func
def repulsion_stiffness(r_star, r_w, r_c, cls, table: ti.template(), G: ti.template(), P: ti.template()):
    """k_n of a pair, calibrated from capillary + solvation at s = 0 whichever terms are on."""
    f_adh_0 = capillary(table, G, 0.0, r_w, cls) + solvation(
        2.0 * P.water_shell, r_c, P.solv_const, P.solv_slope, P.solv_period, P.solv_min_gap)
    return calibrated_stiffness(f_adh_0, r_star, P.delta_h)


@ti.func
def normal_force(s, v_n, k_n, r_star, r_w, r_c, cls, table: ti.template(), G: ti.template(), P: ti.template(),
                 terms: ti.template()):
    """Normal force (> 0 repels) at nominal gap s (nm) and normal relative velocity v_n (nm/ps,
    > 0 separating), and the DEM overlap delta; k_n from `repulsion_stiffness`."""
    delta = P.delta_h - s
    f = hertz_repulsion(k_n, r_star, delta)
    if ti.static(terms & CAPILLARY):
        f += capillary(table, G, s, r_w, cls)
    if ti.static(terms & SOLVATION):
        f += solvation(s + 2.0 * P.water_shell, r_c, P.solv_const, P.solv_slope, P.solv_period, P.solv_min_gap)
    if ti.static(terms & VDW):
        f += van_der_waals(P.hamaker, r_star, s + 2.0 * P.water_shell, P.vdw_min_gap, P.vdw_cutoff)
    if ti.static(terms & DAMPING):
        if delta > 0.0:
            f += normal_damping(P.gamma_n, r_star, v_n)
    return f, delta


@ti.func
def _record_overlap(max_overlap: ti.template(), delta):
    """max_overlap[None] = max(max_overlap[None], delta); the plain read first spares the atomic
    (and the contention of every thread on one address) for the many contacts below the maximum."""
    if delta > max_overlap[None]:
        ti.atomic_max(max_overlap[None], delta)


@ti.func
def rolling_stiffness(area, r_star, P: ti.template()):
    """k_r = k_t R*^2 (torque per rad) of a contact of circle area `area` (nm^2), k_t = tau_s A_c /
    slip_length the tangential spring (EPSD2: the rolling spring is the tangential one at the
    lever R*)."""
    return P.tau_s * area / P.slip_length * r_star * r_star


@ti.func
def friction(xi, theta, v_c, n, area, r_star, w_rel, P: ti.template(), terms: ti.template()):
    """Saw-tooth tangential force on the second body and rolling torque on the first, for a
    contact of circle area `area` (nm^2). xi: tangential history (nm); theta: rolling history
    (rad); v_c: velocity of the second body's contact point relative to the first's;
    w_rel = omega_1 - omega_2, whose part in the contact plane winds up the rolling spring.
    Returns (f_t, new xi, rolling torque, new theta)."""
    f_t = ti.Vector([0.0, 0.0, 0.0])
    m_roll = ti.Vector([0.0, 0.0, 0.0])
    new_xi = ti.Vector([0.0, 0.0, 0.0])
    new_theta = ti.Vector([0.0, 0.0, 0.0])
    if ti.static(terms & TANGENTIAL):
        turned = rotate_into_plane(xi, n) + (v_c - v_c.dot(n) * n) * P.dt
        f_t, new_xi = sawtooth_tangential(turned, P.tau_s * area, P.slip_length)
    if ti.static(terms & ROLLING):
        wound = rotate_into_plane(theta, n) + (w_rel - w_rel.dot(n) * n) * P.dt
        m_roll, new_theta = rolling_spring(wound, P.tau_r * area * r_star, rolling_stiffness(area, r_star, P))
    return f_t, new_xi, m_roll, new_theta


@ti.func
def nonbonded_pair(s, r, n, v_rel, w_i, w_j, r_i, r_j, xi, theta, k_n, max_overlap: ti.template(),
                   table: ti.template(), G: ti.template(), P: ti.template(), terms: ti.template()):
    """Non-bonded contact of a pair at nominal gap s, centre distance r (nm) and unit normal n
    from i to j: (force on j, torque on i, torque on j, new tangential and rolling history)."""
    force = ti.Vector([0.0, 0.0, 0.0])
    t_i = ti.Vector([0.0, 0.0, 0.0])
    t_j = ti.Vector([0.0, 0.0, 0.0])
    new_xi = ti.Vector([0.0, 0.0, 0.0])
    new_theta = ti.Vector([0.0, 0.0, 0.0])
    if s < P.reach:
        r_star, r_w, r_c, cls = pair_shape(r_i, r_j, P)
        f_n, delta = normal_force(s, v_rel.dot(n), k_n, r_star, r_w, r_c, cls, table, G, P, terms)
        force = f_n * n
        _record_overlap(max_overlap, delta)
        if ti.static(terms & FRICTION):
            if delta > 0.0:
                d_i, d_j = r_i + P.contact_shell, r_j + P.contact_shell
                a_i = (r * r + d_i * d_i - d_j * d_j) / (2.0 * r)  # centre i to the contact plane
                a_j = r - a_i
                v_c = v_rel - (a_i * w_i + a_j * w_j).cross(n)
                f_t, new_xi, m_roll, new_theta = friction(xi, theta, v_c, n, contact_area(d_i, d_j, r), r_star,
                                                          w_i - w_j, P, terms)
                force += f_t
                t_i = -a_i * n.cross(f_t) + m_roll
                t_j = -a_j * n.cross(f_t) - m_roll
    return force, t_i, t_j, new_xi, new_theta


@ti.func
def bridge_pair(b, r, n, v_rel, w_i, w_j, r_i, r_j, bonds: ti.template(), BP: ti.template(), dt):
    """Sinter bridge b of a pair at centre distance r (nm), unit normal n from i to j, its bond
    point dividing the centre line in the ratio of the radii: (force on j, torque on i, torque on
    j, sigma, tau, distance from i to the bond point); the beam state of b updated."""
    a_i = r * r_i / (r_i + r_j)
    a_j = r - a_i
    v_c = v_rel - (a_i * w_i + a_j * w_j).cross(n)
    bond = bonds[b]
    f_n, f_s, m_b, m_t = beam_update(r, n, bond.normal, bond.f_s, bond.m_b, bond.m_t, v_c, w_j - w_i,
                                     0.5 * (w_i + w_j) * dt, bond.length0, bond.r_sb, BP, dt)
    bonds[b].f_n = f_n
    bonds[b].f_s = f_s
    bonds[b].m_b = m_b
    bonds[b].m_t = m_t
    bonds[b].normal = n
    force = f_n * n + f_s
    moment = m_b + m_t * n
    sigma, tau = bridge_stresses(f_n, f_s, m_b, m_t, bond.r_sb)
    return force, -a_i * n.cross(f_s) - moment, -a_j * n.cross(f_s) + moment, sigma, tau, a_i


@ti.func
def _log_break(b, step, kind, sigma, tau, where, breaks: ti.template(), n_breaks: ti.template()):
    k = ti.atomic_add(n_breaks[None], 1)
    if k < breaks.shape[0]:
        breaks[k].bond = b
        breaks[k].step = step
        breaks[k].kind = kind
        breaks[k].sigma = sigma
        breaks[k].tau = tau
        breaks[k].pos = where


@ti.kernel
def pair_forces(n_pairs: ti.i32, pairs: ti.template(), pos: ti.template(), pos_lo: ti.template(), vel: ti.template(),
                omega: ti.template(), radius: ti.template(), aggregate: ti.template(),
                box: ti.types.vector(3, ti.f64), xi: ti.template(), theta: ti.template(), k_n: ti.template(),
                f_pair: ti.template(),
                tq_i: ti.template(), tq_j: ti.template(), max_overlap: ti.template(), pair_bond: ti.template(),
                bonds: ti.template(), breaks: ti.template(), n_breaks: ti.template(), step: ti.i32,
                table: ti.template(), grid: ti.template(), params: ti.template(), bparams: ti.template(),
                terms: ti.template(), mode: ti.template(), compensated: ti.template()):
    """Per pair p = (i, j): force on j into f_pair[p], torques on i and j into tq_i, tq_j; the
    tangential and rolling histories xi[p], theta[p] advanced; the largest DEM overlap into max_overlap[None]. k_n[p]
    from `pair_stiffnesses` (at each neighbour rebuild). `mode` (compile time): BRIDGES, an
    intact sinter bridge pair_bond[p] >= 0 replaces the non-bonded laws, and one that breaks is
    logged (at `step`) and the pair goes on non-bonded from this step; RIGID, pairs within one
    aggregate exert nothing; SINGLE, every pair is non-bonded."""
    for p in range(n_pairs):
        P, G = params[None], grid[None]
        i, j = pairs[p][0], pairs[p][1]
        d = separation(pos[i], pos[j], box, False)
        if ti.static(compensated):
            d += pos_lo[j] - pos_lo[i]
        r = d.norm()
        s = r - radius[i] - radius[j]
        n = d / r
        v_rel = vel[j] - vel[i]
        force = ti.Vector([0.0, 0.0, 0.0])
        t_i = ti.Vector([0.0, 0.0, 0.0])
        t_j = ti.Vector([0.0, 0.0, 0.0])
        new_xi = ti.Vector([0.0, 0.0, 0.0])
        new_theta = ti.Vector([0.0, 0.0, 0.0])
        bonded = 0
        if ti.static(mode == BRIDGES):
            b = pair_bond[p]
            if b >= 0:
                if bonds[b].intact != 0:
                    force, t_i, t_j, sigma, tau, a_i = bridge_pair(b, r, n, v_rel, omega[i], omega[j], radius[i],
                                                                   radius[j], bonds, bparams[None], P.dt)
                    _record_overlap(max_overlap, P.delta_h - s)
                    BP = bparams[None]
                    kind = ti.cast(sigma > BP.sigma_c, ti.i32) * TENSION + ti.cast(tau > BP.tau_c, ti.i32) * SHEAR
                    bonded = 1
                    if kind != 0:
                        bonds[b].intact = 0
                        _log_break(b, step, kind, sigma, tau, pos[i] + a_i * n, breaks, n_breaks)
                        bonded = 0
        skip = bonded
        if ti.static(mode == RIGID):
            if aggregate[i] == aggregate[j] and aggregate[i] >= 0:
                skip = 1
        if skip == 0:
            force, t_i, t_j, new_xi, new_theta = nonbonded_pair(s, r, n, v_rel, omega[i], omega[j], radius[i],
                                                                radius[j], xi[p], theta[p], k_n[p], max_overlap,
                                                                table, G, P, terms)
        xi[p] = new_xi
        theta[p] = new_theta
        f_pair[p] = force
        tq_i[p] = t_i
        tq_j[p] = t_j


@ti.kernel
def match_bonds(n_pairs: ti.i32, n_bonds: ti.i32, pairs: ti.template(), row_start: ti.template(),
                bonds: ti.template(), pair_bond: ti.template()) -> ti.i32:
    """pair_bond[p] = the intact bond of listed pair p, or -1; returns the lowest intact bond that
    is not listed (its particles farther apart than the neighbour cutoff), or n_bonds."""
    for p in range(n_pairs):
        pair_bond[p] = -1
    missing = n_bonds
    for b in range(n_bonds):
        if bonds[b].intact != 0:
            p = find_pair(pairs, row_start, bonds[b].i, bonds[b].j)
            if p >= 0:
                pair_bond[p] = b
            else:
                ti.atomic_min(missing, b)
    return missing


@ti.func
def wall_force(h, n, v_wall, v_i, w_i, r_i, xi, theta, k_n, table: ti.template(), G: ti.template(),
               P: ti.template(), terms: ti.template()):
    """A sphere of nominal radius r_i at distance h (nm) from a flat wall, n the unit normal from
    the sphere towards the wall: (force on the sphere, torque on it, new tangential and rolling
    history, DEM overlap).
    The wall is a sphere of infinite radius with the particles' shells: its DEM surface lies
    contact_shell off the wall, so the DEM overlap is delta_h - (h - r_i) as for a pair, and a
    sphere rests at h = r_i."""
    force = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    new_xi = ti.Vector([0.0, 0.0, 0.0])
    new_theta = ti.Vector([0.0, 0.0, 0.0])
    s = h - r_i
    delta = -1.0
    if s < P.reach:
        r_star, r_w, r_c, cls = wall_shape(r_i, P)
        v_rel = v_wall - v_i
        f_n, delta = normal_force(s, v_rel.dot(n), k_n, r_star, r_w, r_c, cls, table, G, P, terms)
        on_wall = f_n * n
        if ti.static(terms & FRICTION):
            if delta > 0.0:
                lever = h - P.contact_shell  # the wall's DEM surface lies contact_shell above it
                v_c = v_rel - (lever * w_i).cross(n)
                f_t, new_xi, m_roll, new_theta = friction(xi, theta, v_c, n,
                                                          wall_contact_area(r_i + P.contact_shell, lever), r_star,
                                                          w_i, P, terms)
                on_wall += f_t
                torque = -lever * n.cross(f_t) + m_roll
        force = -on_wall
    return force, torque, new_xi, new_theta, delta


@ti.kernel
def gather(n: ti.i32, row_start: ti.template(), col_start: ti.template(), col_items: ti.template(),
           f_pair: ti.template(), tq_i: ti.template(), tq_j: ti.template(), pos: ti.template(), pos_lo: ti.template(),
           vel: ti.template(), omega: ti.template(), radius: ti.template(), inertia: ti.template(),
           force: ti.template(), torque: ti.template(), xi_wall: ti.template(), theta_wall: ti.template(),
           k_wall: ti.template(),
           sub_fz: ti.template(), plate_fz: ti.template(), plate_fz_sum: ti.template(),
           plate_z: ti.f64, plate_v: ti.f64, max_overlap: ti.template(), table: ti.template(), grid: ti.template(),
           params: ti.template(), terms: ti.template(), plate_terms: ti.template(), walls: ti.template(),
           mass: ti.template(), flags: ti.template(), dt: ti.f64, decay: ti.f64, compensated: ti.template()):
    """Force and torque per particle: its pair contributions in list order, then the substrate
    (z = 0) and the plate (z = plate_z, moving at plate_v) when `walls` has them; sub_fz[i] and
    plate_fz[i] get the z force of particle i on the substrate and on the plate (whose contacts
    have the terms `plate_terms`), and plate_fz_sum[i] accumulates the latter. Ends with the
    second half kick of the velocity-Verlet step (`integrate.half_kick`), which saves a launch."""
    for i in range(n):
        P, G = params[None], grid[None]
        f = ti.Vector([0.0, 0.0, 0.0])
        t = ti.Vector([0.0, 0.0, 0.0])
        z = pos[i][2]
        if ti.static(compensated):
            z += pos_lo[i][2]
        for p in range(row_start[i], row_start[i + 1]):
            f -= f_pair[p]
            t += tq_i[p]
        for k in range(col_start[i], col_start[i + 1]):
            p = col_items[k]
            f += f_pair[p]
            t += tq_j[p]
        if ti.static(walls & SUBSTRATE):
            fw, tw, xw, rw, dw = wall_force(z, ti.Vector([0.0, 0.0, -1.0]), ti.Vector([0.0, 0.0, 0.0]),
                                            vel[i], omega[i], radius[i], xi_wall[i, 0], theta_wall[i, 0], k_wall[i],
                                            table, G, P, terms)
            f += fw
            t += tw
            xi_wall[i, 0] = xw
            theta_wall[i, 0] = rw
            sub_fz[i] = -fw[2]
            _record_overlap(max_overlap, dw)
        if ti.static(walls & PLATE):
            fw, tw, xw, rw, dw = wall_force(plate_z - z, ti.Vector([0.0, 0.0, 1.0]),
                                            ti.Vector([0.0, 0.0, plate_v]), vel[i], omega[i], radius[i],
                                            xi_wall[i, 1], theta_wall[i, 1], k_wall[i], table, G, P, plate_terms)
            f += fw
            t += tw
            xi_wall[i, 1] = xw
            theta_wall[i, 1] = rw
            plate_fz[i] = -fw[2]
            plate_fz_sum[i] += -fw[2]
            _record_overlap(max_overlap, dw)
        force[i] = f
        torque[i] = t
        half_kick(i, vel, omega, force, torque, mass, inertia, flags, dt, decay)


@ti.kernel
def normal_force_samples(r_i: ti.types.ndarray(), r_j: ti.types.ndarray(), s: ti.types.ndarray(),
                         out: ti.types.ndarray(), table: ti.template(), grid: ti.template(), params: ti.template(), terms: ti.template()):
    """out[k] = normal force (> 0 repels) of a resting pair of nominal radii r_i[k], r_j[k] (r_j <= 0:
    a wall) at nominal gap s[k]: the laws the pair kernel uses, for time-step control and tests."""
    for k in range(out.shape[0]):
        P, G = params[None], grid[None]
        r_star, r_w, r_c, cls = wall_shape(r_i[k], P)
        if r_j[k] > 0.0:
            r_star, r_w, r_c, cls = pair_shape(r_i[k], r_j[k], P)
        k_n = repulsion_stiffness(r_star, r_w, r_c, cls, table, G, P)
        f, delta = normal_force(s[k], 0.0, k_n, r_star, r_w, r_c, cls, table, G, P, terms)
        out[k] = f


@ti.kernel
def pair_stiffnesses(n_pairs: ti.i32, pairs: ti.template(), radius: ti.template(), k_n: ti.template(),
                     table: ti.template(), grid: ti.template(), params: ti.template()):
    """k_n[p] of every listed pair (it depends on the radii only, so it is computed per rebuild)."""
    for p in range(n_pairs):
        P, G = params[None], grid[None]
        r_star, r_w, r_c, cls = pair_shape(radius[pairs[p][0]], radius[pairs[p][1]], P)
        k_n[p] = repulsion_stiffness(r_star, r_w, r_c, cls, table, G, P)


@ti.kernel
def wall_stiffnesses(n: ti.i32, radius: ti.template(), k_wall: ti.template(), table: ti.template(),
                     grid: ti.template(), params: ti.template()):
    """k_wall[i]: k_n of particle i against a wall."""
    for i in range(n):
        P, G = params[None], grid[None]
        r_star, r_w, r_c, cls = wall_shape(radius[i], P)
        k_wall[i] = repulsion_stiffness(r_star, r_w, r_c, cls, table, G, P)


@ti.kernel
def bond_energies(n_bonds: ti.i32, bonds: ti.template(), bparams: ti.template(), out: ti.template()):
    """out[b] = elastic energy (ag nm^2/ps^2) stored in bridge b (0 when broken)."""
    for b in range(n_bonds):
        out[b] = 0.0
        if bonds[b].intact != 0:
            bond = bonds[b]
            out[b] = bridge_energy(bond.f_n, bond.f_s, bond.m_b, bond.m_t, bond.length0, bond.r_sb, bparams[None])

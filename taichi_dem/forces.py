"""Force kernels: the contact laws of `physics/registry.py` composed for particle pairs and for the
walls, with only the terms in the `terms` bit mask compiled in (`ti.static`; docs/design.md).

Pairs come from the half neighbour list (i < j, n from i to j); an intact sinter bridge
(`physics/sinter_bridge.py`) replaces the non-bonded laws of its pair. The pair kernel writes, per pair,
the force on j (i gets minus it) and the torques on i and j into pair buffers; `gather` sums them
per particle in list order, so the result does not depend on thread scheduling (no floating-point
atomics), then adds the wall contacts. Kernels take a few handles (`ModelFields`, `StateFields`,
`PairBuffers`, `BondFields`, `WallFields`: named tuples of pooled fields, so a kernel compiles once
per set of fields); each contact reads the parameter struct of its component pair, `M.pairs[c_i, c_j]`,
and a wall contact that of the particle's own component. Units: kernel units (nm, ps, ag).
"""
from typing import NamedTuple

import taichi as ti
from taichi.lang.field import Field

from taichi_dem.integrate import half_kick
from taichi_dem.model import BRIDGES, RIGID
from taichi_dem.neighbors import find_pair, separation
from taichi_dem.physics import hertz, hertz_wall, registry, rolling, tangential
from taichi_dem.physics.geometry import contact_area, pair_contact, wall_contact, wall_contact_area
from taichi_dem.physics.sinter_bridge import (COMPRESSION, COMPRESSION_BREAKS, LIGGGHTS_NANO, ON_BONDED, SHEAR, TENSION,
                                             beam_update, bridge_energy, bridge_stresses)
from taichi_dem.physics.walls import PLATE, SUBSTRATE

FRICTION = tangential.BIT | rolling.BIT


class PairBuffers(NamedTuple):
    """Per listed pair: the pair (i, j), tangential and rolling history, k_n, the force on j, the
    torques on i and j, and the pair's intact bond (-1: none)."""

    pairs: Field
    xi: Field
    theta: Field
    k_n: Field
    f_pair: Field
    tq_i: Field
    tq_j: Field
    pair_bond: Field


class BondFields(NamedTuple):
    """The sinter bridges (`BondTable.data`), their break log and count, and the beam material."""

    data: Field
    breaks: Field
    n_breaks: Field
    params: Field


class Deepest(NamedTuple):
    """The largest DEM overlap (nm) per replica since it was last read (`value`, f64, a row per
    replica) and each particle's replica (`replica`, i32: the neighbour list's), one kernel
    argument (`_record_overlap`)."""

    value: Field
    replica: Field


class WallFields(NamedTuple):
    """Per particle and wall (0 substrate, 1 plate): tangential and rolling history; per particle
    k_n against a wall, its z force on the substrate and on the plate, and the latter's running sum;
    per wall the Hertz wall's material (`hertz_wall.HertzWallT`, used where its model is HERTZ);
    per replica its plate's (z, v) (nm, nm/ps; `plates`, f64) and its half kicks' damping
    factors (`decay`, `integrate.DecayT`), and per particle its replica (`replica`, i32: 0 in a
    scene of one)."""

    xi: Field
    theta: Field
    k_n: Field
    sub_fz: Field
    plate_fz: Field
    plate_fz_sum: Field
    hertz: Field
    plates: Field
    decay: Field
    replica: Field


@ti.func
def pair_params(M: ti.template(), S: ti.template(), i, j):
    """The parameter struct of the component pair of particles i and j (pairs[0, 0] without reading
    components when the model is uniform)."""
    if ti.static(M.uniform):
        return M.pairs[0, 0]
    else:
        return M.pairs[S.component[i], S.component[j]]


@ti.func
def normal_force(c, P: ti.template(), M: ti.template(), terms: ti.template()):
    """Normal force (> 0 repels) of a contact (`geometry.ContactT`): the enabled normal laws,
    summed in registry order."""
    f = 0.0
    for law in ti.static(registry.NORMAL):
        if ti.static(registry.enabled(law, terms)):
            f += law.normal(c, P, M)
    return f


@ti.func
def _record_overlap(deepest: ti.template(), i, delta):
    """deepest.value[r] = max(deepest.value[r], delta) for particle i's replica r (`Deepest`); the
    plain read first spares the atomic (and the contention of every thread on one address) for
    the many contacts below the maximum."""
    r = deepest.replica[i]
    if delta > deepest.value[r]:
        ti.atomic_max(deepest.value[r], delta)


@ti.func
def friction(xi, theta, v_c, n, area, r_star, w_rel, P: ti.template(), terms: ti.template(), dt):
    """Tangential force on the second body and rolling torque on the first, for a contact of
    circle area `area` (nm^2). xi: tangential history (nm); theta: rolling history (rad); v_c:
    velocity of the second body's contact point relative to the first's; w_rel = omega_1 - omega_2.
    Returns (f_t, new xi, rolling torque, new theta)."""
    f_t = ti.Vector([0.0, 0.0, 0.0])
    m_roll = ti.Vector([0.0, 0.0, 0.0])
    new_xi = ti.Vector([0.0, 0.0, 0.0])
    new_theta = ti.Vector([0.0, 0.0, 0.0])
    if ti.static(terms & tangential.BIT):
        f_t, new_xi = tangential.force(xi, v_c, n, area, P, dt)
    if ti.static(terms & rolling.BIT):
        m_roll, new_theta = rolling.torque(theta, w_rel, n, area, r_star, P, dt)
    return f_t, new_xi, m_roll, new_theta


@ti.func
def nonbonded_pair(s, r, n, v_rel, w_i, w_j, r_i, r_j, xi, theta, k_n, deepest: ti.template(), i, P: ti.template(),
                   M: ti.template(), terms: ti.template(), dt):
    """Non-bonded contact of a pair (first particle i) at nominal gap s, centre distance r (nm)
    and unit normal n from i to j: (force on j, torque on i, torque on j, new tangential and
    rolling history); its DEM overlap into i's replica's row of `deepest`."""
    force = ti.Vector([0.0, 0.0, 0.0])
    t_i = ti.Vector([0.0, 0.0, 0.0])
    t_j = ti.Vector([0.0, 0.0, 0.0])
    new_xi = ti.Vector([0.0, 0.0, 0.0])
    new_theta = ti.Vector([0.0, 0.0, 0.0])
    S = M.shape[None]
    if s < S.reach:
        c = pair_contact(s, v_rel.dot(n), k_n, r_i, r_j, S)
        force = normal_force(c, P, M, terms) * n
        _record_overlap(deepest, i, c.delta)
        if ti.static(terms & FRICTION):
            if c.delta > 0.0:
                d_i, d_j = r_i + S.contact_shell, r_j + S.contact_shell
                a_i = (r * r + d_i * d_i - d_j * d_j) / (2.0 * r)  # centre i to the contact plane
                a_j = r - a_i
                v_c = v_rel - (a_i * w_i + a_j * w_j).cross(n)
                f_t, new_xi, m_roll, new_theta = friction(xi, theta, v_c, n, contact_area(d_i, d_j, r), c.r_star,
                                                          w_i - w_j, P, terms, dt)
                force += f_t
                t_i = -a_i * n.cross(f_t) + m_roll
                t_j = -a_j * n.cross(f_t) - m_roll
    return force, t_i, t_j, new_xi, new_theta


@ti.func
def bridge_pair(b, r, n, v_rel, w_i, w_j, r_i, r_j, shell, B: ti.template(), dt, options: ti.template()):
    """Sinter bridge b of a pair at centre distance r (nm), unit normal n from i to j, with the
    kinematics of `options` (`sinter_bridge.BridgeModel.levers`: the shear point divides the
    centre line in the ratio of the radii, or sits on the contact spheres of radius R + shell):
    (force on j, torque on i, torque on j, sigma, tau, distance from i to the shear point); the
    beam state of b updated."""
    a_i = r * r_i / (r_i + r_j)
    a_j = r - a_i
    w_rel = w_j - w_i
    if ti.static(options & LIGGGHTS_NANO):
        a_i, a_j = r_i + shell, r_j + shell
        w_rel = (a_j * w_j - a_i * w_i) / r
    v_c = v_rel - (a_i * w_i + a_j * w_j).cross(n)
    bond = B.data[b]
    BP = B.params[None]
    f_n, f_s, m_b, m_t = beam_update(r, n, bond.normal, bond.f_n, bond.f_s, bond.m_b, bond.m_t, v_rel.dot(n), v_c,
                                     w_rel, 0.5 * (w_i + w_j) * dt, bond.length0, bond.r_sb, BP, dt, options)
    B.data[b].f_n = f_n
    B.data[b].f_s = f_s
    B.data[b].m_b = m_b
    B.data[b].m_t = m_t
    B.data[b].normal = n
    force = f_n * n + f_s
    moment = m_b + m_t * n
    sigma, tau = bridge_stresses(f_n, f_s, m_b, m_t, bond.r_sb, options)
    return force, -a_i * n.cross(f_s) - moment, -a_j * n.cross(f_s) + moment, sigma, tau, a_i


@ti.func
def _log_break(b, step, kind, sigma, tau, where, B: ti.template()):
    k = ti.atomic_add(B.n_breaks[None], 1)
    if k < B.breaks.shape[0]:
        B.breaks[k].bond = b
        B.breaks[k].step = step
        B.breaks[k].kind = kind
        B.breaks[k].sigma = sigma
        B.breaks[k].tau = tau
        B.breaks[k].pos = where


@ti.kernel
def pair_forces(n_pairs: ti.i32, S: ti.template(), box: ti.types.vector(3, ti.f64), L: ti.template(),
                B: ti.template(), deepest: ti.template(), step: ti.i32, M: ti.template(), dt: ti.f64,
                terms: ti.template(), mode: ti.template(), options: ti.template(), compensated: ti.template()):
    """`pair_force` of every listed pair, in parallel."""
    for p in range(n_pairs):
        pair_force(p, S, box, L, B, deepest, step, M, dt, terms, mode, options, compensated)


@ti.func
def pair_force(p, S: ti.template(), box, L: ti.template(), B: ti.template(), deepest: ti.template(), step,
               M: ti.template(), dt, terms: ti.template(), mode: ti.template(), options: ti.template(),
               compensated: ti.template()):
    """Pair p = (i, j) of L.pairs: force on j into L.f_pair[p], torques on i and j into L.tq_i,
    L.tq_j; the tangential and rolling histories L.xi[p], L.theta[p] advanced by the step dt (0:
    evaluate only); the largest DEM overlap into its replica's row of `deepest`. L.k_n[p] from `pair_stiffnesses`
    (at each neighbour rebuild). `mode` (compile time): BRIDGES, an intact sinter bridge
    L.pair_bond[p] >= 0 replaces the non-bonded laws (acts beside them with the ON_BONDED bit
    of `options`, the bridge options of `sinter_bridge.BridgeModel.options`), and one that
    breaks is logged (at `step`) and the pair goes on non-bonded from this step; RIGID, pairs
    within one aggregate exert nothing; SINGLE, every pair is non-bonded."""
    i, j = L.pairs[p][0], L.pairs[p][1]
    P = pair_params(M, S, i, j)
    d = separation(S.pos[i], S.pos[j], box, False)
    if ti.static(compensated):
        d += S.pos_lo[j] - S.pos_lo[i]
    r = d.norm()
    s = r - S.radius[i] - S.radius[j]
    n = d * (1.0 / r)  # one division, not three
    v_rel = S.vel[j] - S.vel[i]
    force = ti.Vector([0.0, 0.0, 0.0])
    t_i = ti.Vector([0.0, 0.0, 0.0])
    t_j = ti.Vector([0.0, 0.0, 0.0])
    new_xi = ti.Vector([0.0, 0.0, 0.0])
    new_theta = ti.Vector([0.0, 0.0, 0.0])
    bonded = 0
    if ti.static(mode == BRIDGES):
        b = L.pair_bond[p]
        if b >= 0:
            if B.data[b].intact != 0:
                f_b, tb_i, tb_j, sigma, tau, a_i = bridge_pair(b, r, n, v_rel, S.omega[i], S.omega[j],
                                                               S.radius[i], S.radius[j],
                                                               M.shape[None].contact_shell, B, dt, options)
                _record_overlap(deepest, i, M.shape[None].delta_h - s)
                BP = B.params[None]
                normal = TENSION  # the fibre stress; a pushed bridge's, with compression_breaks: COMPRESSION
                if ti.static(options & COMPRESSION_BREAKS):
                    normal = ti.select(B.data[b].f_n <= 0.0, TENSION, COMPRESSION)
                kind = ti.cast(sigma > BP.sigma_c, ti.i32) * normal + ti.cast(tau > BP.tau_c, ti.i32) * SHEAR
                if kind != 0:  # broken: from this step on the pair is non-bonded only
                    B.data[b].intact = 0
                    _log_break(b, step, kind, sigma, tau, S.pos[i] + a_i * n, B)
                else:
                    bonded = 1
                    force, t_i, t_j = f_b, tb_i, tb_j
    skip = bonded
    if ti.static(options & ON_BONDED):
        skip = 0
    if ti.static(mode == RIGID):
        if S.aggregate[i] == S.aggregate[j] and S.aggregate[i] >= 0:
            skip = 1
    if skip == 0:
        f_c, tc_i, tc_j, new_xi, new_theta = nonbonded_pair(s, r, n, v_rel, S.omega[i], S.omega[j], S.radius[i],
                                                            S.radius[j], L.xi[p], L.theta[p], L.k_n[p], deepest,
                                                            i, P, M, terms, dt)
        force += f_c
        t_i += tc_i
        t_j += tc_j
    L.xi[p] = new_xi
    L.theta[p] = new_theta
    L.f_pair[p] = force
    L.tq_i[p] = t_i
    L.tq_j[p] = t_j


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
def wall_force(h, n, v_wall, v_i, w_i, r_i, xi, theta, k_n, P: ti.template(), M: ti.template(),
               terms: ti.template(), dt):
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
    S = M.shape[None]
    s = h - r_i
    delta = -1.0
    if s < S.reach:
        v_rel = v_wall - v_i
        c = wall_contact(s, v_rel.dot(n), k_n, r_i, S)
        delta = c.delta
        on_wall = normal_force(c, P, M, terms) * n
        if ti.static(terms & FRICTION):
            if delta > 0.0:
                lever = h - S.contact_shell  # the wall's DEM surface lies contact_shell above it
                v_c = v_rel - (lever * w_i).cross(n)
                f_t, new_xi, m_roll, new_theta = friction(xi, theta, v_c, n,
                                                          wall_contact_area(r_i + S.contact_shell, lever), c.r_star,
                                                          w_i, P, terms, dt)
                on_wall += f_t
                torque = -lever * n.cross(f_t) + m_roll
        force = -on_wall
    return force, torque, new_xi, new_theta, delta


@ti.func
def wall_contact_force(i, k: ti.template(), model: ti.template(), h, n, v_wall, S: ti.template(), W: ti.template(),
                       P: ti.template(), M: ti.template(), terms: ti.template(), dt):
    """Particle i against wall k (0 substrate, 1 plate) of `model` (compile time: hertz_wall.PAIR,
    the pair laws `wall_force` with `terms`; HERTZ, `hertz_wall.force` plus the surface terms of
    `terms`) at distance h, n the unit normal towards the wall, the wall moving at v_wall; the
    wall histories W.xi[i, k], W.theta[i, k] advanced. Returns (force, torque, DEM overlap as
    the pair laws count it, delta_h - (h - R))."""
    fw = ti.Vector([0.0, 0.0, 0.0])
    tw = ti.Vector([0.0, 0.0, 0.0])
    dw = -1.0
    if ti.static(model == hertz_wall.PAIR):
        fw, tw, xw, rw, dw = wall_force(h, n, v_wall, S.vel[i], S.omega[i], S.radius[i], W.xi[i, k], W.theta[i, k],
                                        W.k_n[i], P, M, terms, dt)
        W.xi[i, k] = xw
        W.theta[i, k] = rw
    else:
        shape = M.shape[None]
        v_rel = v_wall - S.vel[i]
        fw, tw, xw, rw = hertz_wall.force(h, n, v_rel, S.omega[i], S.radius[i] + shape.contact_shell, S.mass[i],
                                          W.xi[i, k], W.theta[i, k], W.hertz[k], dt)
        W.xi[i, k] = xw
        W.theta[i, k] = rw  # the Hertz wall's rolling torque (epsd2), in the rolling history's place
        if ti.static(terms & registry.SURFACE):
            s = h - S.radius[i]
            if s < shape.reach:
                fw -= normal_force(wall_contact(s, v_rel.dot(n), 0.0, S.radius[i], shape), P, M,
                                   terms & registry.SURFACE) * n
        dw = shape.delta_h - (h - S.radius[i])
    return fw, tw, dw


@ti.kernel
def gather(n: ti.i32, row_start: ti.template(), col_start: ti.template(), col_items: ti.template(),
           L: ti.template(), S: ti.template(), W: ti.template(), force: ti.template(), torque: ti.template(),
           deepest: ti.template(), M: ti.template(), terms: ti.template(),
           sub_terms: ti.template(), plate_terms: ti.template(), walls: ti.template(), models: ti.template(),
           dt: ti.f64, kick_dt: ti.f64, compensated: ti.template()):
    """`gather_particle` of every particle, in parallel."""
    for i in range(n):
        gather_particle(i, row_start, col_start, col_items, L, S, W, force, torque, deepest, M,
                        terms, sub_terms, plate_terms, walls, models, dt, kick_dt, compensated)


@ti.func
def gather_particle(i, row_start: ti.template(), col_start: ti.template(), col_items: ti.template(),
                    L: ti.template(), S: ti.template(), W: ti.template(), force: ti.template(), torque: ti.template(),
                    deepest: ti.template(), M: ti.template(), terms: ti.template(),
                    sub_terms: ti.template(), plate_terms: ti.template(), walls: ti.template(), models: ti.template(),
                    dt, kick_dt, compensated: ti.template()):
    """Force and torque of particle i: its pair contributions in list order, then the substrate
    (z = 0) and its replica's plate (at W.plates[r] = (z, v)) when `walls` has them, each of its
    model (`models`: the substrate's | the plate's << 1, hertz_wall.PAIR or HERTZ) with its terms
    (`sub_terms`, `plate_terms`), the wall histories advanced by dt; W.sub_fz[i] and
    W.plate_fz[i] get the z force of particle i on the substrate and on the plate, and
    W.plate_fz_sum[i] accumulates the latter. Ends with the second half kick of the velocity-Verlet
    step over kick_dt (`integrate.half_kick`, damped by the replica's W.decay; 0: none), which saves a
    launch."""
    f = ti.Vector([0.0, 0.0, 0.0])
    t = ti.Vector([0.0, 0.0, 0.0])
    z = S.pos[i][2]
    if ti.static(compensated):
        z += S.pos_lo[i][2]
    for p in range(row_start[i], row_start[i + 1]):
        f -= L.f_pair[p]
        t += L.tq_i[p]
    for k in range(col_start[i], col_start[i + 1]):
        p = col_items[k]
        f += L.f_pair[p]
        t += L.tq_j[p]
    if ti.static(walls):
        P = pair_params(M, S, i, i)
        if ti.static(walls & SUBSTRATE):
            fw, tw, dw = wall_contact_force(i, 0, models & 1, z, ti.Vector([0.0, 0.0, -1.0]),
                                            ti.Vector([0.0, 0.0, 0.0]), S, W, P, M, sub_terms, dt)
            f += fw
            t += tw
            W.sub_fz[i] = -fw[2]
            _record_overlap(deepest, i, dw)
        if ti.static(walls & PLATE):
            plate = W.plates[W.replica[i]]
            fw, tw, dw = wall_contact_force(i, 1, models >> 1, plate[0] - z, ti.Vector([0.0, 0.0, 1.0]),
                                            ti.Vector([0.0, 0.0, plate[1]]), S, W, P, M, plate_terms, dt)
            f += fw
            t += tw
            W.plate_fz[i] = -fw[2]
            W.plate_fz_sum[i] += -fw[2]
            _record_overlap(deepest, i, dw)
    force[i] = f
    torque[i] = t
    if kick_dt != 0.0:  # damped by its replica's factors
        half_kick(i, S.vel, S.omega, force, torque, S.mass, S.inertia, S.flags, kick_dt, W.decay[W.replica[i]])


@ti.kernel
def normal_force_samples(r_i: ti.types.ndarray(), r_j: ti.types.ndarray(), c_i: ti.types.ndarray(),
                         c_j: ti.types.ndarray(), s: ti.types.ndarray(), out: ti.types.ndarray(), M: ti.template(),
                         terms: ti.template()):
    """out[k] = normal force (> 0 repels) of a resting pair of nominal radii r_i[k], r_j[k] (r_j <= 0:
    a wall) and components c_i[k], c_j[k] at nominal gap s[k]: the laws the pair kernel uses, for
    time-step control and tests."""
    for k in range(out.shape[0]):
        S = M.shape[None]
        P = M.pairs[c_i[k], c_j[k]]
        c0 = wall_contact(0.0, 0.0, 0.0, r_i[k], S)
        if r_j[k] > 0.0:
            c0 = pair_contact(0.0, 0.0, 0.0, r_i[k], r_j[k], S)
        k_n = hertz.repulsion_stiffness(c0, P, M)
        c = wall_contact(s[k], 0.0, k_n, r_i[k], S)
        if r_j[k] > 0.0:
            c = pair_contact(s[k], 0.0, k_n, r_i[k], r_j[k], S)
        out[k] = normal_force(c, P, M, terms)


@ti.kernel
def pair_stiffnesses(n_pairs: ti.i32, pairs: ti.template(), S: ti.template(), k_n: ti.template(), M: ti.template()):
    """k_n[p] of every listed pair (it depends on the radii and components only, so it is computed
    per rebuild)."""
    for p in range(n_pairs):
        i, j = pairs[p][0], pairs[p][1]
        k_n[p] = hertz.repulsion_stiffness(pair_contact(0.0, 0.0, 0.0, S.radius[i], S.radius[j], M.shape[None]),
                            pair_params(M, S, i, j), M)


@ti.kernel
def wall_stiffnesses(n: ti.i32, S: ti.template(), k_wall: ti.template(), M: ti.template()):
    """k_wall[i]: k_n of particle i against a wall."""
    for i in range(n):
        k_wall[i] = hertz.repulsion_stiffness(wall_contact(0.0, 0.0, 0.0, S.radius[i], M.shape[None]),
                                              pair_params(M, S, i, i), M)


@ti.kernel
def bond_energies(n_bonds: ti.i32, bonds: ti.template(), bparams: ti.template(), out: ti.template()):
    """out[b] = elastic energy (ag nm^2/ps^2) stored in bridge b (0 when broken)."""
    for b in range(n_bonds):
        out[b] = 0.0
        if bonds[b].intact != 0:
            bond = bonds[b]
            out[b] = bridge_energy(bond.f_n, bond.f_s, bond.m_b, bond.m_t, bond.length0, bond.r_sb, bparams[None])

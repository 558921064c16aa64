"""Non-bonded contact laws of TiO2 nanoparticles (docs/dem.md), as small Taichi functions.

Kernel units throughout: lengths nm, time ps, mass ag, force ag nm/ps^2 (1e-6 N), torque and
energy ag nm^2/ps^2 (1e-15 J), stress ag/(nm ps^2) (1e12 Pa). Sign convention of normal forces:
positive repels. `s` is the nominal gap r - R_1 - R_2 (nominal radii include the water layer);
the DEM spheres overlap by delta = delta_h - s, delta_h = 2 contact_shell (0.15 nm), so the nominal
centre distance is the rest distance of an isolated pair.

Each law is one function; `taichi_dem.forces` composes the ones a config enables with
`ti.static` switches.
"""
import math

import taichi as ti


@ti.func
def hertz_repulsion(k_n, r_star, delta):
    """F_rep = k_n sqrt(R* delta) delta for delta > 0, else 0.
    k_n: ag/(nm ps^2) (N/m^2); R*: reduced DEM radius, nm; delta: DEM overlap, nm."""
    return k_n * ti.sqrt(r_star * ti.max(delta, 0.0)) * ti.max(delta, 0.0)


@ti.func
def calibrated_stiffness(f_adh_nominal, r_star, delta_h):
    """k_n so that repulsion balances adhesion at the nominal distance (delta = delta_h):
    k_n = -F_adh(s = 0) / (sqrt(R*) delta_h^1.5). F_adh in force units (< 0), lengths nm."""
    return -f_adh_nominal / (ti.sqrt(r_star) * delta_h ** 1.5)


@ti.func
def solvation(core_gap, r_core, f0_const, f0_slope, period, min_gap):
    """Oscillatory solvation force F_solv = F_0 cos(2 pi D / p) exp(-D / p),
    F_0 = f0_const + f0_slope R_c, for core gap D >= min_gap, else 0.
    core_gap D, R_c (harmonic core radius 2 r_1 r_2/(r_1 + r_2)), period p: nm; f0_const: force
    units; f0_slope: force units per nm."""
    f = 0.0
    if core_gap >= min_gap:
        f = (f0_const + f0_slope * r_core) * ti.cos(2.0 * math.pi * core_gap / period) * ti.exp(-core_gap / period)
    return f


@ti.func
def van_der_waals(hamaker, r_star, core_gap, min_gap, cutoff):
    """Hamaker attraction F = -A R* / (6 D^2), D the core gap clamped below at min_gap, 0 beyond
    cutoff. A: energy units; R*, D: nm."""
    f = 0.0
    if core_gap < cutoff:
        d = ti.max(core_gap, min_gap)
        f = -hamaker * r_star / (6.0 * d * d)
    return f


@ti.func
def normal_damping(gamma_n, r_star, v_n):
    """F_damp = -gamma_n (2 R*)^2 v_n; v_n = normal relative velocity (> 0 separating), nm/ps;
    gamma_n in ag/(nm^2 ps) (N s/m^3)."""
    return -gamma_n * (2.0 * r_star) ** 2 * v_n


@ti.func
def contact_area(r_i, r_j, r):
    """Area (nm^2) of the circle where spheres of radii r_i, r_j at centre distance r intersect:
    pi [r_i^2 - ((r_i^2 - r_j^2 + r^2) / (2 r))^2], 0 when they do not."""
    x = (r_i * r_i - r_j * r_j + r * r) / (2.0 * r)
    return math.pi * ti.max(r_i * r_i - x * x, 0.0)


@ti.func
def wall_contact_area(r_i, h):
    """Area (nm^2) of the circle where a sphere of radius r_i at distance h from a plane cuts it."""
    return math.pi * ti.max(r_i * r_i - h * h, 0.0)


@ti.func
def rotate_into_plane(xi, n):
    """Tangential history xi projected onto the plane normal to n, its length kept (the contact
    plane turns with the pair)."""
    length = xi.norm()
    t = xi - xi.dot(n) * n
    t_len = t.norm()
    out = t * 0.0
    if t_len > 0.0:
        out = t * (length / t_len)
    return out


@ti.func
def sawtooth_tangential(xi, f_max, slip_length):
    """Saw-tooth friction on the accumulated tangential displacement xi (nm) of the second body's
    contact point relative to the first's: spring k_t = f_max / slip_length acting on the second
    body, F = -k_t xi; when k_t |xi| > f_max the force is capped at f_max and xi resets to 0.
    Returns (force on the second body, new xi)."""
    k_t = f_max / slip_length
    force = -k_t * xi
    new_xi = xi
    magnitude = k_t * xi.norm()
    if magnitude > f_max:
        force = force * (f_max / magnitude)
        new_xi = xi * 0.0
    return force, new_xi


@ti.func
def rolling_spring(theta, m_r, k_r):
    """Elastic-plastic rolling resistance (EPSD2, Iwashita and Oda): theta (rad, a vector in the
    contact plane) is the accumulated rolling rotation of the first body relative to the second;
    the torque on the first body is M = -k_r theta (k_r in torque units per rad), capped at
    |M| = m_r = tau_r A_c R*, where theta is cut back to m_r / k_r (plastic rolling). A torque
    below m_r is held without creep. Returns (torque on the first body, new theta); the second
    body gets minus the torque."""
    torque = -k_r * theta
    new_theta = theta
    magnitude = torque.norm()
    if magnitude > m_r:
        torque = torque * (m_r / magnitude)
        new_theta = theta * (m_r / magnitude)
    return torque, new_theta

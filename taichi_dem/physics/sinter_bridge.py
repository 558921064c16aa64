"""Sinter bridges (docs/dem.md): Potyondy-Cundall parallel-bond beams between touching
particles of the same aggregate, created once at the start and never re-formed.

Geometry of a bridge of radius r_sb = BRIDGE_RATIO x min(R_i, R_j) (nominal radii) and rest
length L0 (the centre distance at creation): A = pi r_sb^2, I = pi r_sb^4 / 4, J = 2 I.
Stiffnesses per unit area k_n = E / L0, k_s = G / L0, G = E / (2 (1 + nu)).

Per step, with the bond axis n from i to j, the relative velocity v_c of j's bond point against
i's and the relative spin w = omega_j - omega_i (all on j, i gets the reaction):

    F_n = -k_n A (r - L0)                        (the axial increment -k_n A dU_n, integrated exactly)
    F_s += -k_s A (v_c - (v_c . n) n) dt         shear force
    M_t += -k_s J (w . n) dt                     twisting moment (along n)
    M_b += -k_n I (w - (w . n) n) dt             bending moment

The stored F_s and M_b turn with the bond before each increment: first by the mean spin of the
two particles (omega_i + omega_j) dt / 2, then by the smallest rotation that takes the turned old
axis onto the new one. A rigid motion of the pair therefore leaves the stored vectors unchanged in
the bond frame, and the model is frame-independent. The bridge breaks when

    sigma = -F_n / A + |M_b| r_sb / I > sigma_c   (tension; compression lowers the fibre stress)
    tau   = |F_s| / A + |M_t| r_sb / J > tau_c.

Options (`BridgeModel.options`, compiled in; docs/models/sinter_bridge.md has why the defaults
differ): LIGGGHTS_NANO takes the rates and the history update of LIGGGHTS-NANO's bond model
(`cohesion_model_bond.h`): the axial force incremental, -k_n A (v . n) dt, and every stored
vector projected onto the new axis instead of turned with the pair; the shear rate at the
surfaces of the contact spheres, v_c = v_rel - ((R_i + s) w_i + (R_j + s) w_j) x n; the bending
and twisting rate ((R_j + s) w_j - (R_i + s) w_i) / r (s the contact shell). COMPRESSION_BREAKS
counts |F_n| / A in the fibre stress, compression too. ON_BONDED lets the non-bonded laws act on
a bonded pair as well (LIGGGHTS adds the bond to the pair style's force).

Units: kernel units (nm, ps, ag); stresses ag/(nm ps^2) = 1e12 Pa.
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from taichi_dem.units import Dim, to_kernel

BRIDGE_RATIO = 0.48
TENSION, SHEAR, COMPRESSION = 1, 2, 4  # break criterion bits (COMPRESSION: compression_breaks, pushed)
CRITERIA = {TENSION: "tension", SHEAR: "shear", TENSION | SHEAR: "tension+shear", COMPRESSION: "compression",
            COMPRESSION | SHEAR: "compression+shear"}
LIGGGHTS_NANO, COMPRESSION_BREAKS, ON_BONDED = 1, 2, 4  # bits of BridgeModel.options
KINEMATICS = {"potyondy_cundall": 0, "liggghts_nano": LIGGGHTS_NANO}

BridgeParamsT = ti.types.struct(youngs=ti.f64, shear_modulus=ti.f64, sigma_c=ti.f64, tau_c=ti.f64)


def bridge_radius(r_i, r_j):
    """Sinter-bridge radius of a pair (same unit as the radii; arrays allowed)."""
    return BRIDGE_RATIO * np.minimum(r_i, r_j)


@dataclass(frozen=True)
class BridgeModel:
    """Beam material in kernel units: Young's modulus, shear modulus, tensile and shear strength
    (ag/(nm ps^2))."""

    youngs: float
    shear_modulus: float
    sigma_c: float
    tau_c: float
    kinematics: str = "potyondy_cundall"
    compression_breaks: bool = False

    @classmethod
    def from_config(cls, cfg) -> "BridgeModel":
        """From the [sinter_bridge] section (SI)."""
        stress = lambda v: to_kernel(v, Dim.PRESSURE)  # noqa: E731
        return cls(youngs=stress(cfg.youngs_modulus),
                   shear_modulus=stress(cfg.youngs_modulus / (2.0 * (1.0 + cfg.poisson_ratio))),
                   sigma_c=stress(cfg.tensile_strength), tau_c=stress(cfg.shear_strength),
                   kinematics=cfg.kinematics, compression_breaks=cfg.compression_breaks)

    @property
    def options(self) -> int:
        """The compile-time bits of the kinematics and the break rule (module docstring)."""
        return KINEMATICS[self.kinematics] | (COMPRESSION_BREAKS if self.compression_breaks else 0)

    def levers(self, r, r_i, r_j, contact_shell):
        """Distances (nm) from the centres of i and j to the point where the shear force acts:
        the centre line divided in the ratio of the radii, or (liggghts_nano) the contact
        radii R + contact_shell (arrays allowed)."""
        if self.kinematics == "liggghts_nano":
            return np.asarray(r_i) + contact_shell, np.asarray(r_j) + contact_shell
        a_i = np.asarray(r) * r_i / (np.asarray(r_i) + r_j)
        return a_i, r - a_i

    def params(self):
        return BridgeParamsT(youngs=self.youngs, shear_modulus=self.shear_modulus, sigma_c=self.sigma_c,
                             tau_c=self.tau_c)

    def break_stretch(self, length0):
        """Largest stretch r - L0 (nm) an intact bridge of rest length L0 reaches: pure tension
        breaks it at sigma = E (r - L0) / L0 = sigma_c; bending adds to the fibre stress and shear
        has its own criterion, so neither lets it stretch further (arrays allowed)."""
        return self.sigma_c / self.youngs * np.asarray(length0)

    def angular_frequencies_sq(self, r_sb, length0, a_i, a_j, m_i, m_j, i_i, i_j) -> np.ndarray:
        """Squared angular frequencies (1/ps^2) of the stiffest mode of each bridge (arrays):
        axial E A/L0 on the reduced mass; shear G A/L0 on the bond point, which the force both
        translates and turns (1/m_i + 1/m_j + a_i^2/I_i + a_j^2/I_j); bending E I/L0 and
        twisting G J/L0 on 1/I_i + 1/I_j. a_i, a_j: centre to bond point (nm)."""
        area = np.pi * r_sb**2
        second = np.pi * r_sb**4 / 4.0
        inv_m = 1.0 / m_i + 1.0 / m_j
        inv_i = 1.0 / i_i + 1.0 / i_j
        modes = [self.youngs * area / length0 * inv_m,
                 self.shear_modulus * area / length0 * (inv_m + a_i**2 / i_i + a_j**2 / i_j),
                 self.youngs * second / length0 * inv_i,
                 self.shear_modulus * 2.0 * second / length0 * inv_i]
        return np.max(modes, axis=0)


SMALL_ANGLE_SQ = 1e-4  # below (0.01 rad)^2 `rotation` sums its series: no sqrt, division or trig


@ti.func
def rotation(w):
    """Rodrigues' coefficients (cos a, sin(a)/a, (1 - cos a)/a^2) of the rotation by the vector w
    (its direction the axis, its length a the angle, rad), for `rotated`. Below a = 0.01 rad (a
    bond's turn in a step is about 1e-4 rad) their Taylor series in a^2 to a^6, whose first
    omitted terms (a^8/40320 and smaller) lie below the rounding of 1; above, the trig functions."""
    a2 = w.dot(w)
    c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0)))
    sin_a = 1.0 - a2 * (1.0 / 6.0 - a2 * (1.0 / 120.0 - a2 * (1.0 / 5040.0)))
    versine_a2 = 0.5 - a2 * (1.0 / 24.0 - a2 * (1.0 / 720.0 - a2 * (1.0 / 40320.0)))
    if a2 > SMALL_ANGLE_SQ:
        a = ti.sqrt(a2)
        c = ti.cos(a)
        sin_a = ti.sin(a) / a
        versine_a2 = (1.0 - c) / a2
    return c, sin_a, versine_a2


@ti.func
def rotated(v, w, c, sin_a, versine_a2):
    """v rotated by the rotation vector w, with its coefficients from `rotation` (Rodrigues'
    formula, v c + (w x v) sin(a)/a + w (w . v) (1 - cos a)/a^2)."""
    return v * c + w.cross(v) * sin_a + w * (w.dot(v) * versine_a2)


@ti.func
def aligned(v, k, c, inv_1c):
    """v rotated by the smallest rotation that takes a unit vector a onto a unit vector b, given
    k = a x b, c = a . b and inv_1c = 1 / max(1 + c, 1e-12) (one division for the vectors of a
    bond)."""
    return v * c + k.cross(v) + k * (k.dot(v) * inv_1c)


@ti.func
def turn_with_bond(f_s, m_b, n_old, n, spin):
    """The stored bond vectors f_s and m_b carried from axis n_old to axis n: turned by the mean
    particle rotation `spin` (rotation vector, rad), then by the smallest rotation that takes the
    turned old axis onto n; both rotations set up once for the two vectors."""
    if spin.dot(spin) != 0.0:
        c, sin_a, versine_a2 = rotation(spin)
        f_s = rotated(f_s, spin, c, sin_a, versine_a2)
        m_b = rotated(m_b, spin, c, sin_a, versine_a2)
        n_old = rotated(n_old, spin, c, sin_a, versine_a2)
    k_a, c_a = n_old.cross(n), n_old.dot(n)
    inv_1c = 1.0 / ti.max(1.0 + c_a, 1e-12)
    return aligned(f_s, k_a, c_a, inv_1c), aligned(m_b, k_a, c_a, inv_1c)


@ti.func
def carry(f_n, f_s, m_b, m_t, n_old, n, spin, options: ti.template()):
    """The stored bond values (axial force f_n and twisting moment m_t along the old axis n_old,
    shear force f_s, bending moment m_b) carried onto the new axis n: turned with the bond
    (`turn_with_bond`, by the mean rotation `spin`), or with LIGGGHTS_NANO projected onto it
    (the axial parts scaled by n_old . n, the normal parts of f_s and m_b dropped)."""
    if ti.static(options & LIGGGHTS_NANO):
        c = n_old.dot(n)
        f_n, m_t = f_n * c, m_t * c
        f_s = f_s - f_s.dot(n) * n
        m_b = m_b - m_b.dot(n) * n
    else:
        f_s, m_b = turn_with_bond(f_s, m_b, n_old, n, spin)
    return f_n, f_s, m_b, m_t


@ti.func
def beam_update(r, n, n_old, f_n, f_s, m_b, m_t, v_n, v_c, w_rel, spin, length0, r_sb, BP: ti.template(), dt,
                options: ti.template()):
    """One update of a bridge (module docstring). r: centre distance (nm); n, n_old: bond axis now
    and at the last update; f_n, f_s, m_b, m_t: stored axial force, shear force, bending moment
    and twisting moment (scalar along n) on j; v_n (nm/ps): normal relative velocity of j; v_c
    (nm/ps): j's shear point relative to i's; w_rel (1/ps): bending and twisting rate; spin: mean
    rotation of the pair over the step (rad). Returns the updated (f_n, f_s, m_b, m_t): f_n < 0
    pulls j towards i; the axial force is -k_n A (r - L0) exactly, or with LIGGGHTS_NANO the
    carried one plus -k_n A v_n dt."""
    area = math.pi * r_sb * r_sb
    second = 0.25 * math.pi * r_sb ** 4
    inv_l0 = 1.0 / length0
    k_n, k_s = BP.youngs * inv_l0, BP.shear_modulus * inv_l0
    f_n, f_s, m_b, m_t = carry(f_n, f_s, m_b, m_t, n_old, n, spin, options)
    du = v_c * dt
    dth = w_rel * dt
    twist = dth.dot(n)
    f_s = f_s - k_s * area * (du - du.dot(n) * n)
    m_b = m_b - k_n * second * (dth - twist * n)
    m_t = m_t - k_s * 2.0 * second * twist
    if ti.static(options & LIGGGHTS_NANO):
        f_n = f_n - k_n * area * v_n * dt
    else:
        f_n = -k_n * area * (r - length0)
    return f_n, f_s, m_b, m_t


@ti.func
def bridge_stresses(f_n, f_s, m_b, m_t, r_sb, options: ti.template()):
    """(sigma, tau): largest tensile fibre stress -F_n/A + |M_b| r_sb/I (|F_n|/A with
    COMPRESSION_BREAKS) and largest shear stress |F_s|/A + |M_t| r_sb/J of a bridge (stress
    units)."""
    inv_r = 1.0 / r_sb
    inv_area = inv_r * inv_r * (1.0 / math.pi)  # 1 / A
    r_over_i = 4.0 * inv_area * inv_r  # r_sb / I = 4 / (pi r_sb^3); r_sb / J is half of it
    axial = -f_n
    if ti.static(options & COMPRESSION_BREAKS):
        axial = ti.abs(f_n)
    return axial * inv_area + m_b.norm() * r_over_i, f_s.norm() * inv_area + ti.abs(m_t) * 0.5 * r_over_i


@ti.func
def bridge_energy(f_n, f_s, m_b, m_t, length0, r_sb, BP: ti.template()):
    """Elastic energy stored in a bridge: F_n^2/(2 k_n A) + |F_s|^2/(2 k_s A) + M_t^2/(2 k_s J)
    + |M_b|^2/(2 k_n I) (energy units)."""
    area = math.pi * r_sb * r_sb
    second = 0.25 * math.pi * r_sb ** 4
    k_n, k_s = BP.youngs / length0, BP.shear_modulus / length0
    return 0.5 * (f_n * f_n / (k_n * area) + f_s.dot(f_s) / (k_s * area) + m_t * m_t / (k_s * 2.0 * second)
                  + m_b.dot(m_b) / (k_n * second))

"""The Hertz wall (docs/models/walls.md, `[walls.substrate]` / `[walls.plate]` with model =
"hertz"): a bare plane contact as LIGGGHTS's `fix wall/gran model hertz tangential history`,
with the wall's own material, instead of the pair laws. Kernel units (nm, ps, ag).

For a sphere of DEM radius R_c = R + contact_shell at distance h from the plane, overlap
delta = R_c - h > 0, mass m, approach speed v_n and tangential slip velocity u_t of its contact
point (LIGGGHTS normal_model_hertz.h, tangential_model_history.h):

    F_n = 4/3 E* sqrt(R_c delta) delta + gamma_n v_n,     gamma_n = -2 sqrt(5/6) beta sqrt(2 E* sqrt(R_c delta) m)
    xi += u_t dt (kept in the tangent plane),  F_t = -k_t xi - gamma_t u_t,  k_t = 8 G* sqrt(R_c delta),
    gamma_t = -2 sqrt(5/6) beta sqrt(k_t m);   if k_t |xi| > mu |F_n|: xi scaled to mu |F_n| / k_t, F_t = -k_t xi
    beta = ln e / sqrt(ln^2 e + pi^2),  1/E* = (1 - nu_p^2)/E_p + (1 - nu_w^2)/E_w,
    1/G* = 2 (2 - nu_p)(1 + nu_p)/E_p + 2 (2 - nu_w)(1 + nu_w)/E_w.

Rolling friction (LIGGGHTS `rolling_friction epsd2`, rolling_model_epsd2.h; `rolling_friction`
mu_r > 0): an elastic-plastic spring torque on the sphere's spin across the normal,
w_t = w - (w . n) n,

    M_r += k_t R_c^2 w_t dt,  |M_r| <= mu_r R_c |F_n|  (scaled back onto the limit),  torque -M_r,

no dashpot; the stored M_r is dropped when the contact opens.
"""
from __future__ import annotations

import math
from typing import Annotated, Literal

import taichi as ti
from pydantic import Field, StrictBool

from taichi_dem.quantity import Length, Pressure, Section
from taichi_dem.units import Dim, to_kernel

PAIR, HERTZ = 0, 1  # wall models, a compile-time switch of the gather kernel
MODELS = {"pair": PAIR, "hertz": HERTZ}

HertzWallT = ti.types.struct(e_star=ti.f64, g_star=ti.f64, beta=ti.f64, mu=ti.f64, mu_r=ti.f64)


class WallSection(Section):
    """One wall: `model` "pair" (the pair laws of [contact] with R* = R_i, the wall a sphere of
    infinite radius with the particles' shells) or "hertz" (this section's material: Young's
    modulus, Poisson ratio, restitution coefficient, friction coefficient, rolling friction
    coefficient of LIGGGHTS's epsd2 model, 0: none); `adhesion`: the surface forces of [contact]
    (capillary, solvation, van der Waals, electrostatic) act on the wall's contacts. `mesh`: the
    wall as a mesh file (an STL of a LIGGGHTS scene; a relative path is relative to the config
    file) in the frame of the scene's input, its points x `mesh_scale` + `mesh_move` (LIGGGHTS's
    `scale` and `move`): its face gives the wall's height (`taichi_dem.wall_mesh`)."""

    model: Literal["pair", "hertz"] = "pair"
    adhesion: StrictBool = True
    youngs_modulus: Annotated[Pressure, Field(gt=0)] = 56e9
    poisson_ratio: Annotated[float, Field(gt=-1.0, le=0.5)] = 0.28  # 0.5: incompressible, as LIGGGHTS allows
    restitution: Annotated[float, Field(gt=0.0, le=1.0)] = 0.1
    friction: Annotated[float, Field(ge=0.0)] = 0.2
    rolling_friction: Annotated[float, Field(ge=0.0)] = 0.0
    mesh: Annotated[str, Field(min_length=1)] | None = None
    mesh_scale: Annotated[float, Field(gt=0.0)] = 1.0
    mesh_move: tuple[Length, Length, Length] = (0.0, 0.0, 0.0)


class PlateWallSection(WallSection):
    """The plate: as a wall, non-stick by default (no surface forces: it lifts off cleanly)."""

    adhesion: StrictBool = False


class WallsSection(Section):
    """The walls' models (docs/models/walls.md) and the particles' elastic constants a Hertz wall
    uses (LIGGGHTS's per-type youngsModulus and poissonsRatio of the particles)."""

    particle_youngs_modulus: Annotated[Pressure, Field(gt=0)] = 56e9
    particle_poisson_ratio: Annotated[float, Field(gt=-1.0, le=0.5)] = 0.28
    substrate: WallSection = WallSection()
    plate: PlateWallSection = PlateWallSection()


def effective_moduli(walls: WallsSection, wall: WallSection) -> tuple[float, float]:
    """(E*, G*) in Pa of the particles against `wall`."""
    e_p, nu_p, e_w, nu_w = walls.particle_youngs_modulus, walls.particle_poisson_ratio, wall.youngs_modulus, \
        wall.poisson_ratio
    e_star = 1.0 / ((1 - nu_p**2) / e_p + (1 - nu_w**2) / e_w)
    g_star = 1.0 / (2 * (2 - nu_p) * (1 + nu_p) / e_p + 2 * (2 - nu_w) * (1 + nu_w) / e_w)
    return e_star, g_star


def params(walls: WallsSection, wall: WallSection) -> dict[str, float]:
    """The kernel struct values (kernel units) of one wall."""
    e_star, g_star = effective_moduli(walls, wall)
    log_e = math.log(wall.restitution)
    return {"e_star": to_kernel(e_star, Dim.PRESSURE), "g_star": to_kernel(g_star, Dim.PRESSURE),
            "beta": log_e / math.sqrt(log_e**2 + math.pi**2), "mu": wall.friction, "mu_r": wall.rolling_friction}


def stiffest(e_star: float, g_star: float, r_c, delta: float):
    """The larger of the normal tangent stiffness dF_n/d delta = 2 E* sqrt(R_c delta) and the
    tangential spring with the rotation it drives, 3.5 x 8 G* sqrt(R_c delta) (kernel units,
    numpy-able), for the time step."""
    root = (r_c * delta) ** 0.5
    return max(2.0 * e_star, 3.5 * 8.0 * g_star) * root


@ti.func
def force(h, n, v_rel, w_i, r_c, mass, xi, m_roll, H, dt):
    """A sphere of DEM radius r_c, mass `mass`, spin w_i at distance h from the plane, n the unit
    normal towards the plane, v_rel = v_wall - v_i, tangential history xi and rolling torque
    m_roll: (force on the sphere, torque on it, new xi, new m_roll)."""
    f = ti.Vector([0.0, 0.0, 0.0])
    torque = ti.Vector([0.0, 0.0, 0.0])
    new_xi = ti.Vector([0.0, 0.0, 0.0])
    new_roll = ti.Vector([0.0, 0.0, 0.0])
    delta = r_c - h
    if delta > 0.0:
        root = ti.sqrt(r_c * delta)
        s_n = 2.0 * H.e_star * root
        k_t = 8.0 * H.g_star * root
        v_n = -v_rel.dot(n)  # > 0: the sphere approaches the wall
        f_n = 4.0 / 3.0 * H.e_star * root * delta - 2.0 * ti.sqrt(5.0 / 6.0) * H.beta * ti.sqrt(s_n * mass) * v_n
        u = -v_rel + (h * w_i).cross(n)  # the sphere's contact point relative to the wall
        u_t = u - u.dot(n) * n
        new_xi = xi - xi.dot(n) * n + u_t * dt
        f_t = -k_t * new_xi
        cap = H.mu * ti.abs(f_n)
        spring = k_t * new_xi.norm()
        if spring > cap:  # sliding: the spring at the Coulomb limit, no damping (LIGGGHTS)
            new_xi *= cap / spring
            f_t = -k_t * new_xi
        else:
            f_t += 2.0 * ti.sqrt(5.0 / 6.0) * H.beta * ti.sqrt(k_t * mass) * u_t
        f = -f_n * n + f_t
        torque = (h * n).cross(f_t)
        if H.mu_r > 0.0:
            new_roll = m_roll + k_t * r_c * r_c * (w_i - w_i.dot(n) * n) * dt
            limit = H.mu_r * r_c * ti.abs(f_n)
            size = new_roll.norm()
            if size > limit:
                new_roll *= limit / size
            torque -= new_roll
    return f, torque, new_xi, new_roll

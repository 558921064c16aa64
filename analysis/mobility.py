"""Aerosol mobility of spheres and aggregates (docs/mobility.md): how a grown aggregate moves
through the carrier gas on its way to the substrate. SI units throughout.

Gas (air by default): viscosity by Sutherland's law, mu = mu_0 (T / T_0)^1.5 (T_0 + S) / (T + S),
mean free path lambda = (mu / p) sqrt(pi k T / (2 m)). A sphere of radius r: Knudsen number
Kn = lambda / r, Cunningham slip correction C_c = 1 + Kn (A1 + A2 exp(-A3 / Kn)) (Allen & Raabe
1985), friction f = 6 pi mu r / C_c, diffusion coefficient D = k T / f (Stokes-Einstein).

An aggregate has two radii (`aggregate_mobility`): the projected-area radius R_pa = sqrt(PA / pi),
PA its projected area averaged over random orientations (the free-molecular mobility radius:
the drag of a free-molecular flow is set by the area the molecules see, Rogak, Flagan & Nguyen
1993), and the hydrodynamic radius R_h of the continuum limit, taken equal to the electrostatic
capacitance radius C (the Hubbard-Douglas approximation, within about 1 %), computed by
random walkers (walk-on-spheres, as ZENO does). Across the transition regime the adjusted-sphere
method (Dahneke 1973) joins them: f = 6 pi mu R_h / C_c(Kn_adj), Kn_adj = lambda R_h / R_pa^2, which
is 6 pi mu R_h in the continuum and the free-molecular drag of a sphere of radius R_pa at large
Kn. The mobility radius R_m is the radius of the sphere with the same friction.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from taichi_dem.units import BOLTZMANN

AVOGADRO = 6.02214076e23  # 1/mol
CUNNINGHAM = (1.142, 0.558, 0.999)  # Allen & Raabe (1985), Kn = lambda / r
GAS_CONSTANT = BOLTZMANN * AVOGADRO  # J/(mol K)
ACCOMMODATION = 0.9  # thermal accommodation of gas molecules on TiO2 (Waldmann's coefficient 0.55)


@dataclass(frozen=True)
class Gas:
    """A carrier gas at temperature (K) and pressure (Pa); air by default (Sutherland's constants
    of air, molar mass 28.97 g/mol)."""

    temperature: float = 293.15
    pressure: float = 101325.0
    molar_mass: float = 28.97e-3  # kg/mol
    mu_0: float = 1.716e-5  # Pa s at t_0
    t_0: float = 273.15
    sutherland: float = 110.4  # K

    @property
    def viscosity(self) -> float:
        """mu, Pa s."""
        t = self.temperature
        return self.mu_0 * (t / self.t_0) ** 1.5 * (self.t_0 + self.sutherland) / (t + self.sutherland)

    @property
    def mean_free_path(self) -> float:
        """lambda = (mu / p) sqrt(pi k T / (2 m)), m."""
        mass = self.molar_mass / AVOGADRO
        return self.viscosity / self.pressure * math.sqrt(math.pi * BOLTZMANN * self.temperature / (2.0 * mass))


def thermophoretic_velocity(gas: Gas, gradient: float) -> float:
    """Free-molecular thermophoretic speed down a temperature gradient (K/m), m/s: Waldmann's
    v = 3 / (4 (1 + pi alpha / 8)) nu |grad T| / T = 0.55 nu |grad T| / T (alpha = 0.9), nu = mu / rho the
    gas's kinematic viscosity, rho = p M / (R T). In the free-molecular regime an aggregate drifts as fast
    as its primary particles (Rosner, Mackowski & Garcia-Ybarra 1991)."""
    rho = gas.pressure * gas.molar_mass / (GAS_CONSTANT * gas.temperature)
    coefficient = 3.0 / (4.0 * (1.0 + math.pi * ACCOMMODATION / 8.0))
    return coefficient * gas.viscosity / rho * abs(gradient) / gas.temperature


def cunningham(knudsen):
    """C_c(Kn) = 1 + Kn (A1 + A2 exp(-A3 / Kn)), Kn = lambda / r."""
    kn = np.asarray(knudsen, dtype=np.float64)
    a1, a2, a3 = CUNNINGHAM
    return 1.0 + kn * (a1 + a2 * np.exp(-a3 / kn))


def sphere_friction(radius, gas: Gas = Gas()):
    """f = 6 pi mu r / C_c(lambda / r), kg/s."""
    r = np.asarray(radius, dtype=np.float64)
    return 6.0 * math.pi * gas.viscosity * r / cunningham(gas.mean_free_path / r)


def diffusion_coefficient(friction, gas: Gas = Gas()):
    """D = k T / f, m^2/s."""
    return BOLTZMANN * gas.temperature / np.asarray(friction, dtype=np.float64)


def adjusted_sphere_friction(r_h: float, r_pa: float, gas: Gas = Gas()) -> float:
    """f = 6 pi mu R_h / C_c(Kn_adj), Kn_adj = lambda R_h / R_pa^2 (Dahneke's adjusted sphere)."""
    return float(6.0 * math.pi * gas.viscosity * r_h / cunningham(gas.mean_free_path * r_h / r_pa**2))


def mobility_radius(friction: float, gas: Gas = Gas()) -> float:
    """The radius of the sphere whose friction (`sphere_friction`) is `friction`: f rises
    monotonically with r, so bisection on a log scale."""
    from scipy.optimize import brentq

    root = brentq(lambda ln_r: math.log(sphere_friction(math.exp(ln_r), gas) / friction), math.log(1e-12),
                  math.log(1.0), xtol=1e-14)
    return math.exp(root)


def projected_area(pos: np.ndarray, radius: np.ndarray, directions: np.ndarray, pixel: float) -> tuple[float, float]:
    """The projected area of spheres (the union of their discs, m^2) averaged over `directions`
    (`projection.project` at `pixel`), and its standard error over the directions."""
    from taichi_dem.analysis.projection import project

    areas = np.array([float((project(pos, radius, d, pixel=pixel).label >= 0).sum()) * pixel**2 for d in directions])
    return float(areas.mean()), float(areas.std(ddof=1) / math.sqrt(len(areas))) if len(areas) > 1 else 0.0


@ti.func
def _hash(x: ti.u32) -> ti.u32:
    """A 32-bit integer hash (Wellons' lowbias32): the walkers' random numbers, from counters, so
    the result does not depend on which thread runs which walker."""
    x ^= x >> 16
    x *= ti.u32(0x7FEB352D)
    x ^= x >> 15
    x *= ti.u32(0x846CA68B)
    x ^= x >> 16
    return x


@ti.func
def _uniform(seed: ti.u32, walker: ti.u32, draw: ti.u32) -> ti.f64:
    """A number in (0, 1) for draw `draw` of `walker`."""
    h = _hash(_hash(_hash(seed) ^ walker) ^ draw)
    return (ti.cast(h, ti.f64) + 0.5) / 4294967296.0


@ti.func
def _direction(seed: ti.u32, walker: ti.u32, draw: ti.u32) -> ti.math.vec3:
    z = 2.0 * _uniform(seed, walker, draw) - 1.0
    phi = 2.0 * math.pi * _uniform(seed, walker, draw + 1)
    s = ti.sqrt(ti.max(1.0 - z * z, 0.0))
    return ti.math.vec3(s * ti.cos(phi), s * ti.sin(phi), z)


@ti.kernel
def _walk(pos: ti.types.ndarray(), radius: ti.types.ndarray(), n: ti.i32, launch: ti.f64, shell: ti.f64,
          walkers: ti.i32, seed: ti.u32, max_steps: ti.i32, hits: ti.types.ndarray()):
    """Walk-on-spheres from the launch sphere (radius `launch` about the origin) until within
    `shell` of a sphere's surface (a hit) or lost to infinity; hits[k] = 1 for a hit."""
    for k in range(walkers):
        x = launch * _direction(seed, ti.u32(k), ti.u32(0))
        draw = ti.u32(2)
        hit = 0
        for _ in range(max_steps):
            d = 1e300
            for i in range(n):
                p = ti.math.vec3(pos[i, 0], pos[i, 1], pos[i, 2])
                d = ti.min(d, (x - p).norm() - radius[i])
            if d < shell:
                hit = 1
                break
            rho = x.norm()
            if rho > launch:  # outside: it comes back with probability launch / rho, else it is lost
                if _uniform(seed, ti.u32(k), draw) > launch / rho:
                    break
                # back onto the launch sphere, by the harmonic measure seen from x
                u = _uniform(seed, ti.u32(k), draw + 1)
                s = 1.0 / (rho + launch) + u * (1.0 / (rho - launch) - 1.0 / (rho + launch))
                t = ti.min(ti.max((rho * rho + launch * launch - 1.0 / (s * s)) / (2.0 * rho * launch), -1.0), 1.0)
                axis = x / rho
                side = ti.math.vec3(1.0, 0.0, 0.0)
                if ti.abs(axis[0]) > 0.9:
                    side = ti.math.vec3(0.0, 1.0, 0.0)
                e1 = axis.cross(side).normalized()
                e2 = axis.cross(e1)
                phi = 2.0 * math.pi * _uniform(seed, ti.u32(k), draw + 2)
                q = ti.sqrt(ti.max(1.0 - t * t, 0.0))
                x = launch * (t * axis + q * (ti.cos(phi) * e1 + ti.sin(phi) * e2))
                draw += 3
            else:
                x += d * _direction(seed, ti.u32(k), draw)
                draw += 2
        hits[k] = hit


def capacitance_radius(pos: np.ndarray, radius: np.ndarray, walkers: int = 100_000, seed: int = 0,
                       shell: float = 1e-4, max_steps: int = 100_000, margin: float = 1.0) -> tuple[float, float]:
    """The capacitance radius C of the union of spheres (m; a sphere's is its radius), by
    walk-on-spheres from an enclosing sphere of radius R (margin x the smallest about the
    spheres' centroid): C = R p, p the fraction of walkers that reach the object (within shell x
    the mean radius of its surface); returns C and its binomial standard error
    R sqrt(p (1 - p) / walkers). Deterministic for a seed."""
    pos, radius = np.asarray(pos, dtype=np.float64).reshape(-1, 3), np.asarray(radius, dtype=np.float64)
    centre = pos.mean(axis=0)
    scale = float(radius.mean())
    local = np.ascontiguousarray((pos - centre) / scale)
    r = np.ascontiguousarray(radius / scale)
    launch = float((np.linalg.norm(local, axis=1) + r).max()) * (1.0 + 1e-9) * float(margin)
    hits = np.zeros(int(walkers), np.int32)
    _walk(local, r, len(r), launch, float(shell), int(walkers), int(seed) & 0xFFFFFFFF, int(max_steps), hits)
    p = float(hits.mean())
    return launch * p * scale, launch * math.sqrt(p * (1.0 - p) / walkers) * scale


@dataclass(frozen=True)
class AggregateMobility:
    """One aggregate's radii (m) and transport in a gas: R_pa and its standard error over the
    orientations, R_h (= the capacitance radius) and its walker error, the adjusted-sphere
    friction (kg/s), diffusion coefficient (m^2/s), mobility radius (m) and Knudsen number
    lambda / R_m."""

    r_pa: float
    r_pa_error: float
    r_h: float
    r_h_error: float
    friction: float
    diffusion: float
    r_m: float
    knudsen: float


def aggregate_mobility(pos: np.ndarray, radius: np.ndarray, gas: Gas = Gas(), orientations: int = 32,
                       pixel: float | None = None, walkers: int = 20_000, seed: int = 0) -> AggregateMobility:
    """An aggregate's two radii and the transport they give in `gas` (module docstring)."""
    from taichi_dem.analysis.mixing import random_directions

    radius = np.asarray(radius, dtype=np.float64)
    pixel = float(radius.mean()) / 20.0 if pixel is None else pixel
    area, area_error = projected_area(pos, radius, random_directions(orientations, seed), pixel)
    r_pa = math.sqrt(area / math.pi)
    r_h, r_h_error = capacitance_radius(pos, radius, walkers, seed)
    friction = adjusted_sphere_friction(r_h, r_pa, gas)
    r_m = mobility_radius(friction, gas)
    return AggregateMobility(r_pa, 0.5 * r_pa * area_error / area, r_h, r_h_error, friction,
                             float(diffusion_coefficient(friction, gas)), r_m, gas.mean_free_path / r_m)


def mobility_fractal_fit(n, r_m, a) -> dict:
    """The mobility fractal law N = k_fm (R_m / a)^D_fm fitted over aggregates (particle counts
    `n`, mobility radii `r_m` and mean primary radii `a`, m): least squares of ln N on
    ln(R_m / a) (`mixing.polynomial_fit`), D_fm and k_fm with their standard errors and the RMS
    of the residual in ln N."""
    from taichi_dem.analysis.mixing import polynomial_fit

    x, y = np.log(np.asarray(r_m, dtype=np.float64) / np.asarray(a, dtype=np.float64)), np.log(np.asarray(n, float))
    fit = polynomial_fit(x, y, 1)
    (log_k, d_fm), covariance = fit["coefficients"], np.asarray(fit["covariance"])
    return {"fractal_dimension": float(d_fm), "fractal_dimension_error": float(np.sqrt(covariance[1, 1])),
            "prefactor": float(np.exp(log_k)), "prefactor_log_error": float(np.sqrt(covariance[0, 0])),
            "residual_log_rms": fit["residual_rms"], "aggregates": int(len(x))}

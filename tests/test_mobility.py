"""Aerosol mobility (analysis/mobility.py) against closed forms: the gas's viscosity and mean free
path, Stokes-Cunningham for a sphere in every regime, its inversion, the walkers' capacitance of
a sphere and of two touching spheres, the adjusted sphere's two limits, and a single sphere as
an aggregate."""
import math

import numpy as np
import pytest

from taichi_dem.analysis.mobility import (CUNNINGHAM, Gas, adjusted_sphere_friction, aggregate_mobility,
                                          capacitance_radius, cunningham, diffusion_coefficient, mobility_radius,
                                          sphere_friction)

A = 10e-9


def test_air_at_room_conditions():
    air = Gas()
    assert air.viscosity == pytest.approx(1.8134e-5, rel=1e-3)  # Sutherland at 20 C
    assert air.mean_free_path == pytest.approx(65.4e-9, rel=0.02)  # 65-68 nm in the handbooks
    assert Gas(pressure=50662.5).mean_free_path == pytest.approx(2 * air.mean_free_path)  # lambda ~ 1 / p


@pytest.mark.parametrize("r", [1e-9, 10e-9, 100e-9, 10e-6])
def test_a_sphere_is_stokes_cunningham_in_every_regime(r):
    """f = 6 pi mu r / C_c with C_c = 1 + Kn (1.142 + 0.558 exp(-0.999 / Kn)), written out here
    again; D = k T / f; the mobility radius of that friction is r."""
    air = Gas()
    mu, lam = air.viscosity, air.mean_free_path
    kn = lam / r
    expected = 6 * math.pi * mu * r / (1 + kn * (1.142 + 0.558 * math.exp(-0.999 / kn)))
    assert float(sphere_friction(r, air)) == pytest.approx(expected, rel=1e-14)
    assert float(diffusion_coefficient(expected, air)) == pytest.approx(1.380649e-23 * 293.15 / expected, rel=1e-14)
    assert mobility_radius(expected, air) == pytest.approx(r, rel=1e-10)


def test_cunningham_limits():
    """C_c -> 1 in the continuum; C_c -> Kn (A1 + A2) in the free-molecular limit (Epstein)."""
    assert float(cunningham(1e-6)) == pytest.approx(1.0, abs=1e-5)
    assert float(cunningham(1e4)) / 1e4 == pytest.approx(sum(CUNNINGHAM[:2]), rel=1e-4)


def test_adjusted_sphere_has_both_limits():
    """Kn_adj = lambda R_h / R_pa^2: f -> 6 pi mu R_h in the continuum and -> the free-molecular
    drag of a sphere of radius R_pa, 6 pi mu R_pa^2 / (lambda (A1 + A2)), at low pressure."""
    r_h, r_pa = 50e-9, 40e-9
    dense = Gas(pressure=1e9)
    assert adjusted_sphere_friction(r_h, r_pa, dense) == pytest.approx(6 * math.pi * dense.viscosity * r_h, rel=1e-3)
    thin = Gas(pressure=10.0)
    free = 6 * math.pi * thin.viscosity * r_pa**2 / (thin.mean_free_path * sum(CUNNINGHAM[:2]))
    assert adjusted_sphere_friction(r_h, r_pa, thin) == pytest.approx(free, rel=1e-3)
    sphere = adjusted_sphere_friction(A, A, Gas())
    assert sphere == pytest.approx(float(sphere_friction(A)), rel=1e-14)  # R_h = R_pa = r: the sphere itself


def test_walkers_find_the_capacitance_of_a_sphere_and_of_two_touching_ones(backend):
    """C = a for a sphere (launched from 3 a: a third of the walkers arrive); 2 a ln 2 for two
    touching equal spheres (the classical result; measured 1.3878 a against 1.3863 a, 0.7
    standard errors); each within 4 standard errors and the shell's bias (the hit shell 1e-4 a)."""
    one, error = capacitance_radius(np.zeros((1, 3)), np.array([A]), walkers=200_000, seed=1, margin=3.0)
    assert abs(one - A) < 4 * error + 2e-4 * A and 0 < error < 0.005 * A
    two, error = capacitance_radius(np.array([[-A, 0, 0], [A, 0, 0]]), np.array([A, A]), walkers=200_000, seed=2)
    assert abs(two - 2 * A * math.log(2)) < 4 * error + 2e-4 * A
    again, _ = capacitance_radius(np.array([[-A, 0, 0], [A, 0, 0]]), np.array([A, A]), walkers=200_000, seed=2)
    assert again == two  # deterministic for a seed


def test_a_single_sphere_as_an_aggregate_is_the_sphere(backend):
    got = aggregate_mobility(np.zeros((1, 3)), np.array([A]), walkers=50_000)
    assert got.r_pa == pytest.approx(A, rel=0.01)  # pixels of a twentieth of the radius
    assert got.r_h == pytest.approx(A, abs=4 * got.r_h_error + 2e-4 * A)
    assert got.r_m == pytest.approx(A, rel=0.02) and got.friction == pytest.approx(float(sphere_friction(A)), rel=0.03)


@pytest.mark.slow  # twelve aggregates grown and projected 16 times each (about 40 s)
def test_projected_area_of_dlca_like_aggregates_follows_the_published_relation(backend):
    """Tunable aggregates Df = 1.8, kf = 1.3 of a = 10 nm: the orientation-averaged projected
    area follows N = k_a (A_a / (pi a^2))^alpha with k_a = 1.15, alpha = 1.09 (Koylu et al. 1995,
    soot aggregates of Df ~ 1.8), i.e. R_pa / a = 0.938 N^0.459: the fitted exponent within 0.02
    and each size within 6 % (measured 0.947 N^0.466 over N = 16-256)."""
    from taichi_dem.analysis.mixing import random_directions
    from taichi_dem.analysis.mobility import projected_area
    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import make_aggregates

    sizes, radii = [], []
    for n in (16, 48, 128):
        cfg = validate_config({"aggregates": {
            "count": 4, "fractal_dimension": 1.8, "prefactor": 1.3, "cluster_size": 8,
            "radius": {"kind": "monodisperse", "value": "10 nm"}, "size": {"kind": "monodisperse", "value": n}}})
        snap, _ = make_aggregates(cfg.aggregates, 3)
        for a in np.unique(snap.aggregate):
            keep = snap.aggregate == a
            area, _ = projected_area(snap.pos[keep], snap.radius[keep], random_directions(16, int(a)), 0.5e-9)
            sizes.append(n)
            radii.append(math.sqrt(area / math.pi) / A)
    exponent, log_prefactor = np.polyfit(np.log(sizes), np.log(radii), 1)
    assert abs(exponent - 1 / (2 * 1.09)) < 0.02
    published = (np.array(sizes) / 1.15) ** (1 / (2 * 1.09))
    assert np.all(np.abs(np.array(radii) / published - 1) < 0.06)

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


def test_a_monodisperse_mobility_diameter_gives_the_laws_count(tmp_path):
    """One mobility diameter (a table of one row, as an SMPS bin): every aggregate has the
    law's N = k_fm (d_m / 2a)^D_fm, rounded; a lognormal's median N is the law at its median
    diameter; the defaults are Cai & Sorensen's R_m = 0.99 a N^0.43."""
    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import count_distribution

    (tmp_path / "smps.csv").write_text("kind,value,probability\nmobility_diameter_nm,60,1\n")
    size = validate_config({"aggregates": {"size": {"kind": "mobility", "table": str(tmp_path / "smps.csv"),
                                                    "primary_radius": "5 nm"}}}).aggregates.size
    law = count_distribution(size)
    assert law.fractal_dimension == pytest.approx(1 / 0.43) and law.prefactor == pytest.approx(0.99 ** (-1 / 0.43))
    expected = round(0.99 ** (-1 / 0.43) * (30 / 5) ** (1 / 0.43))
    assert set(law.sample(np.random.default_rng(1), 500)) == {expected}
    assert law.diameters_of(np.array([expected]))[0] == pytest.approx(60e-9, rel=0.01)
    lognormal = validate_config({"aggregates": {"size": {"kind": "mobility", "geometric_mean": "40 nm", "sigma_g": 1.5,
                                                         "primary_radius": "5 nm"}}}).aggregates.size
    sizes = count_distribution(lognormal).sample(np.random.default_rng(2), 20_001)
    assert np.median(sizes) == pytest.approx(0.99 ** (-1 / 0.43) * 4 ** (1 / 0.43), abs=1.0)


def test_mobility_sizes_and_the_aggregates_mobility_round_trip(backend, tmp_path):
    """The aggregates stage with sizes from lognormal mobility diameters and the mobility on:
    the sizes follow the conversion (results, plot); each grown aggregate's mobility radius by
    the project's own calculation, put back through the mobility law fitted over them, gives its
    particle count within 3 x the fit's residual; D_fm and k_fm reported."""
    import csv
    import json

    from helpers import assert_plot
    from taichi_dem.cli import main

    (tmp_path / "c.toml").write_text(
        '[run]\nstages = ["aggregates"]\nseed = 4\n[aggregates]\ncount = 10\n[aggregates.size]\nkind = "mobility"\n'
        'geometric_mean = "40 nm"\nsigma_g = 1.5\nmax = 150\n[aggregates.mobility]\nenabled = true\norientations = 4\n'
        'walkers = 1000\n')
    assert main(["run", str(tmp_path / "c.toml"), "--out", str(tmp_path / "run")]) == 0
    results = json.loads((tmp_path / "run" / "results.json").read_text())["aggregates"]
    sizes = results["size_from_mobility"]
    assert sizes["fractal_dimension"] == pytest.approx(1 / 0.43) and 1 <= sizes["counts"]["min"] <= sizes["counts"][
        "max"] <= 150
    assert_plot(tmp_path / "run" / "plots" / "aggregates_mobility_sizes.png")
    fit = results["mobility"]
    assert 1.5 < fit["fractal_dimension"] < 3.0 and fit["aggregates"] == 10
    with open(tmp_path / "run" / "aggregates_mobility.csv") as f:
        rows = list(csv.DictReader(f))
    n = np.array([float(r["n"]) for r in rows])
    back = fit["prefactor"] * (np.array([float(r["r_m"]) / float(r["a_m"]) for r in rows])) ** fit["fractal_dimension"]
    assert np.all(np.abs(np.log(back / n)) <= 3 * fit["residual_log_rms"] + 1e-12)
    assert fit["residual_log_rms"] < 0.1


def test_thermophoretic_speed_of_air_at_room_temperature():
    """Waldmann's free-molecular speed 3 / (4 (1 + pi alpha / 8)) nu |grad T| / T with alpha = 0.9,
    nu of air at 20 C and 1 atm from the tables (1.516e-5 m^2/s): 2.86 mm/s at 1e5 K/m."""
    from taichi_dem.analysis.mobility import Gas, thermophoretic_velocity

    expected = 3.0 / (4.0 * (1.0 + math.pi * 0.9 / 8.0)) * 1.516e-5 * 1e5 / 293.15
    assert thermophoretic_velocity(Gas(), 1e5) == pytest.approx(expected, rel=0.01)
    assert thermophoretic_velocity(Gas(), -1e5) == thermophoretic_velocity(Gas(), 1e5)

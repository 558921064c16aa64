"""Capillary + solvation adhesion against the published checkpoints of the TiO2 contact model."""
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from taichi_dem.physics.capillary import capillary_force, size_class, surface_tension, water_layer

@lru_cache(maxsize=None)
def default_model(radius_nm: float):
    """The default contact model for one particle size (the table takes about a second)."""
    from taichi_dem.config import ContactSection
    from taichi_dem.model import ContactModel

    return ContactModel.from_config(ContactSection(), np.array([radius_nm]))


CHECKPOINTS = np.loadtxt(Path(__file__).parent.parent / "data" / "adhesion_checkpoints.csv", delimiter=",", skiprows=3)


def test_water_layer_and_surface_tension_tables():
    assert water_layer(0.0) == pytest.approx(0.262533)
    assert water_layer(0.5) == pytest.approx(0.4097 + (0.5 - 0.422529) / (0.629865 - 0.422529) * (0.486277 - 0.4097))
    assert surface_tension(0, 0.5) == pytest.approx(0.1335, abs=1e-4)  # the data table: smallest class at RH 0.5
    assert list(size_class([4.0, 5.0, 6.9, 7.0, 9.5])) == [0, 1, 1, 2, 3]


def test_capillary_ruptures_and_attracts():
    gaps = np.linspace(-0.5, 3.0, 200)
    f = capillary_force(gaps, 2.65, surface_tension(0, 0.5), 0.5)
    assert (f <= 0).all() and f[0] < 0 and f[-1] == 0
    bridged = np.flatnonzero(f < 0)
    assert np.all(np.diff(bridged) == 1)  # one connected bridged range, then rupture
    assert np.all(np.diff(f[bridged]) > 0)  # attraction weakens with the gap


def meniscus_and_solvation_nN(d_nm: float, s_nm: float, rh: float, gamma=None) -> float:
    """F_cap + F_solv (nN) of an equal pair of nominal diameter d at nominal gap s, evaluated here
    from the meniscus equations (`capillary_force`) and the solvation closed form; gamma (N/m)
    defaults to the code's surface tension of the pair's class."""
    from taichi_dem.config import ContactSection

    cs = ContactSection()
    shell, layer = cs.water_shell * 1e9, water_layer(rh)
    core = d_nm / 2 - shell
    gamma = surface_tension(int(size_class(2 * core)), rh) if gamma is None else gamma
    capillary = float(capillary_force(s_nm + 2 * shell - 2 * layer, core + layer, gamma, rh))
    gap, period = s_nm + 2 * shell, cs.solvation_period * 1e9
    f0 = cs.solvation_force * 1e9 + cs.solvation_force_slope * core
    solvation = f0 * np.cos(2 * np.pi * gap / period) * np.exp(-gap / period) if gap >= cs.solvation_min_gap * 1e9 \
        else 0.0
    return capillary + solvation


@pytest.mark.parametrize("d_nm, r_nm, expected_nN", [tuple(row) for row in CHECKPOINTS])
def test_rounded_surface_tension_reproduces_the_checkpoints(d_nm, r_nm, expected_nN):
    """The published tables used gamma rounded to 0.001 N/m (0.133 N/m for the 4 nm class where
    the code keeps 0.1335): with it the meniscus equations give the checkpoints to 5e-4, or to
    half the last printed digit where that is coarser (-2.73 nN has three)."""
    gamma = round(surface_tension(int(size_class(d_nm - 2 * 0.285)), 0.5), 3)
    got = meniscus_and_solvation_nN(d_nm, r_nm - d_nm, 0.5, gamma)
    digits = 0.5 * 10.0 ** -(len(f"{expected_nN}".split(".")[1]))
    assert abs(got - expected_nN) <= max(5e-4 * abs(expected_nN), digits)


@pytest.mark.parametrize("d_nm, r_nm, expected_nN", [tuple(row) for row in CHECKPOINTS])
def test_adhesion_matches_checkpoints(backend, d_nm, r_nm, expected_nN):
    """F_cap + F_solv read through the kernels' table and laws: the equations evaluated here with
    the code's surface tension to 2e-4 (the table), and the checkpoints within the 0.2-0.7 %
    offset of the physical against the rounded surface tension."""
    from dem_helpers import normal_forces
    from taichi_dem.model import CAPILLARY, SOLVATION

    radius = d_nm / 2
    model = default_model(radius)
    s = r_nm - d_nm
    adhesion = normal_forces(model, radius, radius, [s], CAPILLARY | SOLVATION) - normal_forces(model, radius, radius, [s], 0)
    got = float(adhesion[0, 0]) * 1e3  # kernel force units -> nN
    assert got == pytest.approx(meniscus_and_solvation_nN(d_nm, s, 0.5), rel=2e-4, abs=1e-5)
    assert abs(got - expected_nN) <= 0.008 * abs(expected_nN)


def test_calibrated_repulsion_balances_adhesion(backend):
    """k_n of a 5-5 nm pair is 2.63e10 N/m^2 and the pair force vanishes at the nominal distance."""
    from dem_helpers import normal_forces

    model = default_model(2.5)
    full = normal_forces(model, 2.5, 2.5, [0.0], model.terms)[0, 0]
    assert abs(full) < 1e-9
    rep = normal_forces(model, 2.5, 2.5, [0.0], 0)[0, 0]  # repulsion alone at delta_h
    r_star = 2.575 / 2
    k_n = rep * 1e-6 / (np.sqrt(r_star * 1e-9) * (0.15e-9) ** 1.5)
    assert k_n == pytest.approx(2.63e10, rel=0.01)


def test_rest_distances_of_a_pair(backend):
    """The pair potential's minima (README, DEM): the deepest at s = 0 for every size; the
    solvation oscillation adds a second one at s = -0.17 nm for a 1.5/1.5 pair, 0.5-0.95 of the
    well deep, and none inside the contact for a 5/5 pair. Local minima of U(s) on a 0.0001 nm grid."""
    from taichi_dem.config import ContactSection
    from taichi_dem.model import ContactModel
    from taichi_dem.verify import pair_potential

    for radius, inner in ((1.5, True), (5.0, False)):
        for rh in (0.05, 0.5, 0.9):
            model = ContactModel.from_config(ContactSection(relative_humidity=rh), np.array([radius]))
            gaps, u = pair_potential(model, radius, radius, 20_001)
            k = np.flatnonzero((u[1:-1] < u[:-2]) & (u[1:-1] < u[2:])) + 1
            assert abs(gaps[np.argmin(u)]) < 2e-4
            deep = k[(gaps[k] < -0.05) & (u[k] < 0)]
            if inner:  # (at RH 0.9 a third, at -0.38 nm, 0.43 deep)
                second = deep[np.abs(gaps[deep] + 0.17) < 0.02]
                assert len(second) == 1 and 0.5 < u[second[0]] / u.min() < 0.95
            else:
                assert len(deep) == 0


def meniscus_of(r_i: float, r_j: float, rh: float) -> tuple[float, float, float]:
    """(meniscus radius R, gap offset D - s, surface tension) of nominal radii r_i, r_j (nm;
    r_j <= 0: a wall), evaluated here from the geometry of physics/adhesion.py's docstring."""
    shell, layer = 0.285, water_layer(rh)
    w_i = r_i - shell + layer
    if r_j > 0:
        w_j = r_j - shell + layer
        radius, core = 2 * w_i * w_j / (w_i + w_j), min(r_i, r_j) - shell
    else:
        radius, core = 2 * w_i, r_i - shell
    return radius, 2 * shell - 2 * layer, surface_tension(int(size_class(2 * core)), rh)


@pytest.mark.parametrize("rh", [0.2, 0.5, 0.9])
def test_capillary_table_against_the_meniscus_equations_over_the_film_radii(backend, rh):
    """The table of a 1.5-11.5 nm film read by the kernels, for pairs of six radii between the
    nodes and each on a wall, against the meniscus equations evaluated here: within 3e-3 of the
    pair's peak force away from the rupture, the rupture within 0.002 nm (the radius-blended table
    was off by up to 7 % and 0.048 nm at RH 0.5, 23 % and 0.07 nm at RH 0.9); the table states its
    own error in that range."""
    from dem_helpers import normal_forces
    from taichi_dem.config import ContactSection
    from taichi_dem.model import CAPILLARY, ContactModel

    radii = np.array([1.5, 2.5, 3.7, 5.0, 8.1, 11.5])
    model = ContactModel.from_config(ContactSection(relative_humidity=rh), radii)
    force_error, rupture_error = model.table.error()
    assert force_error < 2e-3 and rupture_error < 2e-3
    gaps = np.linspace(-0.5, model.reach + 0.05, 4001)
    for k, r_i in enumerate(radii):
        for r_j in [*radii[k:], -1.0]:
            table = (normal_forces(model, r_i, r_j, gaps, CAPILLARY) - normal_forces(model, r_i, r_j, gaps, 0))[0]
            radius, offset, gamma = meniscus_of(r_i, r_j, rh)
            exact = capillary_force(gaps + offset, radius, gamma, rh) * 1e-3  # nN -> kernel force units
            rupture = gaps[np.flatnonzero(exact < 0)[-1]]
            assert abs(gaps[np.flatnonzero(table < 0)[-1]] - rupture) < 0.002, (r_i, r_j)
            away = np.abs(gaps - rupture) > 0.005
            assert np.abs(table - exact)[away].max() < 3e-3 * np.abs(exact).max(), (r_i, r_j)

"""Capillary + solvation adhesion against the published checkpoints of the TiO2 contact model."""
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from taichi_dem.physics.adhesion import capillary_force, size_class, surface_tension, water_layer

@lru_cache(maxsize=None)
def default_model(radius_nm: float):
    """The default contact model for one particle size (the table takes about a second)."""
    from taichi_dem.config import ContactSection
    from taichi_dem.model import ContactModel

    return ContactModel.from_config(ContactSection(), np.array([radius_nm]))


CHECKPOINTS = np.loadtxt(Path(__file__).parent / "data" / "adhesion_checkpoints.csv", delimiter=",", skiprows=3)


def test_water_layer_and_surface_tension_tables():
    assert water_layer(0.0) == pytest.approx(0.262533)
    assert water_layer(0.5) == pytest.approx(0.4097 + (0.5 - 0.422529) / (0.629865 - 0.422529) * (0.486277 - 0.4097))
    assert surface_tension(0, 0.5) == pytest.approx(0.1335, abs=1e-4)  # DESIGN.md: smallest class at RH 0.5
    assert list(size_class([4.0, 5.0, 6.9, 7.0, 9.5])) == [0, 1, 1, 2, 3]


def test_capillary_ruptures_and_attracts():
    gaps = np.linspace(-0.5, 3.0, 200)
    f = capillary_force(gaps, 2.65, surface_tension(0, 0.5), 0.5)
    assert (f <= 0).all() and f[0] < 0 and f[-1] == 0
    bridged = np.flatnonzero(f < 0)
    assert np.all(np.diff(bridged) == 1)  # one connected bridged range, then rupture
    assert np.all(np.diff(f[bridged]) > 0)  # attraction weakens with the gap


@pytest.mark.parametrize("d_nm, r_nm, expected_nN", [tuple(row) for row in CHECKPOINTS])
def test_adhesion_matches_checkpoints(backend, d_nm, r_nm, expected_nN):
    """F_cap + F_solv read through the kernels' table and laws: within 2 % or 0.05 nN."""
    from dem_helpers import normal_forces
    from taichi_dem.model import CAPILLARY, SOLVATION

    radius = d_nm / 2
    model = default_model(radius)
    s = r_nm - d_nm
    adhesion = normal_forces(model, radius, radius, [s], CAPILLARY | SOLVATION) - normal_forces(model, radius, radius, [s], 0)
    got = float(adhesion[0, 0]) * 1e3  # kernel force units -> nN
    assert abs(got - expected_nN) <= max(0.02 * abs(expected_nN), 0.05)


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

"""Diffusive DLCA: geometry, sticking and determinism on a small periodic box."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from helpers import assert_aggregates_connected
from taichi_dem.config import ConfigError, validate_config


@pytest.fixture(scope="module")
def dlca(backend):
    from taichi_dem.generation.diffusive import DiffusionParams, diffuse

    radius = np.random.default_rng(3).uniform(3.0, 6.0, 600)
    params = DiffusionParams(volume_fraction=0.03, target_clusters=15, seed=4)
    return diffuse(radius, params)[0], params


def test_target_reached_and_particles_kept(dlca):
    snap, params = dlca
    assert snap.n == 600
    assert 1 <= snap.aggregate.max() + 1 <= params.target_clusters


def _periodic_pairs(snap, factor):
    box = snap.box
    p = snap.pos % box
    pairs = cKDTree(p, boxsize=box).query_pairs(2 * snap.radius.max() * factor, output_type="ndarray")
    d = p[pairs[:, 1]] - p[pairs[:, 0]]
    d -= box * np.round(d / box)
    ratio = np.linalg.norm(d, axis=1) / (snap.radius[pairs[:, 0]] + snap.radius[pairs[:, 1]])
    return pairs, ratio


def test_no_overlap_and_sticking(dlca):
    snap, params = dlca
    pairs, ratio = _periodic_pairs(snap, params.contact_factor)
    assert ratio.min() >= 1.001  # moves stop at first contact
    touching = pairs[ratio < params.contact_factor]
    # every touching pair belongs to one aggregate: clusters stick on contact
    assert np.all(snap.aggregate[touching[:, 0]] == snap.aggregate[touching[:, 1]])
    assert {tuple(p) for p in np.sort(touching, axis=1)} == {tuple(p) for p in snap.bonds}


def test_aggregates_are_connected(dlca):
    snap, _ = dlca
    assert_aggregates_connected(snap)


def test_positions_are_contiguous_per_cluster(dlca):
    snap, _ = dlca
    d = np.linalg.norm(snap.pos[snap.bonds[:, 1]] - snap.pos[snap.bonds[:, 0]], axis=1)
    assert d.max() < 1.02 * 2 * snap.radius.max()  # no bond jumps across the box


def test_same_seed_same_result(backend, dlca):
    from taichi_dem.generation.diffusive import diffuse

    snap, params = dlca
    again = diffuse(np.random.default_rng(3).uniform(3.0, 6.0, 600), params)[0]
    np.testing.assert_array_equal(again.pos, snap.pos)
    np.testing.assert_array_equal(again.aggregate, snap.aggregate)


def test_config_checks():
    with pytest.raises(ConfigError, match="below diffusive.particles"):
        validate_config({"aggregates": {"method": "diffusive", "count": 50, "diffusive": {"particles": 40}}})
    with pytest.raises(ConfigError, match="one component"):
        validate_config({"aggregates": {"method": "diffusive", "count": 5, "components": 2}})


@pytest.mark.slow
def test_fractal_dimension_of_the_dlca_ensemble(backend):
    """Three boxes of 20,000 monomers (5 nm) at volume fraction 0.01 aggregated down to 400
    clusters (a mean of 50 monomers each): the pooled clusters of N >= 30 (about 650) give
    Df = 1/slope of ln(Rg/a) on ln N within 3 standard errors of the DLCA value 1.78, the error
    below 0.05. Measured 1.824 +- 0.029 (kf 1.22; 1.833, 1.830, 1.809 per seed). Later, at 100 clusters (a mean of 200),
    the clusters crowd their box (their size is their spacing) and Df rises to 1.92 +- 0.03, as
    DLCA does on its way to a gel: that stage is not the dilute limit 1.78 describes. About 2.5 min."""
    from taichi_dem.analysis.aggregates import aggregate_table, fit_fractal
    from taichi_dem.generation.diffusive import DiffusionParams, diffuse

    n, rg_a = [], []
    for seed in (1, 2, 3):
        snap, _ = diffuse(np.full(20_000, 5.0), DiffusionParams(volume_fraction=0.01, target_clusters=400, seed=seed))
        t = aggregate_table(snap)
        n.append(t["n"])
        rg_a.append(t["rg"] / t["a"])
    n, rg_a = np.concatenate(n), np.concatenate(rg_a)
    big = n >= 30
    assert big.sum() >= 500
    df, kf, error = fit_fractal(n[big], rg_a[big])
    assert error < 0.05
    assert abs(df - 1.78) < 3 * error, (df, error)
    assert 1.0 < kf < 1.6  # DLCA: about 1.3

"""Tunable PCA + CCA: the fractal law, geometry and mixing, checked on generated ensembles."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from taichi_dem.analysis.aggregates import aggregate_table, coordination, fit_fractal
from taichi_dem.analysis.mixing import predicted_c_het
from helpers import assert_aggregates_connected
from taichi_dem.config import ConfigError, validate_config


@pytest.fixture(scope="module")
def grower(backend):
    """One grower with room for every ensemble of the module, in the process's pool: the kernels
    compile once."""
    from taichi_dem.generation.tunable import grower_for

    return grower_for(16384, 16384, 512)


def make(grower, seed=11, **aggregates):
    from taichi_dem.generation.aggregates import make_aggregates

    cfg = validate_config({"aggregates": aggregates}).aggregates
    return make_aggregates(cfg, seed)[0], cfg


@pytest.fixture(scope="module")
def thesis(grower):
    """150 aggregates of the thesis size distributions, default Df, kf, N_pc."""
    return make(grower, count=150)


def test_every_aggregate_obeys_the_law(thesis):
    snap, cfg = thesis
    t = aggregate_table(snap)  # a = arithmetic mean radius of the aggregate's own particles
    law = cfg.prefactor * (t["rg"] / t["a"]) ** cfg.fractal_dimension
    np.testing.assert_allclose(t["n"], law, rtol=0.01)
    assert np.abs(t["n"] / law - 1).max() < 1e-9  # in fact exact: the last CCA join uses actual Rg


def test_ensemble_fit(thesis):
    snap, _ = thesis
    t = aggregate_table(snap)
    df, kf, _ = fit_fractal(t["n"], t["rg"] / t["a"])
    assert abs(df - 1.80) <= 0.03 and abs(kf - 1.30) <= 0.05
    # the point-mass Rg fit gives a lower Df (the tunable method: ~1.75)
    df_pm, _, _ = fit_fractal(t["n"], t["rg_point_mass"] / t["a"])
    assert 1.70 < df_pm < 1.79


def test_no_overlap_and_connected(thesis):
    snap, cfg = thesis
    pos, r = snap.pos, snap.radius
    tree = cKDTree(pos)
    pairs = tree.query_pairs(2 * r.max() * cfg.contact_factor, output_type="ndarray")
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1) / (r[pairs[:, 0]] + r[pairs[:, 1]])
    same = snap.aggregate[pairs[:, 0]] == snap.aggregate[pairs[:, 1]]
    assert d.min() >= cfg.overlap_factor  # no overlap anywhere (aggregates are laid out apart)
    assert np.all(same[d < cfg.contact_factor])  # aggregates do not touch each other
    # bonds are exactly the touching pairs inside aggregates
    touching = np.sort(pairs[d < cfg.contact_factor], axis=1)
    assert {tuple(p) for p in touching} == {tuple(p) for p in snap.bonds}
    # every aggregate is one connected contact graph
    assert_aggregates_connected(snap)


def test_sizes_are_the_sampled_ones(thesis):
    from taichi_dem.generation.aggregates import plan

    snap, cfg = thesis
    sizes, clusters, radius, component = plan(cfg, 11)
    np.testing.assert_array_equal(np.bincount(snap.aggregate), sizes)
    np.testing.assert_allclose(snap.radius, radius * 1e-9)
    np.testing.assert_array_equal(np.bincount(snap.cluster), np.concatenate(clusters))


def test_same_seed_same_aggregates_other_seed_other(grower):
    a, _ = make(grower, count=20, seed=5)
    b, _ = make(grower, count=20, seed=5)
    c, _ = make(grower, count=20, seed=6)
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.bonds, b.bonds)
    assert a.n != c.n or not np.array_equal(a.pos, c.pos)


def test_a_used_pooled_grower_grows_what_it_grew_before(grower):
    """The pool hands the smallest grower that fits to every later ensemble of the process (its
    kernels compiled once, `grower_for`); what a grower grew before does not change what it grows
    (each load resets what the kernels read): an ensemble grown, then a larger one of other sizes,
    radii and law, then the first again gives the first's aggregates bit for bit."""
    from taichi_dem.generation.tunable import GrowthParams, grow_aggregates, grower_for

    rng = np.random.default_rng(4)
    sizes = np.array([9, 40, 17])
    radius = rng.uniform(2.0, 6.0, sizes.sum())
    assert grower_for(sizes.sum(), 18, 3) is grower_for(sizes.sum(), 18, 3)
    first = grow_aggregates(radius, sizes, 4, GrowthParams(seed=8))
    other = np.array([120, 3, 61, 33])
    grow_aggregates(rng.uniform(1.0, 9.0, other.sum()), other, 6, GrowthParams(fractal_dimension=2.1, seed=9))
    again = grow_aggregates(radius, sizes, 4, GrowthParams(seed=8))
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("cluster_size", [1, 2, 4, 8, 16])
def test_heterogeneous_coordination_matches_prediction(grower, cluster_size):
    snap, cfg = make(grower, count=250, cluster_size=cluster_size, components=2, fraction_a=0.5)
    measured = coordination(snap)["heterogeneous"]
    predicted = predicted_c_het(np.bincount(snap.aggregate), cluster_size, 0.5)
    assert measured == pytest.approx(predicted, rel=0.10)
    # component fraction within 4 standard errors (components are drawn per cluster)
    n_clusters = snap.cluster.max() + 1
    sizes = np.bincount(snap.cluster)
    sigma = 0.5 * np.sqrt((sizes**2).sum()) / sizes.sum()
    assert abs((snap.component == 0).mean() - 0.5) < 4 * sigma
    assert n_clusters == sum(-(-n // cluster_size) for n in np.bincount(snap.aggregate))


def test_c_het_falls_with_cluster_size():
    n = np.full(1000, 41)
    values = [predicted_c_het(n, k, 0.5) for k in (1, 2, 4, 8, 16)]
    assert all(x > y for x, y in zip(values, values[1:]))
    assert values[0] == pytest.approx(40 / 41)  # particle-level mixing: 4 x_A x_B (N-1)/N


def test_blend_gives_pure_aggregates(grower):
    snap, _ = make(grower, count=60, components=2, mixing="blend", fraction_a=0.3)
    frac = aggregate_table(snap)["fraction_a"]
    assert set(np.unique(frac)) <= {0.0, 1.0}
    assert coordination(snap)["heterogeneous"] == 0.0


def test_component_b_radius_distribution(grower):
    snap, _ = make(grower, count=40, components=2, cluster_size=3,
                   radius_b={"kind": "monodisperse", "value": "3 nm"})
    np.testing.assert_allclose(snap.radius[snap.component == 1], 3e-9)
    assert len(np.unique(snap.radius[snap.component == 0])) > 3


def test_unreachable_target_fails_clearly(grower):
    from taichi_dem.generation.tunable import GrowthError

    with pytest.raises(GrowthError, match="cannot be met"):
        make(grower, count=5, fractal_dimension=1.01, prefactor=1.3, max_restarts=2, max_rounds=4)


def test_config_checks():
    with pytest.raises(ConfigError, match="overlap_factor"):
        validate_config({"aggregates": {"overlap_factor": 1.02}})
    with pytest.raises(ConfigError, match="components = 2"):
        validate_config({"aggregates": {"radius_b": {"kind": "monodisperse", "value": "3 nm"}}})


def test_pairing_levels_join_every_aggregate_once():
    from taichi_dem.generation.tunable import pairing_levels, split_clusters

    clusters = [split_clusters(n, 6) for n in (13, 6, 41, 128, 7)]
    levels = pairing_levels(clusters)
    total = {a: len(c) for a, c in enumerate(clusters)}
    joins = {a: 0 for a in total}
    for lv in levels:
        for a in lv.agg:
            joins[int(a)] += 1
    assert joins == {a: n - 1 for a, n in total.items()}  # N_c - 1 joins per aggregate
    last = {int(a): int(sa + sb) for lv in levels for a, sa, sb in zip(lv.agg, lv.size_a, lv.size_b)}
    assert last == {a: int(c.sum()) for a, c in enumerate(clusters) if len(c) > 1}
    np.testing.assert_array_equal(split_clusters(41, 6), [6, 6, 6, 6, 6, 6, 5])

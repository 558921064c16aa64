"""Ballistic deposition: exact touch heights, no overlap, every aggregate supported, porosity."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from helpers import assert_plot
from taichi_dem.cli import main

PLACE = 1.0055


@pytest.fixture(scope="module")
def depositor(backend):
    from taichi_dem.generation.deposition import Depositor

    return Depositor(64, 100.0, 100.0, 6.0, PLACE, seed=1)


def test_sphere_lands_on_the_substrate(depositor):
    depositor.reset()
    depositor.deposit(np.zeros((1, 3)), np.array([5.0]), 0, at=(50.0, 50.0))
    np.testing.assert_allclose(depositor.positions()[0], [50.0, 50.0, 5.0])


def test_sphere_on_sphere_exact_touch_height(depositor):
    depositor.reset()
    depositor.deposit(np.zeros((1, 3)), np.array([5.0]), 0, at=(50.0, 50.0))
    depositor.deposit(np.zeros((1, 3)), np.array([3.0]), 1, at=(54.0, 51.0))
    s, rho2 = PLACE * 8.0, 4.0**2 + 1.0**2
    assert depositor.positions()[1, 2] == pytest.approx(5.0 + np.sqrt(s * s - rho2), rel=1e-12)


def test_touch_across_the_periodic_boundary(depositor):
    depositor.reset()
    depositor.deposit(np.zeros((1, 3)), np.array([5.0]), 0, at=(1.0, 50.0))
    depositor.deposit(np.zeros((1, 3)), np.array([5.0]), 1, at=(97.0, 50.0))  # 4 nm away through x = 0
    s = PLACE * 10.0
    assert depositor.positions()[1, 2] == pytest.approx(5.0 + np.sqrt(s * s - 16.0), rel=1e-12)


def test_miss_lands_on_the_substrate(depositor):
    depositor.reset()
    depositor.deposit(np.zeros((1, 3)), np.array([5.0]), 0, at=(20.0, 20.0))
    depositor.deposit(np.zeros((1, 3)), np.array([5.0]), 1, at=(40.0, 20.0))  # 20 nm apart: no touch
    assert depositor.positions()[1, 2] == pytest.approx(5.0)


@pytest.fixture(scope="module")
def film(backend, tmp_path_factory):
    from pathlib import Path

    from taichi_dem.snapshot import load_snapshot

    out = tmp_path_factory.mktemp("film") / "run"
    config = Path(__file__).parent.parent / "configs" / "film_small.toml"
    assert main(["run", str(config), "--out", str(out), "--set", "run.stages=['aggregates', 'film']"]) == 0
    import json

    return load_snapshot(out / "state_film.npz"), json.loads((out / "results.json").read_text())["film"], out


def _pairs(snap):
    box = snap.box
    p = np.column_stack([snap.pos[:, 0] % box[0], snap.pos[:, 1] % box[1], snap.pos[:, 2]])
    tree = cKDTree(p, boxsize=[box[0], box[1], 10 * box[2]])
    pairs = tree.query_pairs(2 * snap.radius.max() * 1.01, output_type="ndarray")
    d = p[pairs[:, 1]] - p[pairs[:, 0]]
    d[:, :2] -= box[:2] * np.round(d[:, :2] / box[:2])
    return pairs, np.linalg.norm(d, axis=1) / (snap.radius[pairs[:, 0]] + snap.radius[pairs[:, 1]])


def test_no_overlap_and_every_aggregate_supported(film):
    snap, _, _ = film
    pairs, ratio = _pairs(snap)
    assert ratio.min() >= 1.001 * (1 - 1e-9)
    assert (snap.pos[:, 2] - snap.radius).min() >= -1e-15  # nothing below the substrate
    touching = pairs[ratio < 1.01]
    a, b = snap.aggregate[touching[:, 0]], snap.aggregate[touching[:, 1]]
    supported = set(np.maximum(a, b)[a != b].tolist())  # touches an earlier aggregate
    on_substrate = set(snap.aggregate[np.abs(snap.pos[:, 2] - snap.radius) < 1e-12 * snap.radius].tolist())
    assert supported | on_substrate == set(range(snap.aggregate.max() + 1))
    assert 0 in on_substrate


def test_bridges_stay_inside_aggregates(film):
    snap, _, _ = film
    assert snap.n_bonds > 0
    assert np.all(snap.aggregate[snap.bonds[:, 0]] == snap.aggregate[snap.bonds[:, 1]])
    d = snap.pos[snap.bonds[:, 1]] - snap.pos[snap.bonds[:, 0]]
    d[:, :2] -= snap.box[:2] * np.round(d[:, :2] / snap.box[:2])
    assert np.all(np.linalg.norm(d, axis=1) < 1.01 * (snap.radius[snap.bonds[:, 0]] + snap.radius[snap.bonds[:, 1]]))


def test_porosity_in_the_ballistic_range(film):
    """The film stage's Monte Carlo porosity and its binomial error, against the analysis's grid
    porosity of the same slab (0.25 nm grid: its error is below 2e-4 here); the non-bonded
    coordination against the contacts counted here."""
    from taichi_dem.analysis.porosity import film_porosity

    snap, results, out = film
    phi, samples = results["porosity"], results["porosity_samples"]
    assert 0.90 <= phi <= 0.99
    assert results["porosity_error"] == pytest.approx(np.sqrt(phi * (1 - phi) / samples), rel=1e-12)
    grid = film_porosity(snap, h=0.25, height_quantile=0.99)
    assert grid.film_height * 1e-9 == pytest.approx(results["film_height_m"], rel=1e-12)
    assert abs(grid.porosity - phi) < 4 * results["porosity_error"] + 2e-4
    pairs, ratio = _pairs(snap)
    touching = pairs[ratio < 1.01]
    between = snap.aggregate[touching[:, 0]] != snap.aggregate[touching[:, 1]]
    assert between.sum() > 0
    assert results["coordination"]["non_bonded"] == pytest.approx(2 * between.sum() / snap.n, rel=1e-12)
    assert results["coordination"]["bonded"] == pytest.approx(2 * snap.n_bonds / snap.n, rel=1e-12)
    assert_plot(out / "plots" / "film_side_film.png", coloured=0.05)  # the particles


def test_monte_carlo_porosity_of_a_known_packing(backend):
    from taichi_dem.generation.deposition import monte_carlo_porosity

    # one sphere of radius 10 nm in a 40 x 40 x 40 slab: porosity 1 - (4/3 pi 1000) / 64000
    phi, err = monte_carlo_porosity(np.array([[20.0, 20.0, 20.0]]), np.array([10.0]), (40.0, 40.0), 40.0,
                                    400_000, seed=2)
    assert phi == pytest.approx(1 - 4 / 3 * np.pi * 1000 / 64000, abs=4 * err)


def test_same_seed_same_film(backend, tmp_path):
    from pathlib import Path

    from taichi_dem.snapshot import load_snapshot

    config = Path(__file__).parent.parent / "configs" / "film_small.toml"
    runs = []
    for name in ("a", "b"):
        assert main(["run", str(config), "--out", str(tmp_path / name), "--set", "aggregates.count=20",
                     "--set", "run.stages=['aggregates', 'film']"]) == 0
        runs.append(load_snapshot(tmp_path / name / "state_film.npz"))
    np.testing.assert_array_equal(runs[0].pos, runs[1].pos)


def test_max_height_stops_the_deposition(backend, tmp_path):
    import json
    from pathlib import Path

    from taichi_dem.snapshot import load_snapshot

    config = Path(__file__).parent.parent / "configs" / "film_small.toml"
    out = tmp_path / "capped"
    assert main(["run", str(config), "--out", str(out), "--set", "film.max_height=200 nm",
                 "--set", "run.stages=['aggregates', 'film']"]) == 0
    results = json.loads((out / "results.json").read_text())["film"]
    snap = load_snapshot(out / "state_film.npz")
    assert results["aggregates_left_out"] > 0 and results["aggregates"] + results["aggregates_left_out"] == 85
    # the last aggregate crossed 200 nm, the earlier ones did not stop the run
    assert (snap.pos[:, 2] + snap.radius).max() >= 200e-9
    assert snap.aggregate.max() + 1 == results["aggregates"]
    assert (snap.bonds < snap.n).all() and snap.n_bonds > 0


def test_grid_overflow_reallocates_without_changing_the_film(backend, caplog):
    """A tiny bucket grid overflows and is regrown (logged); the film is the one a roomy grid
    gives, particle for particle."""
    import logging

    from taichi_dem.generation.deposition import Depositor

    rng = np.random.default_rng(4)
    radii = rng.uniform(2.0, 5.0, 300)
    films = []
    for bucket, layers in ((2, 2), (64, 256)):
        dep = Depositor(300, 60.0, 60.0, 5.0, PLACE, seed=9, bucket=bucket, layers=layers)
        dep.reset()
        with caplog.at_level(logging.WARNING, logger="taichi_dem.generation.deposition"):
            for k, r in enumerate(radii):
                dep.deposit(np.zeros((1, 3)), np.array([r]), k)
        films.append((dep.positions(), dep.reallocations))
    assert films[0][1] >= 1 and films[1][1] == 0
    assert any("overflow" in rec.message for rec in caplog.records)
    np.testing.assert_array_equal(films[0][0], films[1][0])


def test_a_pooled_depositor_deposits_what_it_deposited_before(backend):
    """`deposit_film` takes the process's pooled depositor (`depositor_for`: box, cells, placement
    and seed are runtime values, the kernels compiled once); a film deposited, then another of
    another box, seed, placement and radii in the same depositor, then the first again gives the
    first film bit for bit; a film with more columns than a pooled grid gets a depositor that fits."""
    from taichi_dem.generation.deposition import deposit_film, depositor_for, grid_columns

    rng = np.random.default_rng(7)
    spheres = [(np.zeros((1, 3)), np.array([r])) for r in rng.uniform(2.0, 5.0, 150)]
    pairs = [(np.array([[-3.0, 0.0, 0.0], [3.0, 0.0, 0.0]]), np.array([3.0, 3.0])) for _ in range(40)]
    small = depositor_for(150, 60.0, 60.0, 5.0, PLACE, 3)
    assert depositor_for(150, 60.0, 60.0, 5.0, PLACE, 4) is small
    first = deposit_film(spheres, 60.0, 60.0, PLACE, 3)
    deposit_film(pairs, 50.0, 70.0, 1.02, 8)
    again = deposit_film(spheres, 60.0, 60.0, PLACE, 3)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    wide = depositor_for(150, 400.0, 60.0, 5.0, PLACE, 3)
    assert wide.fits(150, grid_columns(400.0, 60.0, 5.0, PLACE))


def test_aggregate_wider_than_the_box_is_refused():
    """A 12-sphere chain 60 nm long cannot sit in a 50 nm periodic box: it would overlap its own image."""
    from taichi_dem.generation.deposition import FilmWidthError, deposit_film

    chain = np.zeros((12, 3))
    chain[:, 0] = np.arange(12) * 5.0
    with pytest.raises(FilmWidthError, match=r"film.width = \[50 nm, 50 nm\]: aggregate 0 spans 60.0 nm"):
        deposit_film([(chain - chain.mean(0), np.full(12, 2.5))], 50.0, 50.0, 1.0055, 0)

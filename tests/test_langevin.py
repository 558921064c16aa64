"""Langevin deposition: the exact Ornstein-Uhlenbeck step, the ballistic limit, first-passage times
against their closed forms, hit and stick without overlap, determinism, the stage and its errors."""
import json
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from taichi_dem.cli import main

PLACE = 1.0055
KT = 1.380649e-23 * 293.15


def _chains(count: int, seed: int, longest: int = 24) -> list[tuple[np.ndarray, np.ndarray]]:
    """Random branched chains of touching spheres (radii 2-5 nm), about their centres, nm."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        m = int(rng.integers(1, longest))
        r = rng.uniform(2.0, 5.0, m)
        p = [np.zeros(3)]
        for i in range(1, m):
            j = int(rng.integers(0, i))
            d = rng.normal(size=3)
            p.append(p[j] + d / np.linalg.norm(d) * (r[i] + r[j]) * PLACE)
        p = np.array(p)
        out.append((p - p.mean(axis=0), r))
    return out


def _transport(pieces, drift: float, temperature: float = 293.15, mass_scale: float = 1.0, friction=None):
    from taichi_dem.generation.langevin import Transport

    k = len(pieces)
    mass = np.array([(4.0 / 3.0 * np.pi * (r * 1e-9) ** 3 * 4230.0).sum() for _, r in pieces]) * mass_scale
    radius = np.array([(np.linalg.norm(p, axis=1) + r).max() for p, r in pieces]) * 1e-9
    return Transport(friction=np.full(k, 1e-13) if friction is None else friction, mass=mass,
                     inertia=mass * radius**2 * 0.4, radius=radius, drift=np.full(k, drift), temperature=temperature)


@pytest.mark.parametrize("h", [1e-6, 1e-3, 0.049, 0.051, 1.0, 30.0, 1e4])
def test_exact_step_keeps_the_stationary_velocity_and_gives_the_msd(h):
    """w stays N(0, s^2); the displacement over one step has the closed-form mean square
    2 s^2 (h - 1 + e^-h) (sampled with the coefficients: 400,000 draws, 1 % for 4 sigma)."""
    from taichi_dem.generation.langevin import mean_square_step, ou_coefficients

    e, a, b1, b2 = (float(v) for v in ou_coefficients(np.array(1.0), np.array(1.0), np.array(h)))
    assert b1**2 + b2**2 == pytest.approx(1.0 - math.exp(-2 * h), rel=1e-9)
    rng = np.random.default_rng(5)
    w = rng.normal(size=400_000)
    xi1, xi2 = rng.normal(size=(2, w.size))
    dx = (1.0 - e) * w + a * xi1
    w1 = e * w + b1 * xi1 + b2 * xi2
    assert np.var(w1) == pytest.approx(1.0, rel=0.01)
    msd = float(mean_square_step(np.array(1.0), np.array(1.0), np.array(h)))
    assert np.mean(dx**2) == pytest.approx(msd, rel=0.01)
    assert msd == pytest.approx(2.0 * (h - 1.0 + math.exp(-h)), rel=1e-6 if h > 1e-3 else 1e-3)


def test_small_step_series_joins_the_closed_form():
    from taichi_dem.generation.langevin import _g

    h = np.array([0.0499999, 0.0500001])
    closed = 2 * h - 3 + 4 * np.exp(-h) - np.exp(-2 * h)
    np.testing.assert_allclose(_g(h), closed, rtol=1e-8)
    assert _g(np.array([1e-7]))[0] == pytest.approx(2 / 3 * 1e-21, rel=1e-6)


def test_no_temperature_and_one_at_a_time_is_the_ballistic_film(backend):
    """At T = 0 the aggregates fall straight down with the ballistic depositor's draws: the same
    film to 1e-9 nm."""
    from taichi_dem.generation.deposition import deposit_film
    from taichi_dem.generation.langevin import deposit_langevin

    pieces = _chains(40, 1)
    pos_b, r_b, used = deposit_film(pieces, 120.0, 120.0, PLACE, 7)
    pos_l, r_l, arrivals = deposit_langevin(pieces, _transport(pieces, 1.0, temperature=0.0), 120.0, 120.0,
                                            PLACE, 7, batch=1)
    assert used == 40 and list(arrivals.order) == list(range(40))
    np.testing.assert_array_equal(r_l, r_b)
    np.testing.assert_allclose(pos_l, pos_b, atol=1e-9)


def _spheres(count: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.zeros((1, 3)), np.array([3.0]))] * count


@pytest.mark.parametrize("drift", [pytest.param(0.0, marks=pytest.mark.slow), 3.0])
def test_first_passage_time_of_spheres(backend, drift):
    """Overdamped spheres (relaxation length 0.09 nm) from a reflecting plane at their launch height,
    L above the touch of the substrate: mean flight time L^2 / (2D) without drift,
    L / v - D / v^2 (1 - e^(-v L / D)) with it (v L / D = 3 at L = 60 nm); 1,500 spheres in a wide box,
    each its own L (the plane rises when one lands on another), within 3 standard errors + 2 % (the
    discrete steps miss crossings within a step: +0.8 % at 0.25 radii)."""
    from taichi_dem.generation.langevin import deposit_langevin

    pieces = _spheres(1500)
    friction = np.full(1500, 5e-14)
    d = KT / 5e-14
    gap = 60.0  # nm: the lowest point starts 60 nm above the film's top
    v = drift * d / (gap * 1e-9)
    tr = _transport(pieces, v, mass_scale=1e-5, friction=friction)
    _, _, arrivals = deposit_langevin(pieces, tr, 4000.0, 4000.0, PLACE, 3, batch=64, gap_nm=gap)
    length = (arrivals.launch_z - 3.0) * 1e-9  # the centre touches the substrate at z = R = 3 nm
    assert length.min() >= gap * 1e-9
    expected = length**2 / (2 * d) if drift == 0 else length / v - d / v**2 * (1 - np.exp(-v * length / d))
    ratio = arrivals.time / expected
    se = ratio.std(ddof=1) / math.sqrt(len(ratio))
    assert abs(ratio.mean() - 1.0) < 3 * se + 0.02, (ratio.mean(), se)
    assert arrivals.relaunches.sum() <= 5  # one landing on another in flight starts again


@pytest.fixture(scope="module")
def diffusive_film(backend):
    from taichi_dem.generation.langevin import deposit_langevin

    pieces = _chains(120, 2)
    tr = _transport(pieces, 0.3)
    first = deposit_langevin(pieces, tr, 150.0, 150.0, PLACE, 11, batch=6)
    return pieces, first, deposit_langevin(pieces, tr, 150.0, 150.0, PLACE, 11, batch=6)


def test_langevin_film_touches_and_never_overlaps(diffusive_film):
    """Every pair of particles of different aggregates is at least the placement distance apart
    (periodic in x, y); every aggregate touches the substrate or an aggregate that arrived before it."""
    pieces, (pos, radius, arrivals), _ = diffusive_film
    agg = np.repeat(arrivals.order, [len(pieces[k][1]) for k in arrivals.order])
    rank = np.empty(len(pieces), int)
    rank[arrivals.order] = np.arange(len(pieces))
    wrapped = np.column_stack([pos[:, 0] % 150.0, pos[:, 1] % 150.0, pos[:, 2]])
    tree = cKDTree(wrapped, boxsize=[150.0, 150.0, 1e9])
    pairs = tree.query_pairs(2 * PLACE * radius.max() * 1.001, output_type="ndarray")
    pairs = pairs[agg[pairs[:, 0]] != agg[pairs[:, 1]]]
    sep = wrapped[pairs[:, 0]] - wrapped[pairs[:, 1]]
    sep[:, :2] -= 150.0 * np.round(sep[:, :2] / 150.0)
    d = np.linalg.norm(sep, axis=1)
    s = PLACE * radius[pairs].sum(axis=1)
    assert (d >= s * (1 - 1e-9)).all()
    touching = d <= s * (1 + 1e-6)
    supported = set(agg[np.flatnonzero(pos[:, 2] <= radius * (1 + 1e-9))])
    later = np.where(rank[agg[pairs[:, 0]]] > rank[agg[pairs[:, 1]]], pairs[:, 0], pairs[:, 1])
    supported |= set(agg[later[touching]])
    assert supported == set(range(len(pieces)))
    assert arrivals.steps.min() > 0 and arrivals.time.min() > 0


def test_langevin_film_is_deterministic(diffusive_film):
    _, (pos1, _, a1), (pos2, _, a2) = diffusive_film
    np.testing.assert_array_equal(a1.order, a2.order)
    np.testing.assert_array_equal(pos1, pos2)
    assert a1.batch == 6


def test_an_aggregate_that_never_arrives_is_an_error(backend):
    from taichi_dem.generation.langevin import LostAggregateError, deposit_langevin

    pieces = _spheres(2)
    with pytest.raises(LostAggregateError, match="film.langevin.max_steps = 50"):
        deposit_langevin(pieces, _transport(pieces, 1e-6), 100.0, 100.0, PLACE, 1, gap_nm=1000.0, max_steps=50)


FILM = """
[run]
name = "lv"
seed = 4
stages = ["aggregates", "film"]
[aggregates]
count = 30
[film]
width = ["200 nm", "200 nm"]
porosity_samples = 100000
transport = "{transport}"
[film.langevin]
peclet = {peclet}
"""


def _film(tmp_path, transport: str, peclet: float) -> dict:
    path = tmp_path / f"{transport}_{peclet:g}.toml"
    path.write_text(FILM.format(transport=transport, peclet=peclet))
    out = tmp_path / f"out_{transport}_{peclet:g}"
    assert main(["run", str(path), "--out", str(out)]) == 0
    results = json.loads((out / "results.json").read_text())
    return (results["stages"] if "stages" in results else results)["film"], out


def test_high_peclet_gives_the_ballistic_porosity(backend, tmp_path):
    """The stage end to end: Pe = 1e6 reproduces the ballistic film's porosity within its Monte-Carlo
    error; film_transport.csv reports every aggregate's Pe, their median the one asked for."""
    ballistic, _ = _film(tmp_path, "ballistic", 1.0)
    fast, out = _film(tmp_path, "langevin", 1e6)
    assert abs(fast["porosity"] - ballistic["porosity"]) < 2 * math.hypot(ballistic["porosity_error"],
                                                                           fast["porosity_error"])
    import csv
    rows = list(csv.DictReader(open(out / "film_transport.csv")))
    assert len(rows) == 30 and fast["transport"]["peclet"]["median"] == pytest.approx(1e6)
    assert np.median([float(r["peclet"]) for r in rows]) == pytest.approx(1e6)
    assert all(int(r["arrival"]) >= 0 for r in rows) and fast["transport"]["relaunches"] == 0


@pytest.mark.slow
def test_low_peclet_gives_a_more_open_film(backend, tmp_path):
    """Diffusive arrival (Pe = 0.01) catches aggregates on the film's branches: a more open film than
    the ballistic one (by more than 5 combined Monte-Carlo errors)."""
    ballistic, _ = _film(tmp_path, "ballistic", 1.0)
    slow, _ = _film(tmp_path, "langevin", 0.01)
    assert slow["porosity"] > ballistic["porosity"] + 5 * math.hypot(ballistic["porosity_error"],
                                                                      slow["porosity_error"])
    assert slow["film_height_m"] > ballistic["film_height_m"]


def test_langevin_without_a_drift_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(FILM.format(transport="langevin", peclet=1).replace("peclet = 1\n", ""))
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) != 0
    assert "needs exactly one drift in [film.langevin]" in capsys.readouterr().err


def test_an_aggregate_found_inside_the_film_is_launched_again(backend):
    """Between launches an aggregate can stick where another is flying: the flying one, found inside
    it, is marked for a fresh launch (not probed for ever)."""
    from taichi_dem.generation.langevin import FLYING, IDLE, INSIDE, LangevinDepositor, bounding_radii, step_table

    pieces = _spheres(2)
    table, scales = step_table(_transport(pieces, 1.0), np.zeros(2), 0.75)
    dep = LangevinDepositor(pieces, bounding_radii(pieces), table, scales, 100.0, 100.0, PLACE, 1, 2, 20.0, 0.75)
    dep.reset()
    dep.status.fill(IDLE)
    dep._launch(0, 0, 0)
    dep._launch(1, 1, 0)
    dep.com[1] = [50.0, 50.0, 3.0]
    dep._stick(1, 0, dep.count, dep.items)  # aggregate 1 sticks on the substrate at (50, 50)
    dep.n = 1
    dep.status[1] = IDLE
    dep.com[0] = [51.0, 50.0, 4.0]  # aggregate 0 is inside it
    assert dep.status[0] == FLYING
    dep._fly(10, 1000, dep.count, dep.items)
    assert dep.status[0] == INSIDE and dep.steps[0] == 0

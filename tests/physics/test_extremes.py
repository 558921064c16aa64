"""Stability at the extremes (docs/time_step.md, "Extremes"): the time step around its limit, the
smallest particle with the largest, the lowest and highest humidity, no bridge left, one and zero
particles, a pair across the periodic boundary, a plate touching the film at the start. Each
runs with bounded energy and no NaN, or stops with a message saying what to change. Energies are
those of `verify.released_cluster_energy`: a free cluster of 1.5, 4.5 and 11.5 nm particles
released off equilibrium, undamped, whose exact dynamics conserve kinetic + pair potential energy.
Kernel units (nm, ps, ag)."""
import logging

import numpy as np
import pytest

from tolerance import EXACT, per_precision
from dem_helpers import ELASTIC, make_sim, positions
from taichi_dem.verify import released_cluster_energy


def _error(safety: float, time_ps: float = 100.0, **contact) -> float:
    """Largest |E(t) - E(0)| of the released cluster, as a fraction of its binding energy."""
    run = released_cluster_energy(safety, time_ps, **contact)
    return float(np.abs(run["energy"]).max() / run["binding"])


@pytest.mark.skipif(not EXACT, reason="the order shows above f32's round-off only in f64")
def test_dry_cluster_energy_error_falls_as_dt_squared(backend):
    """Dry (no menisci, whose rupture is a jump): halving dt divides the error by 4 (measured 4.06,
    4.1); before the solvation cutoff the cut at the short dry reach left an error that did not
    shrink with dt."""
    coarse, fine = (_error(s, capillary=False, relative_humidity=0.0) for s in (0.1, 0.05))
    assert coarse / fine == pytest.approx(4.0, rel=0.15)
    assert fine < 1e-3


@pytest.mark.parametrize("humidity", [0.05, 0.95])
def test_lowest_and_highest_humidity_conserve_energy(backend, humidity):
    """At the default safety 0.05 the cluster keeps its energy to 1e-3 of its binding (menisci
    form and rupture, jumps of the capillary force, so the error is not of second order)."""
    assert _error(0.05, relative_humidity=humidity) < 1e-3


def test_time_step_at_0_9_and_1_1_of_its_limit(backend, caplog):
    """0.9 x the limit (dem.max_safety x the stiffest period) runs; 1.1 x is refused naming the
    key, or, with allow_unstable_time_step, runs with a warning stating the ratio and stays bounded."""
    from taichi_dem.config import ContactSection, DemSection
    from taichi_dem.model import ContactModel
    from taichi_dem.time_step import UnstableTimeStepError, time_step_for

    radii = np.array([1.5, 11.5])
    model = ContactModel.from_config(ContactSection(), radii)
    limit = DemSection().max_safety * time_step_for(model, radii, DemSection()).period * 1e-12  # s
    assert time_step_for(model, radii, DemSection(time_step=0.9 * limit)).dt == pytest.approx(0.9 * limit * 1e12)
    with pytest.raises(UnstableTimeStepError, match=r"dem.time_step = .* above the stable limit"):
        time_step_for(model, radii, DemSection(time_step=1.1 * limit))
    with caplog.at_level(logging.WARNING):
        time_step_for(model, radii, DemSection(time_step=1.1 * limit, allow_unstable_time_step=True))
    assert "1.1 x the stable limit" in caplog.text
    safety = DemSection().max_safety
    below, above = _error(0.9 * safety), _error(1.1 * safety)
    assert below < 1e-3 and above < 2.0 * below


def test_smallest_with_largest_particle_settle_at_the_nominal_distance(backend):
    """1.5 nm against 11.5 nm (mass ratio 450), released 0.3 nm apart: at rest at R_i + R_j."""
    sim, _ = make_sim([[50.0, 50.0, 50.0], [50.0 + 13.3, 50.0, 50.0]], [1.5, 11.5])
    sim.run(6000)
    gap = np.linalg.norm(np.diff(positions(sim), axis=0)) - 13.0
    assert abs(gap) < 0.005 and sim.kinetic_energy() < per_precision(f64=1e-12, mixed=1e-8, f32=1e-8)


def test_every_bridge_broken_is_the_single_mode(backend):
    """Bridges mode with all bonds broken steps as the single mode, to round-off (the two kernel
    variants compile to different instruction sequences: 7e-15 nm apart after 500 steps)."""
    from taichi_dem.dem import Simulation

    rng = np.random.default_rng(3)
    pos = [[40.0, 50, 50], [45.05, 50, 50], [50.1, 50, 50], [50.1, 55.15, 50]]
    runs = []
    for mode in ("bridges", "single"):
        sim, step = make_sim(pos, [2.5] * 4, vel=rng.normal(0, 1e-3, (4, 3)), bonds=[[0, 1], [1, 2], [2, 3]])
        rng = np.random.default_rng(3)
        data = sim.bonds.data.to_numpy()
        data["intact"][:] = 0
        sim.bonds.data.from_numpy(data)
        sim = Simulation(sim.state, sim.model, step.dt, substrate=False, bonds=sim.bonds, bridges=sim.bridges,
                         mode=mode)
        sim.run(500)
        runs.append(positions(sim))
    assert np.abs(runs[0] - np.asarray(pos)).max() > 1e-3
    assert np.abs(runs[0] - runs[1]).max() < per_precision(f64=1e-12, mixed=1e-5, f32=1e-5)


def test_a_pair_across_the_periodic_boundary_moves_as_one_inside(backend):
    """The same shaken pair straddling x = 0 and in the middle of the box: the same motion."""
    vel = [[2e-3, 1e-3, 0], [-1e-3, 0, 5e-4]]
    moved = []
    for x0 in (-2.6, 47.4):  # the first pair's centres at 97.4 and 2.7 nm (wrapped)
        start = np.array([[x0 % 100.0, 50.0, 50.0], [x0 + 5.3, 50.0, 50.0]])
        sim, _ = make_sim(start, [2.5, 2.7], vel=vel, omega=[[0, 0, 1e-3], [0, 1e-3, 0]])
        sim.run(2000)
        d = positions(sim)[1] - positions(sim)[0]
        moved.append(d - np.round(d / 100.0) * 100.0)
    assert np.linalg.norm(moved[0]) < 6.0  # still a touching pair, seen through the boundary
    assert np.abs(moved[0] - moved[1]).max() < per_precision(f64=1e-9, mixed=1e-4, f32=1e-4)


def test_one_particle_and_zero_particles(backend):
    """One particle settles on the substrate; an empty state steps without NaN."""
    from taichi_dem.config import ContactSection
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.model import ContactModel
    from taichi_dem.snapshot import Snapshot

    sim, _ = make_sim([[50.0, 50.0, 11.8]], [11.5], substrate=True)
    sim.run(4000)
    assert abs(positions(sim)[0, 2] - 11.5) < 0.005
    model = ContactModel.from_config(ContactSection(), np.array([2.5]))
    empty = Snapshot(pos=np.zeros((0, 3)), radius=np.zeros(0), box=np.full(3, 100e-9))
    sim = Simulation(dem_state(empty, model, 64), model, 0.01)
    sim.run(10)
    assert sim.kinetic_energy() == 0.0 and sim.steps == 10


def test_a_plate_touching_the_film_at_the_start(backend):
    """A plate at the nominal distance from the top of a sphere on the substrate holds it at rest;
    a plate into its core is refused at set-up, naming the plate."""
    from taichi_dem.dem import OverlapError, Simulation
    from taichi_dem.physics.walls import Plate

    sim, step = make_sim([[50.0, 50.0, 3.0]], [3.0], substrate=True)
    held = Simulation(sim.state, sim.model, step.dt, substrate=True, plate=Plate(z=6.0, v=0.0))
    held.run(2000)
    assert abs(positions(held)[0, 2] - 3.0) < 1e-3 and np.isfinite(held.kinetic_energy())
    with pytest.raises(OverlapError, match="particle 0 .* and the plate overlap"):
        Simulation(sim.state, sim.model, step.dt, substrate=True, plate=Plate(z=5.2, v=0.0))


def test_elastic_pair_beyond_the_verlet_limit_is_stopped(backend):
    """dt omega > 2 (safety 0.5 of the stiffest period: unstable for velocity Verlet) on a
    colliding elastic pair: the run stops with an InstabilityError, never a silent answer."""
    from taichi_dem.dem import InstabilityError

    sim, step = make_sim([[50.0, 50.0, 50.0], [55.2, 50.0, 50.0]], [2.5, 2.5], vel=[[0.05, 0, 0], [-0.05, 0, 0]],
                         **ELASTIC)
    unstable, _ = make_sim([[50.0, 50.0, 50.0], [55.2, 50.0, 50.0]], [2.5, 2.5], vel=[[0.05, 0, 0], [-0.05, 0, 0]],
                           dt=0.5 * step.period, **ELASTIC)
    with pytest.raises(InstabilityError):
        unstable.run(400)


F32_WALL = """
import numpy as np, sys
from taichi_dem.backend import init_backend
init_backend("cpu", sys.argv[1], 1)
from taichi_dem.config import ContactSection
from taichi_dem.model import ContactModel
from taichi_dem.time_step import normal_forces
model = ContactModel.from_config(ContactSection(), np.array([1.5, 11.5]))
gaps = np.linspace(-0.5, 1.7, 400)
np.save(sys.argv[2], normal_forces(model, np.array([11.5, 1.5, 11.5]), np.array([0.0, 11.5, 11.5]), gaps, model.terms))
"""


@pytest.mark.parametrize("precision", ["f32", "mixed"])
def test_the_largest_particle_on_a_wall_in_single_precision(tmp_path, precision):
    """The wall contact of an 11.5 nm particle reads the capillary table's last radius node; in
    f32 the index bound nr - 1.000001 rounded to nr - 1 and read beyond the table (NaN forces,
    a crash in the time step). Its forces agree with f64 (each precision in a process of its own)."""
    import subprocess
    import sys

    out = {}
    for p in ("f64", precision):
        subprocess.run([sys.executable, "-c", F32_WALL, p, str(tmp_path / f"{p}.npy")], check=True, timeout=300,
                       capture_output=True)
        out[p] = np.load(tmp_path / f"{p}.npy")
    assert np.isfinite(out[precision]).all()
    scale = np.abs(out["f64"]).max(axis=1, keepdims=True)
    assert np.abs(out[precision] - out["f64"]).max() < 1e-4 * scale.max()

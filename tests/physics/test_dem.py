"""Physical oracles of the non-bonded DEM (kernel units: nm, ps, ag; 1 nm/ps = 1000 m/s)."""
import math

import numpy as np
import pytest
from scipy.special import beta as beta_fn

from dem_helpers import ELASTIC, make_sim, normal_forces, positions
from taichi_dem.state import FLAG_DRIVEN, FLAG_FROZEN
from tolerance import per_precision

C = 50.0  # centre of the test box (nm)
ROUND_OFF = per_precision(f64=1e-12, mixed=1e-5, f32=1e-5)  # sums of forces against their size


def test_pair_settles_at_nominal_distance(backend):
    """Released at a 0.3 nm gap, equal and unequal pairs come to rest at R_i + R_j within 0.005 nm."""
    for r1, r2 in ((2.5, 2.5), (1.5, 6.0)):
        sim, _ = make_sim([[C, C, C], [C + r1 + r2 + 0.3, C, C]], [r1, r2])
        sim.run(3000)
        p = positions(sim)
        assert abs(np.linalg.norm(p[1] - p[0]) - (r1 + r2)) < 0.005
        assert sim.kinetic_energy() < per_precision(f64=1e-12, mixed=1e-8, f32=1e-8)


def test_sphere_settles_on_substrate(backend):
    sim, _ = make_sim([[C, C, 3.2]], [3.0], substrate=True)
    sim.run(3000)
    assert abs(positions(sim)[0, 2] - 3.0) < 0.005


def test_quasi_static_pull_off_equals_table(backend):
    """Pulling one of a resting pair away at 0.2 m/s: the largest attraction is the minimum of the
    tabulated pair force within 2 %."""
    v = 2e-4
    sim, _ = make_sim([[C, C, C], [C + 5.0, C, C]], [2.5, 2.5], vel=[[0, 0, 0], [v, 0, 0]],
                      flags=[FLAG_FROZEN, FLAG_DRIVEN], damping=False)
    pull = []
    for _ in range(int(0.4 / (v * sim.dt))):
        sim.run(1, check=False)
        pull.append(float(sim.force[1][0]))
    gaps = np.linspace(-0.1, 1.2, 26001)
    table = normal_forces(sim.model, 2.5, 2.5, gaps, sim.model.terms)[0]
    assert -min(pull) == pytest.approx(-table.min(), rel=0.02)
    assert -table.min() * 1e3 > 1.5  # nN: a real pull-off, not a vanishing force


def test_hertz_collision_conserves_energy_and_lasts_the_hertz_time(backend):
    """Elastic head-on collision: kinetic energy back to 1e-6 and contact time within 1 % of
    t_c = 2 delta_max / v ∫0^1 (1 - x^2.5)^-1/2 dx, delta_max = (5 m* v^2 / (4 K))^0.4."""
    v0 = 1e-3  # each particle, nm/ps (1 m/s)
    gap = 0.15 + 0.002  # nominal gap: DEM spheres 0.002 nm apart
    probe, _ = make_sim([[C, C, C], [C + 5 + gap, C, C]], [2.5, 2.5], **ELASTIC)
    k = normal_forces(probe.model, 2.5, 2.5, [0.15 - 0.1], 0)[0, 0] / 0.1**1.5  # F = K delta^1.5
    m_star = 0.5 * float(probe.state.mass[0])
    v = 2 * v0
    delta_max = (5 * m_star * v**2 / (4 * k)) ** 0.4
    t_c = 2 * delta_max / v * beta_fn(0.4, 0.5) / 2.5
    dt = t_c / 1000
    sim, _ = make_sim([[C, C, C], [C + 5 + gap, C, C]], [2.5, 2.5], vel=[[v0, 0, 0], [-v0, 0, 0]], dt=dt, **ELASTIC)
    e0 = sim.kinetic_energy()
    in_contact = 0
    for _ in range(1500):
        sim.run(1, check=False)
        p = positions(sim)
        in_contact += np.linalg.norm(p[1] - p[0]) < 5.15
    assert in_contact * dt == pytest.approx(t_c, rel=0.01)
    assert sim.kinetic_energy() == pytest.approx(e0, rel=per_precision(f64=1e-6, mixed=1e-3, f32=1e-3))
    vel = sim.state.vel.to_numpy()[:2]
    assert vel[0, 0] == pytest.approx(-v0, rel=1e-5) and vel[1, 0] == pytest.approx(v0, rel=1e-5)


def test_sliding_gives_a_sawtooth_of_the_slip_length(backend):
    """One particle spinning against a fixed one at constant normal distance: the tangential force
    is a saw-tooth, peak tau_s A_c, period lambda_t = 0.5 nm of slip."""
    w = 0.002  # 1/ps; contact-point slip speed a w = 5e-3 nm/ps
    sim, _ = make_sim([[C, C, C], [C + 5.0, C, C]], [2.5, 2.5], omega=[[0, 0, 0], [0, w, 0]],
                      flags=[FLAG_FROZEN, FLAG_DRIVEN], rolling=False)
    force = []
    for _ in range(int(3.6 * 0.5 / (2.5 * w * sim.dt))):  # 3.6 slip lengths
        sim.run(1, check=False)
        force.append(float(sim.force[1][2]))
    f = np.abs(np.array(force))
    r_dem = 2.575
    area = math.pi * (r_dem**2 - 2.5**2)
    peak = sim.model.pair()["shear_strength"] * area
    assert f.max() == pytest.approx(peak, rel=0.005)
    resets = np.flatnonzero(f[1:] < 0.1 * f[:-1]) + 1
    assert len(resets) >= 3
    slip_per_step = 2.5 * w * sim.dt
    period = np.diff(resets) * slip_per_step
    assert period == pytest.approx(0.5, abs=2 * slip_per_step)
    ramp = f[resets[0] + 1: resets[1] - 1]
    assert np.all(np.diff(ramp) > 0)  # a spring between the slips


def test_rolling_torque_opposes_the_rolling_rotation(backend):
    """Rolling a driven particle on a fixed one: the rolling spring k_t R*^2 winds up by w dt per
    step against its spin, until it reaches tau_r A_c R*, where it stays (plastic rolling)."""
    w = 0.01
    sim, _ = make_sim([[C, C, C], [C + 5.0, C, C]], [2.5, 2.5], omega=[[0, 0, 0], [0, w, 0]],
                      flags=[FLAG_FROZEN, FLAG_DRIVEN], tangential=False)
    r_dem = 2.575
    area = math.pi * (r_dem**2 - 2.5**2)
    cap = sim.model.pair()["rolling_strength"] * area * r_dem / 2
    k_r = sim.model.pair()["shear_strength"] * area / sim.model.pair()["slip_length"] * (r_dem / 2) ** 2
    sim.run(1)
    torque = sim.torque.to_numpy()[1]
    assert torque[1] == pytest.approx(-k_r * w * sim.dt, rel=1e-6)
    assert abs(torque[0]) + abs(torque[2]) < 1e-9 * cap
    sim.run(int(1.5 * cap / k_r / (w * sim.dt)))
    torque = sim.torque.to_numpy()[1]
    assert torque[1] == pytest.approx(-cap, rel=1e-9)


def _lattice(n=4, spacing=5.05, seed=0):
    rng = np.random.default_rng(seed)
    g = np.arange(n) * spacing + 1.0
    pos = np.stack(np.meshgrid(g, g, g + 30.0, indexing="ij"), -1).reshape(-1, 3)
    pos += rng.uniform(-0.05, 0.05, pos.shape)
    radii = rng.uniform(2.3, 2.7, len(pos))
    vel = rng.normal(0, 2e-3, pos.shape)
    omega = rng.normal(0, 1e-3, pos.shape)
    return pos, radii, vel, omega, (n * spacing, n * spacing, 100.0)


def test_newtons_third_law_and_momentum_in_a_periodic_box(backend):
    pos, radii, vel, omega, box = _lattice()
    sim, _ = make_sim(pos, radii, box, vel=vel, omega=omega)
    mass = sim.state.mass.to_numpy()[: len(pos)]
    p0 = (mass[:, None] * sim.state.vel.to_numpy()[: len(pos)]).sum(0)
    sim.run(300)
    f = sim.force.to_numpy()[: len(pos)]
    assert np.abs(f.sum(0)).max() < ROUND_OFF * np.abs(f).sum()
    assert np.abs(f).max() > 0
    p1 = (mass[:, None] * sim.state.vel.to_numpy()[: len(pos)]).sum(0)
    assert np.abs(p1 - p0).max() < ROUND_OFF * (mass[:, None] * np.abs(vel)).sum()


def test_same_input_same_result(backend):
    pos, radii, vel, omega, box = _lattice(seed=1)
    runs = []
    for _ in range(2):
        sim, _ = make_sim(pos, radii, box, vel=vel, omega=omega)
        sim.run(200)
        runs.append((positions(sim), sim.state.omega.to_numpy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_history_survives_a_rebuild(backend):
    """The tangential displacement of a sliding contact is the same before and after a neighbour
    rebuild (matched by the particle pair, not the list slot)."""
    sim, _ = make_sim([[C, C, C], [C + 5.0, C, C], [C - 20, C, C], [C - 15.0, C, C]], [2.5] * 4,
                      omega=[[0, 0, 0], [0, 0.001, 0], [0, 0, 0], [0, 0.001, 0]],
                      flags=[FLAG_FROZEN, FLAG_DRIVEN, FLAG_FROZEN, FLAG_DRIVEN])
    sim.run(50)
    before = sim.history.xi.to_numpy()[: sim.nlist.n_pairs]
    pairs_before = sim.nlist.pairs_numpy()
    sim.rebuild()
    after = sim.history.xi.to_numpy()[: sim.nlist.n_pairs]
    assert np.array_equal(pairs_before, sim.nlist.pairs_numpy())
    assert np.array_equal(before, after) and np.abs(after).max() > 0


def test_time_step_above_the_limit_is_refused(backend):
    from taichi_dem.config import ContactSection, DemSection
    from taichi_dem.time_step import time_step_for
    from taichi_dem.time_step import UnstableTimeStepError
    from taichi_dem.model import ContactModel

    model = ContactModel.from_config(ContactSection(), np.array([2.5]))
    auto = time_step_for(model, np.array([2.5]), DemSection())
    assert auto.safety == pytest.approx(0.05)
    assert 1.0 < auto.period < 20.0  # ps: contact oscillator of a 5 nm pair
    too_big = 0.3 * auto.period * 1e-12
    with pytest.raises(UnstableTimeStepError, match="dem.time_step"):
        time_step_for(model, np.array([2.5]), DemSection(time_step=too_big))
    forced = time_step_for(model, np.array([2.5]), DemSection(time_step=too_big, allow_unstable_time_step=True))
    assert forced.dt == pytest.approx(0.3 * auto.period)


def test_nan_stops_the_run_naming_the_particle(backend):
    from taichi_dem.dem import InstabilityError

    pos, radii, vel, omega, box = _lattice()
    sim, _ = make_sim(pos, radii, box, vel=vel, omega=omega)
    v = sim.state.vel.to_numpy()
    v[5, 0] = np.nan
    sim.state.vel.from_numpy(v)
    with pytest.raises(InstabilityError, match="particle 5 .*NaN"):
        sim.run(10)


def test_run_away_overlap_stops_the_run(backend):
    from taichi_dem.dem import InstabilityError

    sim, _ = make_sim([[C, C, C], [C + 5.0, C, C]], [2.5, 2.5], vel=[[0.5, 0, 0], [-0.5, 0, 0]], **ELASTIC)
    with pytest.raises(InstabilityError, match="overlap"):
        sim.run(200)


def test_particle_leaving_the_box_stops_the_run(backend):
    from taichi_dem.dem import InstabilityError

    sim, _ = make_sim([[C, C, 99.0]], [2.5], vel=[[0, 0, 0.5]])
    with pytest.raises(InstabilityError, match="particle 0 left the box"):
        sim.run(20)


def test_plate_squeezes_a_sphere_onto_the_substrate(backend):
    """A plate lowered onto a sphere on the substrate: the particle pushes the plate up as hard as
    it pushes the substrate down once it is squeezed quasi-statically."""
    from taichi_dem.physics.walls import Plate

    from taichi_dem.dem import Simulation

    # solvation off: its oscillation makes the wall force non-monotonic in the gap, so equal and
    # opposite wall forces hold the sphere at more than one height (f32 found one 0.06 nm low)
    sim, step = make_sim([[C, C, 3.0]], [3.0], substrate=True, solvation=False)
    plate = Plate(z=6.6, v=-2e-4)  # 0.2 m/s down; touches (DEM overlap) below 6.15 nm
    sim = Simulation(sim.state, sim.model, step.dt, substrate=True, plate=plate)
    sim.run(int(0.8 / (2e-4 * step.dt)))  # to 5.8 nm: both contacts 0.1 nm past the rest distance
    substrate, on_plate = sim.wall_forces()
    assert plate.force == on_plate and on_plate > 0.5e-3  # kernel force units: more than 0.5 nN of repulsion
    assert substrate == pytest.approx(-on_plate, rel=0.02)
    assert plate.z == pytest.approx(6.6 - 0.8, abs=1e-3)
    assert positions(sim)[0, 2] == pytest.approx(2.9, abs=0.01)  # midway


def test_tangential_history_turns_with_the_contact_plane(backend):
    """rotate_into_plane keeps the length of the history and makes it normal to the new contact normal."""
    import taichi as ti

    from taichi_dem.physics.geometry import rotate_into_plane

    @ti.kernel
    def turned(xi: ti.types.vector(3, ti.f64), n: ti.types.vector(3, ti.f64)) -> ti.types.vector(3, ti.f64):
        return rotate_into_plane(xi, n)

    n = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    out = turned([0.0, 0.0, 0.3], n.tolist()).to_numpy()
    assert np.linalg.norm(out) == pytest.approx(0.3)
    assert abs(out @ n) < 1e-12 and out[2] > 0


def test_overlapping_cores_at_set_up_are_refused_naming_the_pair(backend):
    from taichi_dem.dem import OverlapError

    pos = [[C, C, C], [C + 6.0, C, C], [C + 11.0 - 0.8, C, C]]  # 1 and 2 overlap by 0.8 nm: cores 0.23 nm deep
    with pytest.raises(OverlapError, match=r"particles 1 and 2 .* overlap by 9\.5e-10 m"):
        make_sim(pos, [2.5, 2.5, 2.5])
    with pytest.raises(OverlapError, match="particle 0 .* and the substrate overlap by 7.5e-10 m"):
        make_sim([[C, C, 2.5 - 0.6], [C + 6.0, C, C]], [2.5, 2.5], substrate=True)
    sim, _ = make_sim([[C, C, C], [C + 5.0 - 0.5, C, C]], [2.5, 2.5])  # 0.65 nm of DEM overlap: cores apart
    assert sim.steps == 0


def test_perturbation_moves_each_particle_within_its_amplitude(backend):
    """dem.perturbation: every coordinate moved by at most amplitude x R, reproducibly per seed,
    and the DEM stage's simulation starts from the moved state."""
    from taichi_dem.config import validate_config
    from taichi_dem.dem import perturbed, simulation_for
    from taichi_dem.snapshot import Snapshot

    rng = np.random.default_rng(0)
    snap = Snapshot(pos=rng.uniform(0, 90e-9, (20, 3)) + [0, 0, 10e-9], radius=rng.uniform(1.5e-9, 11.5e-9, 20),
                    box=np.full(3, 100e-9))
    one, again, other = (perturbed(snap, 1e-12, seed) for seed in (1, 1, 2))
    shift = one.pos - snap.pos
    assert np.array_equal(one.pos, again.pos) and not np.array_equal(one.pos, other.pos)
    assert (np.abs(shift) <= 1e-12 * snap.radius[:, None] * (1 + 1e-6)).all()
    assert np.abs(shift).max() > 0.5e-12 * snap.radius.min()
    assert perturbed(snap, 0.0, 1) is snap
    cfg = validate_config({"dem": {"perturbation": 1e-12, "perturbation_seed": 1, "mode": "single"},
                           "contact": {"capillary": False, "relative_humidity": 0.0}})
    sparse = Snapshot(pos=np.array([[10e-9, 10e-9, 20e-9], [60e-9, 60e-9, 60e-9]]), radius=np.full(2, 3e-9),
                      box=np.full(3, 100e-9))
    sim, _ = simulation_for(sparse, cfg)
    assert np.allclose(sim.state.positions() * 1e-9, perturbed(sparse, 1e-12, 1).pos, rtol=0, atol=1e-24)
    assert not np.array_equal(sim.state.positions() * 1e-9, sparse.pos)

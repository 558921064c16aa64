"""Sinter-bridge oracles (Potyondy-Cundall beam): stiffness against beam theory, breakage in
tension and shear, no break in compression, frame independence and energy conservation.
Kernel units: nm, ps, ag; stresses 1e12 Pa."""
import math

import numpy as np
import pytest

from dem_helpers import ELASTIC, make_sim
from tolerance import per_precision

R = 2.5  # nm, two 5 nm particles
E, NU, SIGMA_C, TAU_C = 0.056, 0.28, 0.0042, 0.0042
G = E / (2 * (1 + NU))
R_SB = 0.48 * R
AREA, SECOND = math.pi * R_SB**2, math.pi * R_SB**4 / 4
L0 = 2 * R
DRIVEN = 2


def bonded_pair(vel=None, omega=None, flags=None, dt=None, **contact):
    return make_sim([[50.0, 50.0, 50.0], [50.0 + L0, 50.0, 50.0]], [R, R], bonds=[[0, 1]], vel=vel, omega=omega,
                    flags=flags, dt=dt, **{**ELASTIC, **contact})


def bond_state(sim):
    return {k: getattr(sim.bonds.data, k).to_numpy()[0].astype(float) for k in ("f_n", "f_s", "m_b", "m_t", "intact")}


def driven(vel_j=(0.0, 0.0, 0.0), omega_j=(0.0, 0.0, 0.0), **kw):
    """Particle i held, j moved with a fixed velocity and spin."""
    return bonded_pair(vel=[[0, 0, 0], vel_j], omega=[[0, 0, 0], omega_j], flags=[DRIVEN, DRIVEN], **kw)


def test_axial_oscillation_frequency(backend):
    v = 1e-3
    sim, step = bonded_pair(vel=[[-v, 0, 0], [v, 0, 0]])
    dt = 0.01 * step.period
    sim.dt = dt
    gaps = []
    for _ in range(300):
        sim.run(10, check=False)
        p = sim.state.pos.to_numpy()[:2, 0].astype(float)
        gaps.append(p[1] - p[0] - L0)
    gaps = np.array(gaps)
    sign = np.sign(gaps)
    k = np.where(sign[:-1] != sign[1:])[0]
    crossings = (k + gaps[k] / (gaps[k] - gaps[k + 1])) * 10 * dt
    period = 2 * np.mean(np.diff(crossings))
    m_eff = 0.5 * float(sim.state.mass.to_numpy()[0])
    assert len(crossings) >= 4
    assert period == pytest.approx(2 * math.pi * math.sqrt(m_eff / (E * AREA / L0)), rel=0.01)


@pytest.mark.parametrize("mode", ["shear", "bending", "twisting"])
def test_stiffness_against_beam_theory(backend, mode):
    steps, rate = 200, 1e-5
    if mode == "shear":  # Timoshenko shear of a short beam: F = G A u / L
        sim, _ = driven(vel_j=(0.0, rate, 0.0))
    elif mode == "bending":  # pure bending: M = E I theta / L
        sim, _ = driven(omega_j=(0.0, 0.0, rate))
    else:  # torsion of a round bar: T = G J theta / L
        sim, _ = driven(omega_j=(rate, 0.0, 0.0))
    sim.run(steps)
    s = bond_state(sim)
    amount = rate * steps * sim.dt  # nm or rad
    if mode == "shear":
        assert np.linalg.norm(s["f_s"]) == pytest.approx(G * AREA / L0 * amount, rel=0.01)
        assert abs(s["m_t"]) < 1e-12
    elif mode == "bending":
        assert np.linalg.norm(s["m_b"]) == pytest.approx(E * SECOND / L0 * amount, rel=0.01)
        assert s["m_b"][2] < 0  # opposes the turn of j
    else:
        assert abs(s["m_t"]) == pytest.approx(G * 2 * SECOND / L0 * amount, rel=0.01)
        assert np.linalg.norm(s["m_b"]) < 1e-12 and np.linalg.norm(s["f_s"]) < 1e-12


def run_until_broken(sim, max_steps, chunk=500):
    while sim.steps < max_steps and sim.broken_bridges() == 0:
        sim.run(chunk)
    return sim.breaks()


def test_breaks_in_tension_at_sigma_c_area(backend):
    v = 1e-4
    sim, _ = driven(vel_j=(v, 0.0, 0.0))
    log = run_until_broken(sim, 20_000, chunk=50)
    assert list(log["criterion"]) == ["tension"] and (log["i"][0], log["j"][0]) == (0, 1)
    stretch = v * (log["step"][0] + 1) * sim.dt  # the kernel sees the positions after step + 1 drifts
    assert stretch == pytest.approx(SIGMA_C * L0 / E, rel=0.01)
    force = log["sigma_Pa"][0] * AREA * 1e-18  # N
    assert force == pytest.approx(19.0e-9, rel=0.01)  # sigma_c A of two 5 nm particles
    assert 50.0 < log["x_m"][0] * 1e9 < 50.0 + L0 + stretch  # logged at the bond point
    assert bond_state(sim)["intact"] == 0


def test_breaks_in_shear_at_tau_c_area(backend):
    # j slides sideways: the shear force turns with the bond, |F_s| = k_s A L0 asinh(u / L0)
    v = 2e-4
    sim, _ = driven(vel_j=(0.0, v, 0.0))
    log = run_until_broken(sim, 40_000, chunk=50)
    assert list(log["criterion"]) == ["shear"]
    slide = v * (log["step"][0] + 1) * sim.dt
    assert slide == pytest.approx(L0 * math.sinh(TAU_C / G), rel=0.01)
    assert log["tau_Pa"][0] == pytest.approx(TAU_C * 1e12, rel=0.01)


def test_compression_of_the_same_magnitude_does_not_break(backend):
    v = 1e-4
    sim, _ = driven(vel_j=(-v, 0.0, 0.0))
    steps = int(1.2 * SIGMA_C * L0 / E / (v * sim.dt))
    sim.run(steps)
    s = bond_state(sim)
    assert s["intact"] == 1 and sim.broken_bridges() == 0
    assert s["f_n"] > 1.2 * SIGMA_C * AREA * 0.99  # pushes j away, harder than the tensile strength


def test_broken_bridge_never_reforms_and_the_contact_goes_on_non_bonded(backend):
    v = 1e-4
    sim, _ = driven(vel_j=(v, 0.0, 0.0))
    run_until_broken(sim, 20_000, chunk=50)
    assert sim.broken_bridges() == 1
    vel = sim.state.vel.to_numpy()
    vel[1] = [-v, 0.0, 0.0]  # bring j back into an overlap
    sim.state.vel.from_numpy(vel)
    gap = float(np.diff(sim.state.pos.to_numpy()[:2, 0])[0]) - L0
    sim.run(int((gap + 0.05) / (v * sim.dt)))
    sim.rebuild()
    sim.pair_kernel()
    assert bond_state(sim)["intact"] == 0 and sim.broken_bridges() == 1
    force_on_j = sim.f_pair.to_numpy()[0]
    assert force_on_j[0] > 0  # Hertz repulsion of the non-bonded contact


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


@pytest.mark.parametrize("preload", [False, True])
def test_rigid_motion_produces_no_bond_force(backend, preload):
    sim, _ = driven(vel_j=(2e-5, 3e-5, -1e-5) if preload else (0, 0, 0), omega_j=(1e-5, -2e-5, 3e-5) if preload
                    else (0, 0, 0))
    sim.run(300)  # with preload: a shear force, bending and twisting moments in the bridge
    before = bond_state(sim)
    pos0 = sim.state.pos.to_numpy()
    centre = pos0[:2].mean(axis=0)
    axis, total = np.array([0.3, -0.5, 0.8]), 1.0  # rad, in 500 steps
    omega = axis / np.linalg.norm(axis) * total / 500 / sim.dt
    for k in range(1, 501):
        pos = pos0.copy()
        pos[:2] = centre + (pos0[:2] - centre) @ rotation(axis, total * k / 500).T
        vel, spin = np.zeros_like(pos), np.zeros_like(pos)
        vel[:2] = np.cross(omega, pos[:2] - centre)
        spin[:2] = omega
        for field, value in ((sim.state.pos, pos), (sim.state.vel, vel), (sim.state.omega, spin)):
            field.from_numpy(value)
        sim.pair_kernel()
    shift = np.array([0.4, -0.3, 0.2])  # nm per step, for 200 steps: a rigid translation
    pos = sim.state.pos.to_numpy()
    for k in range(1, 201):
        vel, spin = np.zeros_like(pos), np.zeros_like(pos)
        vel[:2] = shift / sim.dt
        moved = pos.copy()
        moved[:2] += k * shift
        for field, value in ((sim.state.pos, moved), (sim.state.vel, vel), (sim.state.omega, spin)):
            field.from_numpy(value)
        sim.pair_kernel()
    turn = rotation(axis, total)
    after = bond_state(sim)
    scale = SIGMA_C * AREA * per_precision(f64=1e-9, mixed=1e-9, f32=1e-4)  # f32: 9e-6 after 700 moves
    assert abs(after["f_n"] - before["f_n"]) < scale
    assert np.allclose(after["f_s"], turn @ before["f_s"], atol=scale)
    assert np.allclose(after["m_b"], turn @ before["m_b"], atol=scale * R)
    assert abs(after["m_t"] - before["m_t"]) < scale * R
    if not preload:  # an unloaded bridge stays unloaded (f32: 2.4e-8, 1.3e-6 of the breaking force)
        limit = per_precision(f64=1e-12, mixed=1e-12, f32=1e-4 * SIGMA_C * AREA)
        assert max(np.abs(after["f_s"]).max(), np.abs(after["m_b"]).max(), abs(after["f_n"])) < limit


@pytest.mark.slow
def test_undamped_bonded_pair_conserves_energy(backend):
    """Kinetic + bridge energy of a free, spinning, vibrating bonded pair over 10^5 steps. The
    axial spring is exact; the incremental shear and bending updates turn their stored vectors
    with the bond, which costs a first-order energy error (measured over 10 periods: 2.8e-6 at
    dt = 4e-4 periods, 1.3e-6 at 2e-4, 6.5e-7 at 1e-4), so the test runs at 1e-4 periods."""
    rng = np.random.default_rng(1)
    vel = rng.normal(0, 2e-3, (2, 3))
    omega = rng.normal(0, 2e-3, (2, 3))
    vel -= vel.mean(axis=0)
    sim, step = bonded_pair(vel=vel, omega=omega)
    sim.dt = 1e-4 * step.period
    energies = []
    for _ in range(100):
        sim.run(1000)
        energies.append(sim.kinetic_energy() + sim.bond_energy())
    energies = np.array(energies)
    assert sim.steps == 100_000 and sim.bond_energy() > 0.1 * energies[0]
    assert np.abs(energies / energies[0] - 1).max() < 1e-6


@pytest.mark.parametrize("rh", [0.05, pytest.param(0.5, marks=pytest.mark.slow),
                                pytest.param(0.95, marks=pytest.mark.slow)])
def test_largest_bonded_pair_is_pulled_to_its_break(backend, rh):
    """The largest pair of the size table (11.5/11.5 nm, all contact laws on) pulled apart: its
    bridge stretches to sigma_c L0 / E = 1.725 nm, beyond the non-bonded reach + skin at every
    humidity, so the pair list must keep it (it used to stop with "should have broken")."""
    big, v = 11.5, 0.05
    sim, _ = make_sim([[50.0, 50.0, 50.0], [50.0 + 2 * big, 50.0, 50.0]], [big, big], box_nm=(150.0, 100.0, 100.0),
                      bonds=[[0, 1]], vel=[[0, 0, 0], [v, 0, 0]], flags=[DRIVEN, DRIVEN], relative_humidity=rh)
    assert sim.reach >= SIGMA_C * 2 * big / E  # at RH 0.05 and 0.5 the bond, not the adhesion, sets it
    log = run_until_broken(sim, 50_000, chunk=200)
    assert list(log["criterion"]) == ["tension"]
    stretch = v * (log["step"][0] + 1) * sim.dt
    assert stretch == pytest.approx(SIGMA_C * 2 * big / E, abs=1.5 * v * sim.dt)


def test_rotation_of_the_stored_vectors_equals_scipys(backend):
    """`rotation` + `rotated` (Rodrigues with its series below 0.01 rad, the trig functions above)
    against scipy's rotation of the same rotation vectors, on both sides of the switch: the
    series is exact to rounding where it is used."""
    import taichi as ti
    from scipy.spatial.transform import Rotation

    from taichi_dem.physics.sinter_bridge import rotated, rotation

    rng = np.random.default_rng(3)
    angles = np.array([1e-9, 1e-4, 0.0099, 0.0101, 0.3, 3.0])
    axes = rng.normal(size=(len(angles), 3))
    w = axes / np.linalg.norm(axes, axis=1)[:, None] * angles[:, None]
    v = rng.normal(size=(len(angles), 3))

    @ti.kernel
    def turn(w: ti.types.ndarray(), v: ti.types.ndarray(), out: ti.types.ndarray()):
        for k in range(w.shape[0]):
            wk = ti.Vector([w[k, 0], w[k, 1], w[k, 2]], dt=ti.f64)
            vk = ti.Vector([v[k, 0], v[k, 1], v[k, 2]], dt=ti.f64)
            c, sin_a, versine_a2 = rotation(wk)
            r = rotated(vk, wk, c, sin_a, versine_a2)
            for a in ti.static(range(3)):
                out[k, a] = r[a]

    out = np.zeros_like(v)
    turn(w, v, out)
    expected = Rotation.from_rotvec(w).apply(v)
    np.testing.assert_allclose(out, expected, rtol=0, atol=per_precision(4e-16, 4e-16, 1e-6) * np.abs(v).max())

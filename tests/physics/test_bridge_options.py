"""The sinter-bridge options of docs/models/sinter_bridge.md: `kinematics = "liggghts_nano"`
against an independent evaluation of LIGGGHTS-NANO's bond update written in that code's own frame
(force and history on the first particle, d = x_i - x_j), its lack of frame objectivity,
`compression_breaks` and `[contact] on_bonded`. Kernel units: nm, ps, ag; stresses 1e12 Pa."""
import math

import numpy as np
import pytest

from dem_helpers import ELASTIC, make_sim
from taichi_dem.config import SinterBridgeSection
from tolerance import per_precision

R_I, R_J, SHELL = 2.5, 4.0, 0.075  # nm; SHELL: contact.contact_shell's default
E, NU, SIGMA_C = 0.056, 0.28, 0.0042
G = E / (2 * (1 + NU))
R_SB = 0.48 * R_I
AREA, SECOND = math.pi * R_SB**2, math.pi * R_SB**4 / 4
L0 = R_I + R_J
DRIVEN = 2
LIGGGHTS = SinterBridgeSection(kinematics="liggghts_nano")


def pair(bridge=None, radii=(R_I, R_J), **kw):
    return make_sim([[50.0, 50.0, 50.0], [50.0 + sum(radii), 50.0, 50.0]], list(radii), bonds=[[0, 1]],
                    flags=[DRIVEN, DRIVEN], bridge=bridge, **{**ELASTIC, **kw})


def set_motion(sim, pos, vel, spin):
    for field, value in ((sim.state.pos, pos), (sim.state.vel, vel), (sim.state.omega, spin)):
        full = field.to_numpy()
        full[:2] = value
        field.from_numpy(full)


class LiggghtsNanoBond:
    """cohesion_model_bond.h (LIGGGHTS-NANO, surfacesIntersect, full_length on) for one bond,
    evaluated in numpy in that code's frame: particle i the lower tag, d = x_i - x_j, the
    history (normal force, tangential force, normal torque, tangential torque) the load on i;
    radii are the atoms' (contact) radii."""

    def __init__(self, x_i, x_j, rad_i, rad_j, r_bond, youngs, poisson, dt):
        self.rad_i, self.rad_j, self.dt = rad_i, rad_j, dt
        self.area = math.pi * r_bond**2
        self.polar = self.area * 0.5 * r_bond**2
        self.length0 = float(np.linalg.norm(x_i - x_j))
        self.sn = youngs / self.length0
        self.st = youngs / (2 * self.length0 * (1 + poisson))
        self.hist = np.zeros((4, 3))

    def step(self, x_i, x_j, v_i, v_j, w_i, w_j):
        """Advance the history; returns (force on i, torque on i, force on j, torque on j)."""
        d = x_i - x_j
        r = float(np.linalg.norm(d))
        e = d / r
        v_r = v_i - v_j
        v_n = v_r.dot(e) * e
        v_t = v_r - v_n
        w_shear = (self.rad_i * w_i + self.rad_j * w_j) / r
        v_tr = v_t - np.cross(w_shear, d)
        w_bend = (self.rad_i * w_i - self.rad_j * w_j) / r
        w_n = d * w_bend.dot(d) / r**2
        w_t = w_bend - w_n
        f_n, f_t, m_n, m_t = self.hist
        f_n = f_n.dot(d) / r**2 * d  # "rotate": projections onto the new axis
        f_t = f_t - f_t.dot(d) / r**2 * d
        m_n = m_n.dot(d) / r**2 * d
        m_t = m_t - m_t.dot(d) / r**2 * d
        dt = self.dt
        f_n = f_n - v_n * self.sn * self.area * dt
        f_t = f_t - v_tr * self.st * self.area * dt
        m_n = m_n - w_n * self.st * self.polar * dt
        m_t = m_t - w_t * self.sn * self.polar * 0.5 * dt
        self.hist = np.array([f_n, f_t, m_n, m_t])
        tor = -np.cross(d, f_t) / r
        return (f_n + f_t, self.rad_i * tor + m_n + m_t, -(f_n + f_t), self.rad_j * tor - (m_n + m_t))


def test_liggghts_nano_kinematics_match_an_independent_evaluation(backend):
    """200 steps of an arbitrary (not rigid) motion of an unequal pair: the kernel's bond state,
    pair force and torques against the reference evaluation, every 20 steps."""
    sim, _ = pair(LIGGGHTS)
    rng = np.random.default_rng(7)
    pos = sim.state.pos.to_numpy()[:2].astype(float)
    ref = LiggghtsNanoBond(pos[0], pos[1], R_I + SHELL, R_J + SHELL, R_SB, E, NU, sim.dt)
    vel, spin = rng.normal(0, 5e-4, (2, 3)), rng.normal(0, 5e-4, (2, 3))
    scale = SIGMA_C * AREA * per_precision(f64=1e-9, mixed=1e-9, f32=1e-5)
    for k in range(200):
        vel += rng.normal(0, 5e-5, (2, 3))
        spin += rng.normal(0, 5e-5, (2, 3))
        pos = pos + vel * sim.dt
        set_motion(sim, pos, vel, spin)
        sim.pair_kernel()
        _, t_i, f_j, t_j = ref.step(pos[0], pos[1], vel[0], vel[1], spin[0], spin[1])
        if k % 20 == 19:
            d = pos[1] - pos[0]
            n = d / np.linalg.norm(d)
            bond = {key: getattr(sim.bonds.data, key).to_numpy()[0].astype(float)
                    for key in ("f_n", "f_s", "m_b", "m_t")}
            assert bond["f_n"] == pytest.approx(-ref.hist[0].dot(n), abs=scale)
            assert np.allclose(bond["f_s"], -ref.hist[1], atol=scale)
            assert np.allclose(bond["m_t"] * n, -ref.hist[2], atol=scale * R_I)
            assert np.allclose(bond["m_b"], -ref.hist[3], atol=scale * R_I)
            assert np.allclose(sim.f_pair.to_numpy()[0], f_j, atol=scale)
            assert np.allclose(sim.tq_i.to_numpy()[0], t_i, atol=scale * R_I)
            assert np.allclose(sim.tq_j.to_numpy()[0], t_j, atol=scale * R_I)
    assert sim.broken_bridges() == 0
    assert np.linalg.norm(ref.hist[3]) > 0.02 * SIGMA_C * SECOND / R_SB  # bent: 2 % of the breaking moment


@pytest.mark.parametrize("kinematics", ["potyondy_cundall", "liggghts_nano"])
def test_rigid_rotation_bends_an_unequal_pair_only_with_liggghts_nano(backend, kinematics):
    """The pair turned rigidly by 0.01 rad about z (perpendicular to the bond) in 100 steps:
    objective kinematics store nothing; LIGGGHTS-NANO's bending rate ((R_j + s) w - (R_i + s) w) / r
    of the common spin w builds M_b = k_n I (R_j - R_i) theta / L0."""
    sim, _ = pair(SinterBridgeSection(kinematics=kinematics))
    pos0 = sim.state.pos.to_numpy()[:2].astype(float)
    centre = pos0.mean(axis=0)
    total, steps = 0.01, 100
    omega = np.array([0.0, 0.0, total / steps / sim.dt])
    for k in range(1, steps + 1):
        c, s = math.cos(total * k / steps), math.sin(total * k / steps)
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        pos = centre + (pos0 - centre) @ turn.T
        set_motion(sim, pos, np.cross(omega, pos - centre), np.tile(omega, (2, 1)))
        sim.pair_kernel()
    m_b = float(np.linalg.norm(sim.bonds.data.m_b.to_numpy()[0]))
    if kinematics == "potyondy_cundall":
        assert m_b < 1e-12 * E * SECOND
    else:
        assert m_b == pytest.approx(E * SECOND / L0 * (R_J - R_I) / L0 * total, rel=0.01)


@pytest.mark.parametrize("compression_breaks", [False, True])
def test_compression_breaks_at_the_tensile_strength_only_when_asked(backend, compression_breaks):
    v = 1e-4
    sim, _ = pair(SinterBridgeSection(compression_breaks=compression_breaks), radii=(2.5, 2.5))
    vel = np.zeros((2, 3))
    vel[1, 0] = -v
    set_motion(sim, sim.state.pos.to_numpy()[:2], vel, np.zeros((2, 3)))
    limit = SIGMA_C * 5.0 / E  # the push at which |F_n| / A = sigma_c
    steps = int(1.2 * limit / (v * sim.dt))
    while sim.steps < steps and sim.broken_bridges() == 0:
        sim.run(50)
    log = sim.breaks()
    if compression_breaks:
        assert list(log["criterion"]) == ["compression"]
        assert v * (log["step"][0] + 1) * sim.dt == pytest.approx(limit, rel=0.01)
    else:
        assert sim.broken_bridges() == 0


def test_on_bonded_adds_the_contact_laws_to_the_bridge(backend):
    """A bonded pair pushed 0.2 nm into overlap: with on_bonded the pair force is the bridge's
    axial force k_n A (L0 - r) plus the Hertz repulsion of the same pair without a bridge, and the
    time step's bridge mode has the contact's omega^2 added."""
    push = 0.2
    out = {}
    for on in (False, True):
        sim, step = pair(radii=(2.5, 2.5), on_bonded=on)
        pos = sim.state.pos.to_numpy()[:2].astype(float)
        pos[1, 0] -= push
        set_motion(sim, pos, np.zeros((2, 3)), np.zeros((2, 3)))
        sim.pair_kernel(advance=False)
        out[on] = float(sim.f_pair.to_numpy()[0][0]), step
    free, _ = make_sim([[50.0, 50.0, 50.0], [50.0 + 5.0 - push, 50.0, 50.0]], [2.5, 2.5], flags=[DRIVEN, DRIVEN],
                       **ELASTIC)
    free.pair_kernel(advance=False)
    hertz = float(free.f_pair.to_numpy()[0][0])
    assert hertz > 0
    rtol = per_precision(f64=1e-9, mixed=3e-7, f32=3e-5)  # measured: mixed 3.6e-8 (f32 forces), f32 3.9e-6
    assert out[False][0] == pytest.approx(E * AREA / 5.0 * push, rel=rtol)
    assert out[True][0] == pytest.approx(out[False][0] + hertz, rel=rtol)
    off, on = out[False][1], out[True][1]
    w2 = (2 * math.pi / off.bridge_period) ** 2 + (2 * math.pi / off.contact_period) ** 2
    assert on.bridge_period == pytest.approx(2 * math.pi / math.sqrt(w2), rel=1e-12)
    assert on.dt < off.dt

"""Rolling resistance as an elastic-plastic spring (EPSD2): a static torque below M_r = tau_r A_c R*
is held without creep at any time step, with the deflection T / k_r, k_r = k_t R*^2; above M_r the
particle spins up at (T - M_r) / I; a spinning particle slows at M_r / I, then rings at
sqrt(k_r / I). Scene: a free 1.5 nm particle touching a frozen one at the nominal distance,
tangential force off, so the torque about y acts on the rolling spring alone. Kernel units."""
import math

import numpy as np
import pytest
import taichi as ti

from dem_helpers import make_sim
from taichi_dem.dem import Simulation
from taichi_dem.integrate import NO_DECAY, DecayT, decay, half_kick
from taichi_dem.state import FLAG_FROZEN
from tolerance import per_precision

R, C = 1.5, 50.0


@ti.kernel
def _torque_and_kick(n: ti.i32, vel: ti.template(), omega: ti.template(), force: ti.template(),
                     torque: ti.template(), mass: ti.template(), inertia: ti.template(), flags: ti.template(),
                     dt: ti.f64, decay: DecayT, external: ti.types.vector(3, ti.f64)):
    for i in range(n):
        if i == 1:
            torque[i] += external
        half_kick(i, vel, omega, force, torque, mass, inertia, flags, dt, decay)


class Torqued(Simulation):
    """A Simulation whose particle 1 feels a constant external torque (`external`, set after
    construction) in both half kicks; background damping as given. Its step is made of the
    engine's pieces: the first half kick and drift (`launch_step`), the pair and gather kernels,
    then the torque added and the second half kick."""

    external = (0.0, 0.0, 0.0)

    def run(self, steps: int, check: bool = True) -> None:
        s = self.state
        factors = decay(self.dt, self.background_damping, self.rotational_damping, self.viscous)
        self._put_controls()
        for _ in range(steps):
            if not self.launch_step(0, 0, s.n, self.dt) <= (0.5 * self.skin) ** 2:
                self.rebuild()
            self._torqued_forces(factors, self.dt)
            self.steps += 1
            self.time += self.dt
        if check:
            self.check()

    def evaluate_forces(self) -> None:
        self._torqued_forces(NO_DECAY, 0.0)

    def _torqued_forces(self, factors, dt: float) -> None:
        s = self.state
        self.pair_kernel(advance=dt > 0)
        self.gather_kernel(kick=False, advance=dt > 0)
        _torque_and_kick(s.n, s.vel, s.omega, self.force, self.torque, s.mass, s.inertia, s.flags, dt, factors,
                         self.external)


def _laws(sim):
    """(M_r, k_r, I) of the resting 1.5/1.5 pair, evaluated here from the parameters."""
    m = sim.model
    d = R + m.contact_shell
    area = math.pi * (d * d - R * R)  # spheres of radius d at centre distance 2R
    r_star = d / 2
    p = m.pair()
    return p["rolling_strength"] * area * r_star, p["shear_strength"] * area / p["slip_length"] * r_star**2, \
        float(sim.state.inertia[1])


def _scene(fraction, dt_scale=1.0, damping=0.0):
    sim, step = make_sim([[C, C, C], [C + 2 * R, C, C]], [R, R], flags=[FLAG_FROZEN, 0], tangential=False,
                         sim_class=Torqued, background_damping=damping)
    sim.dt = step.dt * dt_scale
    m_r, k_r, inertia = _laws(sim)
    sim.external = (0.0, fraction * m_r, 0.0)
    sim.evaluate_forces()
    return sim, m_r, k_r, inertia


def _wound(sim) -> float:
    """The rolling spring's deflection (rad) about y: its history, read once."""
    return float(sim.history.theta.to_numpy()[0][1])


@pytest.mark.parametrize("dt_scale", [1.0, 0.5])
def test_static_torque_below_the_strength_is_held_without_creep(backend, dt_scale):
    sim, m_r, k_r, inertia = _scene(0.5, dt_scale, damping=0.18)  # about critical: 2 sqrt(k_r / I)
    sim.run(int(200.0 / sim.dt))  # 200 ps: 18 damping times 2/zeta
    wound = _wound(sim)
    assert -wound == pytest.approx(0.5 * m_r / k_r, rel=1e-3)  # T / k_r (theta is 0's rotation against 1's)
    sim.run(int(500.0 / sim.dt))  # 0.5 ns: the rate-thresholded torque rolled 0.37 rad in it at the auto dt
    assert abs(_wound(sim) - wound) < 1e-6 * abs(wound)


def test_torque_above_the_strength_spins_up_at_the_excess(backend):
    sim, m_r, k_r, inertia = _scene(1.5)
    sim.run(int(1.2 * (m_r / k_r) / (0.5 * m_r / inertia) ** 0.5 / sim.dt) + 200)  # past the elastic wind-up
    w0, t0 = float(sim.state.omega[1][1]), sim.time
    sim.run(2000)
    rate = (float(sim.state.omega[1][1]) - w0) / (sim.time - t0)
    assert rate == pytest.approx(0.5 * m_r / inertia, rel=per_precision(f64=1e-6, mixed=1e-6, f32=5e-4))  # f32: 4.8e-5


def test_spinning_particle_slows_at_the_strength_then_rings_elastically(backend):
    sim, m_r, k_r, inertia = _scene(0.0)
    w0 = 0.1  # 1/ps: enough to wind the spring to M_r (theta_max sqrt(k_r / I) is about 0.02)
    omega = sim.state.omega.to_numpy()
    omega[1] = [0.0, w0, 0.0]
    sim.state.omega.from_numpy(omega)
    sim.evaluate_forces()
    ring = 2 * math.pi * math.sqrt(inertia / k_r)
    steps = int((w0 * inertia / m_r + 4 * ring) / sim.dt)
    spin = []
    for _ in range(steps):
        sim.run(1, check=False)
        spin.append(float(sim.state.omega[1][1]))
    spin = np.array(spin)
    t = (np.arange(steps) + 1) * sim.dt
    w1 = math.sqrt(w0**2 - (m_r / k_r) ** 2 * k_r / inertia)  # spin when the spring reaches M_r
    sliding = (spin < 0.9 * w1) & (spin > 0.1 * w1) & (t < w0 * inertia / m_r)
    slope = np.polyfit(t[sliding], spin[sliding], 1)[0]
    assert sliding.sum() > 50 and slope == pytest.approx(-m_r / inertia, rel=1e-3)
    ringing = spin[t > 1.2 * w0 * inertia / m_r]
    crossings = np.flatnonzero(np.sign(ringing[1:]) != np.sign(ringing[:-1]))
    period = 2 * np.mean(np.diff(crossings)) * sim.dt
    assert len(crossings) >= 6 and period == pytest.approx(ring, rel=0.01)
    # elastic ringing of amplitude at most theta_max = M_r / k_r: spin amplitude theta_max sqrt(k_r / I)
    assert 0.5 < np.abs(ringing).max() / (m_r / k_r * math.sqrt(k_r / inertia)) <= 1.01

"""Background damping models ([damping], docs/models/background_damping.md): the background rate
on velocities, a rotational rate of its own, and LIGGGHTS's `fix viscous` drag F = -gamma v, each
against the exact exponential decay of free bodies."""
import math

import numpy as np
import pytest

from taichi_dem.config import validate_config
from taichi_dem.dem import simulation_for, viscous_drag
from taichi_dem.snapshot import Snapshot
from taichi_dem.units import Dim, to_kernel
from tolerance import per_precision

STEPS = 400
# the exact decay over 400 steps: round-off of every step (f32 measured 1.2e-6)
DECAY_RTOL = per_precision(f64=1e-12, mixed=1e-12, f32=1e-5)


def _free(mode="single", **damping):
    """Three free particles far apart (radii 2, 5 and 2 nm, no two within reach; the first two one aggregate for the
    rigid mode), no walls; moving and spinning."""
    cfg = validate_config({"dem": {"mode": mode, "substrate": False}, "damping": damping})
    pos = np.array([[20.0, 20, 20], [35.0, 20, 20], [60, 60, 60]]) * 1e-9
    snap = Snapshot(pos=pos, radius=np.array([2.0, 5.0, 2.0]) * 1e-9, box=np.array([100.0, 100, 100]) * 1e-9,
                    vel=np.array([[3.0, -1, 2], [3.0, -1, 2], [-2, 1, 1]]),
                    omega=np.array([[0, 0, 0.0], [0, 0, 0], [1e9, -2e9, 5e8]]),
                    aggregate=np.array([0, 0, 1]), bonds=np.array([[0, 1]]))
    return simulation_for(snap, cfg)[0], cfg


@pytest.mark.parametrize("rotational", ["same", "0.25 1/ps"])
def test_rates_and_viscous_drag_decay_free_particles_exactly(backend, rotational):
    """v(t) = v0 exp(-(zeta + gamma/m) t) per particle (gamma/m differs with the mass), w(t) =
    w0 exp(-zeta_r t) with zeta_r = zeta ("same") or its own rate; the drag leaves spins alone."""
    sim, cfg = _free(rotational=rotational, viscous="1e-11 kg/s", viscous_phases=["relax"])
    sim.background_damping = 0.05  # 1/ps
    sim.viscous = viscous_drag(cfg, "relax")
    assert viscous_drag(cfg, "load") == 0.0 and sim.viscous == pytest.approx(to_kernel(1e-11, Dim.DRAG))
    v0, w0 = sim.state.vel.to_numpy()[:3].copy(), sim.state.omega.to_numpy()[:3].copy()
    sim.run(STEPS)
    t = STEPS * sim.dt
    mass = sim.state.mass.to_numpy()[:3]
    zeta_r = 0.05 if rotational == "same" else 0.25
    want_v = v0 * np.exp(-(0.05 + sim.viscous / mass) * t)[:, None]
    np.testing.assert_allclose(sim.state.vel.to_numpy()[:3], want_v, rtol=DECAY_RTOL, atol=0)
    np.testing.assert_allclose(sim.state.omega.to_numpy()[:3], w0 * math.exp(-zeta_r * t), rtol=DECAY_RTOL, atol=0)
    assert sim.viscous / mass[2] > 0.1 * 0.05  # the drag is a visible part of the decay


def test_viscous_drag_alone_leaves_spins_undamped(backend):
    sim, cfg = _free(viscous="1e-11 kg/s")
    sim.viscous = viscous_drag(cfg, "load")
    w0 = sim.state.omega.to_numpy()[2].copy()
    sim.run(STEPS)
    np.testing.assert_array_equal(sim.state.omega.to_numpy()[2], w0)
    mass = sim.state.mass.to_numpy()[2]
    np.testing.assert_allclose(sim.state.vel.to_numpy()[2], np.array([-2e-3, 1e-3, 1e-3]) *
                               np.exp(-sim.viscous / mass * STEPS * sim.dt), rtol=DECAY_RTOL)


def test_a_rigid_body_feels_the_drag_of_all_its_members(backend):
    """A rigid body of N members under drag: M dV/dt = -N gamma V."""
    sim, cfg = _free(mode="rigid", viscous="1e-11 kg/s")
    sim.viscous = viscous_drag(cfg, "hold")
    bodies = sim.scheme.bodies
    v0, mass = bodies.vel.to_numpy()[0].copy(), bodies.mass.to_numpy()[0]
    sim.run(STEPS)
    np.testing.assert_allclose(bodies.vel.to_numpy()[0], v0 * math.exp(-2 * sim.viscous / mass * STEPS * sim.dt),
                               rtol=DECAY_RTOL)


def test_damping_keys_are_checked():
    from taichi_dem.config import ConfigError

    with pytest.raises(ConfigError, match="damping.viscous_phases"):
        validate_config({"damping": {"viscous_phases": ["squeeze"]}})
    with pytest.raises(ConfigError, match="damping.viscous"):
        validate_config({"damping": {"viscous": "-1 kg/s"}})
    assert validate_config({"damping": {"viscous": "1e-11 kg/s"}}).damping.viscous == pytest.approx(1e-11)

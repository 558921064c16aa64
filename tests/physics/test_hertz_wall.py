"""Wall models ([walls.substrate], [walls.plate]; docs/models/walls.md): the Hertz wall against its
equations evaluated here, adhesion as a switch against the pair laws' surface forces, Coulomb
sliding of a driven particle, and the wall's oscillator in the time step."""
import math

import numpy as np
import pytest

from taichi_dem.config import validate_config
from taichi_dem.dem import simulation_for
from taichi_dem.physics.hertz_wall import effective_moduli
from taichi_dem.snapshot import Snapshot
from taichi_dem.state import FLAG_DRIVEN
from taichi_dem.units import Dim, to_kernel, to_si
from tolerance import per_precision

R = 5.0  # nm, nominal


def _sim(z_nm, vel=(0.0, 0.0, 0.0), model="hertz", adhesion=False, particle_e="56 GPa", **wall):
    cfg = validate_config({"dem": {"mode": "single"},
                           "walls": {"particle_youngs_modulus": particle_e,
                                     "substrate": {"model": model, "adhesion": adhesion, **wall}}})
    snap = Snapshot(pos=np.array([[20.0, 20.0, z_nm]]) * 1e-9, radius=np.array([R * 1e-9]),
                    box=np.array([40.0, 40.0, 60.0]) * 1e-9, vel=np.array([vel]))
    sim, step = simulation_for(snap, cfg)
    return sim, step, cfg


def _hertz(cfg, delta, v_n, mass):
    """F_n of the Hertz wall (kernel units), evaluated here from the section's values."""
    e_star, _ = effective_moduli(cfg.walls, cfg.walls.substrate)
    e_star = to_kernel(e_star, Dim.PRESSURE)
    r_c = R + cfg.contact.contact_shell * 1e9
    log_e = math.log(cfg.walls.substrate.restitution)
    beta = log_e / math.sqrt(log_e**2 + math.pi**2)
    root = math.sqrt(r_c * delta)
    return 4 / 3 * e_star * root * delta - 2 * math.sqrt(5 / 6) * beta * math.sqrt(2 * e_star * root * mass) * v_n


# a force against its closed form: f32 measured 2.8e-6 (the Hertz root), 4e-7 (the spring);
FORCE_RTOL = per_precision(f64=1e-12, mixed=3e-7, f32=3e-5)  # mixed: forces stored in f32 (6e-8)


@pytest.mark.parametrize("delta, v_n", [(0.05, 0.0), (0.2, 0.0), (0.1, 1e-3), (0.1, -2e-3)])
def test_hertz_wall_force_is_hertz_with_its_damping(backend, delta, v_n):
    shell = validate_config({}).contact.contact_shell * 1e9
    sim, _, cfg = _sim(R + shell - delta, vel=(0.0, 0.0, -v_n * 1e3))
    mass = float(sim.state.mass.to_numpy()[0])
    want = _hertz(cfg, delta, v_n, mass)
    assert float(sim.force.to_numpy()[0, 2]) == pytest.approx(want, rel=FORCE_RTOL)
    assert float(sim.sub_fz.to_numpy()[0]) == pytest.approx(-want, rel=FORCE_RTOL)
    np.testing.assert_array_equal(sim.force.to_numpy()[0, :2], [0.0, 0.0])


def test_no_force_off_the_wall(backend):
    shell = validate_config({}).contact.contact_shell * 1e9
    sim, _, _ = _sim(R + shell + 1e-6)
    assert float(sim.force.to_numpy()[0, 2]) == 0.0


@pytest.mark.parametrize("gap", [0.05, 0.3, 0.8])
def test_adhesion_switch_adds_the_pair_laws_surface_forces(backend, gap):
    """(Hertz with adhesion) - (Hertz without) = (pair with adhesion) - (pair without): the same
    surface forces at the same nominal gap, the repulsion cancelling within each model."""
    z = R + gap
    f = {(m, a): float(_sim(z, model=m, adhesion=a)[0].force.to_numpy()[0, 2])
         for m in ("hertz", "pair") for a in (True, False)}
    surface = f["pair", True] - f["pair", False]
    assert surface < 0  # adhesion pulls the particle to the substrate
    assert f["hertz", True] - f["hertz", False] == pytest.approx(surface, rel=FORCE_RTOL)


def test_driven_particle_sticks_on_the_spring_then_slides_at_mu_fn(backend):
    """A particle pressed into the wall and driven sideways at u: F_t = -k_t u t - gamma_t u while
    k_t u t < mu F_n, then -mu F_n: LIGGGHTS's history model."""
    shell = validate_config({}).contact.contact_shell * 1e9
    delta, u = 0.1, 2e-3  # nm, nm/ps
    sim, _, cfg = _sim(R + shell - delta, vel=(u * 1e3, 0.0, 0.0), friction=0.3)
    flags = sim.state.flags.to_numpy()
    flags[0] = FLAG_DRIVEN
    sim.state.flags.from_numpy(flags)
    mass = float(sim.state.mass.to_numpy()[0])
    f_n = _hertz(cfg, delta, 0.0, mass)  # x-drift leaves the overlap unchanged
    _, g_star = effective_moduli(cfg.walls, cfg.walls.substrate)
    k_t = 8 * to_kernel(g_star, Dim.PRESSURE) * math.sqrt((R + shell) * delta)
    log_e = math.log(cfg.walls.substrate.restitution)
    gamma_t = -2 * math.sqrt(5 / 6) * log_e / math.sqrt(log_e**2 + math.pi**2) * math.sqrt(k_t * mass)
    stick = slide = 0
    for step in range(1, 400):
        sim.run(1, check=False)
        got = float(sim.force.to_numpy()[0, 0])
        elastic = k_t * u * step * sim.dt
        if elastic < 0.999 * 0.3 * f_n:
            assert got == pytest.approx(-elastic - gamma_t * u, rel=max(1e-9, FORCE_RTOL))
            stick += 1
        elif elastic > 1.001 * 0.3 * f_n:
            assert got == pytest.approx(-0.3 * f_n, rel=max(1e-9, FORCE_RTOL))
            slide += 1
    assert stick > 10 and slide > 10


def test_rolling_friction_is_the_epsd2_spring_then_its_limit(backend):
    """A particle held pressed into a frictionless wall and spun at w about x: the torque is
    -k_t R_c^2 w t while below mu_r R_c F_n, then -mu_r R_c F_n (LIGGGHTS epsd2); spin about the
    normal is not resisted, and mu_r = 0 leaves no torque."""
    shell = validate_config({}).contact.contact_shell * 1e9
    delta, mu_r, r_c = 0.1, 0.05, R + shell  # nm
    sims = {name: _sim(r_c - delta, friction=0.0, rolling_friction=mu) for name, mu in
            (("roll", mu_r), ("twist", mu_r), ("off", 0.0))}
    sim, _, cfg = sims["roll"]
    f_n = _hertz(cfg, delta, 0.0, float(sim.state.mass.to_numpy()[0]))
    _, g_star = effective_moduli(cfg.walls, cfg.walls.substrate)
    k_r = 8 * to_kernel(g_star, Dim.PRESSURE) * math.sqrt(r_c * delta) * r_c**2
    limit = mu_r * r_c * f_n
    w = limit / (k_r * sim.dt * 150)  # the spring reaches the limit at step 150
    out = {}
    for name, spin in (("roll", (w, 0.0, 0.0)), ("twist", (0.0, 0.0, w)), ("off", (w, 0.0, 0.0))):
        sim = sims[name][0]
        flags, omega = sim.state.flags.to_numpy(), sim.state.omega.to_numpy()
        flags[0], omega[0] = FLAG_DRIVEN, spin
        sim.state.flags.from_numpy(flags)
        sim.state.omega.from_numpy(omega)
        torques = []
        for _ in range(300):
            sim.run(1, check=False)
            torques.append(sim.torque.to_numpy()[0].astype(float))
        out[name] = np.array(torques)
    spring = k_r * w * sim.dt * np.arange(1, 301)
    below, above = spring < 0.999 * limit, spring > 1.001 * limit
    assert below.sum() > 100 and above.sum() > 100
    assert np.allclose(out["roll"][below, 0], -spring[below], rtol=1e-9)
    assert np.allclose(out["roll"][above, 0], -limit, rtol=1e-9)
    assert np.abs(out["roll"][:, 1:]).max() < 1e-12 * limit
    assert np.abs(out["twist"]).max() < 1e-12 * limit and np.abs(out["off"]).max() < 1e-12 * limit


def test_a_stiff_hertz_wall_sets_the_time_step(backend):
    """dt = safety x 2 pi sqrt(m / k) of the Hertz wall's stiffest spring, the tangential one with
    the rotation it drives, 3.5 x 8 G* sqrt(R_c delta_max), at the deepest overlap (touching cores)."""
    soft = _sim(R + 1.0, model="pair")[1]
    _, stiff, cfg = _sim(R + 1.0, youngs_modulus="1e14 Pa", particle_e="1e14 Pa")
    assert stiff.dt < 0.5 * soft.dt
    _, g_star = effective_moduli(cfg.walls, cfg.walls.substrate)
    shape = cfg.contact
    r_c = R + shape.contact_shell * 1e9
    deepest = 2 * (shape.contact_shell + shape.water_shell) * 1e9  # delta_h + 2 water shells: the cores touch
    k = 3.5 * 8 * to_kernel(g_star, Dim.PRESSURE) * math.sqrt(r_c * deepest)
    mass = 4230 * 4 / 3 * math.pi * (r_c * 1e-9) ** 3 / 1e-21  # ag
    assert stiff.dt == pytest.approx(cfg.dem.time_step_safety * 2 * math.pi * math.sqrt(mass / k), rel=1e-12)


def test_plate_adhesion_moved(backend):
    from taichi_dem.config import ConfigError

    with pytest.raises(ConfigError, match="moved to walls.plate.adhesion"):
        validate_config({"compaction": {"plate_adhesion": False}})
    assert validate_config({}).walls.plate.adhesion is False and validate_config({}).walls.substrate.adhesion


def _squeeze(**compaction):
    """One particle touching the Hertz substrate, squeezed by a Hertz plate driven down at 2 m/s."""
    from taichi_dem.scenes.compaction import compact

    shell = validate_config({}).contact.contact_shell * 1e9
    r_c = R + shell
    hertz = {"model": "hertz", "adhesion": False}
    cfg = validate_config({"dem": {"mode": "single"}, "walls": {"substrate": hertz, "plate": hertz},
                           "compaction": {"control": "displacement", "plate_speed": "2 m/s",
                                          "plate_start": f"{2 * r_c + 0.3} nm", "travel": "0.8 nm",
                                          "record_every": 20, "control_every": 10, **compaction},
                           })
    snap = Snapshot(pos=np.array([[20.0, 20.0, r_c]]) * 1e-9, radius=np.array([R * 1e-9]),
                    box=np.array([40.0, 40.0, 60.0]) * 1e-9)
    return compact(snap, cfg)[0], cfg, r_c


def test_driven_plate_squeezes_one_particle_with_the_hertz_force_at_every_record(backend):
    """At constant plate speed v the particle sits midway, each wall overlapping it by
    delta = R_c - z_plate / 2 at approach speed v / 2: plate and substrate carry the Hertz force
    with its damping at every record once the first touch has rung down."""
    run, cfg, r_c = _squeeze(hold_time="20 ps", withdraw="lift", withdraw_speed="1 m/s")
    rec = run.records
    area = 40e-9 * 40e-9
    load = (rec["phase"] == "load") & (rec["plate_z_m"] * 1e9 < 2 * r_c - 0.3)
    assert load.sum() > 10
    mass = 4230 * 4 / 3 * math.pi * (r_c * 1e-9) ** 3 / 1e-21  # ag
    for z, plate, below in zip(rec["plate_z_m"][load] * 1e9, rec["plate_stress_Pa"][load],
                               rec["substrate_stress_Pa"][load]):
        want = to_si(_hertz(cfg, r_c - z / 2, 1e-3, mass), Dim.FORCE)
        assert plate * area == pytest.approx(want, rel=1e-4)
        assert -below * area == pytest.approx(want, rel=1e-4)  # the particle pushes the substrate down
    assert run.results["travel_m"] == pytest.approx(0.8e-9, rel=1e-12)
    assert run.results["plate_z_min_m"] * 1e9 == pytest.approx(2 * r_c + 0.3 - 0.8, rel=1e-12)
    assert run.results["plate_stress_max_Pa"] == pytest.approx(float(np.max(rec["plate_stress_Pa"])))
    extent = rec["extent_z_m"] * 1e9
    np.testing.assert_allclose(extent, 2 * R, rtol=1e-12)  # one particle: its nominal diameter
    assert set(rec["phase"]) == {"load", "hold", "unload", "relax"}
    assert rec["plate_z_m"][-1] * 1e9 > 2 * r_c  # lifted clear


def test_removed_plate_leaves_no_plate(backend):
    run, _, _ = _squeeze(hold_time="0 ps", withdraw="remove")
    assert math.isnan(run.snapshot.plate_z) and math.isnan(run.records["plate_z_m"][-1])
    assert run.records["plate_stress_Pa"][-1] == 0.0


def test_displacement_keys_are_checked():
    from taichi_dem.config import ConfigError

    with pytest.raises(ConfigError, match="exactly one of them"):
        validate_config({"compaction": {"control": "displacement"}})
    with pytest.raises(ConfigError, match="travel: keys of control"):
        validate_config({"compaction": {"travel": "5 nm"}})
    with pytest.raises(ConfigError, match="not below plate_start"):
        validate_config({"compaction": {"control": "displacement", "final_height": "50 nm", "plate_start": "40 nm"}})

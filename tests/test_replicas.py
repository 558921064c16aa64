"""Replicas (`dem.Simulation`'s `replicas`, docs/dem.md "Replicas"): independent copies of a scene
stepped together in one state and one set of launches, each with its own plate, equal bit for bit
to the same scene stepped alone with the same model and time step, through neighbour rebuilds
(which the replicas trigger for each other), bridge breaks and both stepping paths."""
import functools

import numpy as np
import pytest

from taichi_dem.config import validate_config

CONFIG = validate_config({})  # every pair law of the humid default, pair-law walls with adhesion
SPEEDS = (50.0, 30.0, 50.0)  # m/s, each replica's plate coming down
DAMPINGS = ((1e-4, float("nan"), 0.0), (0.0, 0.0, 1e-3), (2e-4, 0.0, 0.0))  # zeta, zeta_r (1/ps), gamma (ag/ps)


@functools.cache
def films():
    """Three small bonded films: two of other seeds (other particle counts) and the first again,
    its positions perturbed by 1e-9 of the radii (chaos)."""
    from taichi_dem.dem import perturbed
    from taichi_dem.generation.aggregates import make_aggregates
    from taichi_dem.generation.deposition import film_of_aggregates

    cfg = validate_config({"aggregates": {"count": 4}}).aggregates
    out = [film_of_aggregates(make_aggregates(cfg, seed)[0], (300.0, 300.0), cfg.placement_factor, seed, 0.99)[0]
           for seed in (3, 4)]
    return (*out, perturbed(out[0], 1e-9, 7))


@functools.cache
def model_and_step(snaps):
    """The contact model of all the films' radii and its time step with their bridges."""
    from taichi_dem.model import ContactModel
    from taichi_dem.physics.sinter_bridge import BridgeModel
    from taichi_dem.snapshot import concatenate
    from taichi_dem.time_step import bond_geometry, time_step_for

    joined = concatenate(snaps)[0]
    radii = joined.radius * 1e9
    model = ContactModel.from_config(CONFIG.contact, radii, walls=True, components=np.unique(joined.component))
    bridges = BridgeModel.from_config(CONFIG.sinter_bridge)
    return model, bridges, time_step_for(model, radii, CONFIG.dem, bridges, bond_geometry(joined)).dt


def simulation(snaps, model, bridges, dt, k, speeds=SPEEDS):
    """One simulation of the films as replicas (one film: a scene alone), k steps per launch,
    each plate 0.5 nm above its film's top, coming down at its speed (m/s)."""
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.physics.walls import Plate
    from taichi_dem.snapshot import concatenate
    from taichi_dem.state import BondTable
    from taichi_dem.units import Dim, to_kernel

    joined, counts = concatenate(snaps)
    plates = [Plate(to_kernel(float(np.max(s.pos[:, 2] + s.radius)) + 0.5e-9, Dim.LENGTH),
                    -to_kernel(v, Dim.VELOCITY)) for s, v in zip(snaps, speeds)]
    return Simulation(dem_state(joined, model), model, dt, plate=plates, bonds=BondTable.from_snapshot(joined),
                      bridges=bridges, mode="bridges", steps_per_launch=k,
                      replicas=counts if len(snaps) > 1 else None)


def particles(sim, replica=None) -> dict:
    """What a step carries per particle and per bond, of one replica, and its diagnostics."""
    start, count = sim._range(replica)
    first, bonds = sim._range(replica, bonds=True)
    out = {name: getattr(sim.state, name).to_numpy()[start:start + count] for name in ("pos", "pos_lo", "vel", "omega")}
    for name in ("force", "torque", "sub_fz", "plate_fz", "plate_fz_sum", "xi_wall", "theta_wall"):
        out[name] = getattr(sim, name).to_numpy()[start:start + count]
    for key, value in sim.bonds.data.to_numpy().items():
        out[f"bond.{key}"] = value[first:first + bonds] - (start if key in ("i", "j") else 0)
    out.update(kinetic=sim.kinetic_energy(replica), bond_energy=sim.bond_energy(replica),
               walls=sim.wall_forces(replica), broken=sim.broken_bridges(replica),
               balance=sorted(sim.force_balance(replica).items()), plate=sim.plates[replica or 0].z)
    out.update({f"break.{k}": v for k, v in sim.breaks(replica).items()})
    snap = sim.snapshot(replica=replica)
    out.update({f"snap.{k}": getattr(snap, k) for k in ("pos", "vel", "omega", "bonds", "bond_intact", "plate_z")})
    return out


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    kind = lambda k: object if k.startswith("break.c") else None  # noqa: E731 - the criterion names
    different = [k for k in a if not np.array_equal(np.asarray(a[k], dtype=kind(k)), np.asarray(b[k], dtype=kind(k)))]
    assert different == []


@pytest.mark.parametrize("k", ["auto", 1])
def test_each_replica_steps_as_the_scene_alone_bit_for_bit(backend, k):
    """Three films (two seeds, one perturbed copy) pressed by plates at their own speeds until
    bridges break, in uneven runs, each damped its own way after the second run (as a scene's
    phases set it): every replica's particles, bridges, breaks, plate and diagnostics equal
    those of its film stepped alone, all steps in one launch (auto) and one step per launch."""
    from taichi_dem.integrate import Damping

    snaps = films()
    model, bridges, dt = model_and_step(snaps)
    together = simulation(snaps, model, bridges, dt, k)
    alone = [simulation([s], model, bridges, dt, k, [v]) for s, v in zip(snaps, SPEEDS)]
    assert (together.steps_per_launch > 1) == (k == "auto")
    pairs = together.nlist.pairs_numpy()
    replica = np.repeat(np.arange(3), [s.n for s in snaps])
    assert (replica[pairs[:, 0]] == replica[pairs[:, 1]]).all()  # no pair joins two replicas
    assert sum(a.nlist.n_pairs for a in alone) <= together.nlist.n_pairs
    for k_run, run in enumerate((3, 700, 1, 2296)):
        if k_run == 2:
            together.damping = [Damping(*d) for d in DAMPINGS]
            for sim, d in zip(alone, DAMPINGS):
                sim.damping = [Damping(*d)]
        for sim in (together, *alone):
            sim.run(run)
    assert together.rebuilds >= 2 and sum(a.broken_bridges() for a in alone) >= 1
    for r, sim in enumerate(alone):
        assert_same(particles(together, r), particles(sim))
    assert together.mean_plate_force(1) == alone[1].mean_plate_force()


def test_a_frozen_replica_stays_and_the_others_go_on(backend):
    """A replica whose scene is over is frozen: it does not move while the others step on as
    they would alone."""
    snaps = films()[:2]
    model, bridges, dt = model_and_step(films())
    together = simulation(snaps, model, bridges, dt, "auto")
    alone = simulation(snaps[1:], model, bridges, dt, "auto", SPEEDS[1:])
    together.run(500)
    alone.run(500)
    before = particles(together, 0)["pos"]
    together.freeze(0)
    together.run(800)
    alone.run(800)
    assert np.array_equal(particles(together, 0)["pos"], before)
    assert together.plates[0].v == 0.0
    assert_same(particles(together, 1), particles(alone))


def test_replicas_are_refused_when_they_do_not_fit(backend):
    """Counts that do not make up the state, a plate missing, a bond joining two replicas, boxes
    that differ: clear errors."""
    import dataclasses

    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.physics.walls import Plate
    from taichi_dem.snapshot import concatenate
    from taichi_dem.state import BondTable

    snaps = films()[:2]
    model, bridges, dt = model_and_step(films())
    joined, counts = concatenate(snaps)
    with pytest.raises(ValueError, match="do not make up"):
        Simulation(dem_state(joined, model), model, dt, replicas=[counts[0], counts[1] - 1])
    with pytest.raises(ValueError, match="as many plates"):
        Simulation(dem_state(joined, model), model, dt, plate=[Plate(1e3)], replicas=counts)
    across = dataclasses.replace(joined, bonds=np.concatenate([joined.bonds, [[0, counts[0]]]]),
                                 bond_intact=np.ones(joined.n_bonds + 1, bool),
                                 bond_r=np.append(joined.bond_r, 1e-9),
                                 bond_length0=np.full(joined.n_bonds + 1, np.nan))
    with pytest.raises(ValueError, match="one replica"):
        Simulation(dem_state(across, model), model, dt, bonds=BondTable.from_snapshot(across), bridges=bridges,
                   mode="bridges", replicas=counts)
    with pytest.raises(ValueError, match="lateral box"):
        concatenate([snaps[0], dataclasses.replace(snaps[1], box=snaps[1].box * [2, 1, 1])])


def test_simulation_for_makes_replicas_of_a_config(backend):
    """A list of snapshots (and plates) under a config: replicas with one model and the time step
    of all their radii and bridges, none longer than a replica's own; rigid replicas refused."""
    from taichi_dem.dem import simulation_for
    from taichi_dem.physics.walls import Plate

    snaps = list(films()[:2])
    sim, step = simulation_for(snaps, CONFIG, plate=[Plate(1e3), Plate(1e3)])
    assert sim.ranges == [(0, snaps[0].n), (snaps[0].n, snaps[0].n + snaps[1].n)]
    assert sim.bond_ranges == [(0, snaps[0].n_bonds), (snaps[0].n_bonds, snaps[0].n_bonds + snaps[1].n_bonds)]
    assert all(step.dt <= simulation_for(s, CONFIG, plate=Plate(1e3))[1].dt for s in snaps)
    rigid = CONFIG.model_copy(update={"dem": CONFIG.dem.model_copy(update={"mode": "rigid"})})
    with pytest.raises(ValueError, match="rigid"):
        simulation_for(snaps, rigid)

"""Many steps per launch (`taichi_dem.fused`): the same trajectory as one step per launch, bit
for bit, through neighbour rebuilds, sinter-bridge breaks, a moving plate, both wall models,
background and viscous damping and runs split anywhere; and the rule that chooses it."""
import numpy as np
import pytest

from taichi_dem.config import load_config, validate_config
from taichi_dem.inputs import load_input

from taichi_dem.dem import viscous_drag
from test_liggghts_nano_scene import SCENE


def film(count: int = 4, width_nm: float = 300.0):
    """A small bonded film of the default aggregates, ballistically deposited."""
    from taichi_dem.generation.aggregates import make_aggregates
    from taichi_dem.generation.deposition import film_of_aggregates

    cfg = validate_config({"aggregates": {"count": count}}).aggregates
    snap, _ = make_aggregates(cfg, 3)
    return film_of_aggregates(snap, (width_nm, width_nm), cfg.placement_factor, 3, 0.99)[0]


def simulation(snap, config, k, plate_speed):
    """The simulation of `snap` under `config` with k steps per launch, the plate 0.5 nm above
    the top of the particles and moving down at plate_speed (m/s)."""
    from taichi_dem.dem import simulation_for
    from taichi_dem.physics.walls import Plate
    from taichi_dem.units import Dim, to_kernel

    config = config.model_copy(update={"dem": config.dem.model_copy(update={"steps_per_launch": k})})
    top = float(np.max(snap.pos[:, 2] + snap.radius))
    plate = Plate(to_kernel(top + 0.5e-9, Dim.LENGTH), -to_kernel(plate_speed, Dim.VELOCITY))
    return simulation_for(snap, config, plate=plate)[0]


def state(sim) -> dict:
    """Everything a step carries, as arrays."""
    out = {k: v for k, v in sim.save_state().items() if not k.startswith("nlist.")}
    out["forces_now"] = sim.force.to_numpy()
    out["breaks"] = np.array([sorted(map(str, sim.breaks().items()))])
    return out


def assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    same = lambda x, y: np.array_equal(x, y, equal_nan=x.dtype.kind in "fc")  # noqa: E731 - NaN: not set
    different = [k for k in a if not same(np.asarray(a[k]), np.asarray(b[k]))]
    assert different == []


@pytest.mark.parametrize("scene", ["aggregate", "film"])
def test_fused_steps_equal_one_step_per_launch_bit_for_bit(backend, scene):
    """The LIGGGHTS-NANO aggregate (Hertz walls, bridges with the contact laws on bonded pairs,
    compression breaks, viscous drag) and a humid film (every pair law, pair-law walls with
    adhesion, background damping): pressed by a fast plate until bridges break and the list is
    rebuilt, stepped in uneven runs, the fused path and one step per launch agree in every
    number, the set-up's force evaluation included."""
    if scene == "aggregate":
        config = load_config(SCENE)
        snap, speed, runs = load_input(config), 50.0, [1, 7, 500, 1, 1800, 991]
    else:
        config = validate_config({"damping": {"viscous": "1e-12 kg/s", "viscous_phases": ["load"]}})
        snap, speed, runs = film(), 50.0, [3, 600, 1, 2996]
    fused, single = simulation(snap, config, "auto", speed), simulation(snap, config, 1, speed)
    assert fused.steps_per_launch > 1000 and single.steps_per_launch == 1
    assert_same(state(fused), state(single))  # the set-up's evaluation: one fused step of dt = 0
    for sim in (fused, single):
        sim.background_damping = 0.0 if scene == "aggregate" else 1e-4
        sim.viscous = viscous_drag(config, "unload" if scene == "aggregate" else "load")
        for steps in runs:
            sim.run(steps)
    assert fused.steps == single.steps == sum(runs)
    assert fused.rebuilds == single.rebuilds >= 2 and fused.broken_bridges() == single.broken_bridges() >= 1
    assert fused.plate.z == single.plate.z and fused.time == single.time
    assert fused.take_overlap() == single.take_overlap() > 0.0
    assert_same(state(fused), state(single))


def test_a_run_split_anywhere_is_one_run(backend):
    """The fused path stopped at arbitrary steps (frames, records, servo intervals) continues as
    if it had not stopped."""
    config = load_config(SCENE)
    snap = load_input(config)
    whole, split = simulation(snap, config, "auto", 20.0), simulation(snap, config, "auto", 20.0)
    whole.run(1200)
    for steps in (1, 2, 3, 194, 1000):
        split.run(steps)
    assert_same(state(whole), state(split))


def test_steps_per_launch_rule():
    """All the steps asked for (up to PARTICLE_STEPS particle-steps a launch) for small scenes on a
    CPU; one per launch for large scenes, on GPUs and for rigid bodies; a setting is taken as is."""
    from taichi_dem.fused import MAX_PARTICLES, PARTICLE_STEPS, steps_per_launch
    from taichi_dem.model import BRIDGES, RIGID, SINGLE

    assert steps_per_launch("auto", 31, "cpu", BRIDGES) == PARTICLE_STEPS // 31
    assert steps_per_launch("auto", MAX_PARTICLES, "cpu", SINGLE) == PARTICLE_STEPS // MAX_PARTICLES > 1
    assert steps_per_launch("auto", MAX_PARTICLES + 1, "cpu", BRIDGES) == 1
    assert steps_per_launch("auto", 31, "cuda", BRIDGES) == 1
    assert steps_per_launch("auto", 31, "cpu", RIGID) == steps_per_launch(64, 31, "cpu", RIGID) == 1
    assert steps_per_launch(64, 100_000, "cuda", BRIDGES) == 64


@pytest.mark.parametrize("value", [0, -1, 1.5, "fast"])
def test_bad_steps_per_launch_is_refused_naming_the_key(value):
    from taichi_dem.config import ConfigError

    with pytest.raises(ConfigError, match="steps_per_launch"):
        validate_config({"dem": {"steps_per_launch": value}})


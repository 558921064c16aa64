"""Relaxation of several films as replicas (`scenes.relax.relax_replicas`, docs/dem.md
"Replicas"): each film relaxes on its own replica of one simulation until it is at rest, frozen
while the others go on, and its result is that of the film relaxed alone, bit for bit, also when
killed and resumed from a checkpoint."""
import functools

import numpy as np
import pytest

from taichi_dem.config import validate_config
from taichi_dem.scenes import SceneResult
from test_compaction_replicas import Killed, snaps

CONFIG = validate_config({"dem": {"time_step_safety": 0.08, "perturbation": 1e-4},
                          "relax": {"background_damping": "200 1/ns", "kinetic_energy": "1e-23 J",
                                    "max_time": "1 ns", "record_every": 250},
                          "damping": {"viscous": "1e-12 kg/s", "viscous_phases": ["relax"]}})
SEEDS = [5, 6]  # each film's perturbation seed
# what describes the simulation of both (their time step from both films' bridges too) or the wall clock
SHARED = ("setup_s", "wall_s", "particle_steps_per_s", "neighbor_rebuilds", "steps_per_launch", "model", "replica",
          "replicas", "time_step")


@functools.cache
def alone():
    from taichi_dem.scenes.relax import relax

    configs = [CONFIG.model_copy(update={"dem": CONFIG.dem.model_copy(update={"perturbation_seed": seed})})
               for seed in SEEDS]
    return [relax(s, c) for s, c in zip(snaps(), configs)]


def assert_same(got, want) -> None:
    """A film relaxed together (a SceneResult) against alone (relax's tuple)."""
    want = SceneResult(*want)
    for key in ("pos", "vel", "omega", "bonds", "bond_intact"):
        assert np.array_equal(getattr(got.snapshot, key), getattr(want.snapshot, key), equal_nan=True), key
    for table in ("records", "breaks"):
        a, b = getattr(got, table), getattr(want, table)
        assert a.keys() == b.keys() and [k for k in a if not np.array_equal(a[k], b[k])] == [], table
    drop = lambda r: {k: v for k, v in r.items() if k not in SHARED}  # noqa: E731
    assert drop(got.results) == drop(want.results)
    assert got.results["time_step"]["dt_s"] == want.results["time_step"]["dt_s"]


def test_films_relaxed_together_equal_each_relaxed_alone(backend):
    """Two films of other particle counts, each with its own perturbation seed, relaxed together:
    each one's state, records (largest overlap included), breaks and results are those alone."""
    from taichi_dem.scenes.relax import relax_replicas

    together = relax_replicas(snaps(), CONFIG, perturbation_seeds=SEEDS)
    steps = [a[1]["steps"] for a in alone()]
    assert steps[0] != steps[1] and all(a[1]["relaxed"] for a in alone())  # one waited frozen
    assert all(np.all(a[2]["max_overlap_m"] > 0) for a in alone())
    for r, (got, want) in enumerate(zip(together, alone())):
        assert_same(got, want)
        assert (got.results["replica"], got.results["replicas"]) == (r, 2)
    # the seeds matter: swapped, the films are others
    swapped = relax_replicas(snaps(), CONFIG, perturbation_seeds=SEEDS[::-1])
    assert not np.array_equal(swapped[0].snapshot.pos, together[0].snapshot.pos)


def test_films_and_plates_must_match(backend):
    import dataclasses

    from taichi_dem.scenes.relax import relax_replicas

    with pytest.raises(ValueError, match="1 of 2 films have a plate; relax them all with a plate or none"):
        relax_replicas([snaps()[0], dataclasses.replace(snaps()[1], plate_z=50e-9)], CONFIG)
    with pytest.raises(ValueError, match="relax_replicas: 2 films, 1 frame sinks"):
        relax_replicas(snaps(), CONFIG, frames=[None])


@pytest.mark.slow  # about a minute: two set-ups and the checkpoints
def test_films_relaxed_together_resume_from_a_checkpoint_bit_for_bit(backend, tmp_path, monkeypatch):
    """Killed right after a checkpoint once one film is at rest and frozen, resumed: every film's
    result is the uninterrupted one."""
    from taichi_dem.checkpoint import Checkpoints
    from taichi_dem.scenes.relax import relax_replicas

    original = Checkpoints.write

    def write(self, arrays, meta):
        original(self, arrays, meta)
        if sum("results" in r for r in meta["replicas"]) == 1:
            raise Killed(meta)
    checkpoints = Checkpoints(tmp_path / "c.npz", 0.0, "c")
    with monkeypatch.context() as m:
        m.setattr(Checkpoints, "write", write)
        with pytest.raises(Killed):
            relax_replicas(snaps(), CONFIG, checkpoints=checkpoints, perturbation_seeds=SEEDS)
    resumed = relax_replicas(snaps(), CONFIG, checkpoints=checkpoints, perturbation_seeds=SEEDS)
    for got, want in zip(resumed, alone()):
        assert_same(got, want)

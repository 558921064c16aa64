"""Compaction of several films as replicas (`scenes.compaction.compact_replicas`, docs/dem.md
"Replicas"): each film's protocol on its own replica of one simulation, all stepped together, gives
the result of the film compacted alone, bit for bit, also when killed and resumed from a
checkpoint in the middle."""
import functools

import numpy as np
import pytest

from taichi_dem.config import validate_config

CONFIG = validate_config({
    "dem": {"time_step_safety": 0.08},
    "compaction": {"pressures": ["0.3 MPa"], "plate_speed": "20 m/s", "hold_time": "0.5 ns", "record_every": 500,
                   "relax": {"background_damping": "200 1/ns", "max_time": "1 ns", "record_every": 500}},
    "damping": {"viscous": "1e-12 kg/s", "viscous_phases": ["load"]}})
# wall-clock figures, and what describes the simulation (all replicas together): not a film's results
SHARED = ("setup_s", "wall_s", "particle_steps_per_s", "neighbor_rebuilds", "steps_per_launch", "model", "replica",
          "replicas")


@functools.cache
def snaps():
    """Two films of other seeds (other particle counts and structures, so their protocols part
    ways) of one radius (2.5 nm), so one model and time step whether compacted together or alone."""
    from taichi_dem.generation.aggregates import make_aggregates
    from taichi_dem.generation.deposition import film_of_aggregates

    cfg = validate_config({"aggregates": {"count": 4, "radius": {"kind": "monodisperse", "value": "2.5 nm"}}})
    cfg = cfg.aggregates
    return tuple(film_of_aggregates(make_aggregates(cfg, seed)[0], (300.0, 300.0), cfg.placement_factor, seed,
                                    0.99)[0] for seed in (3, 4))


@functools.cache
def alone():
    from taichi_dem.scenes.compaction import compact

    return [compact(s, CONFIG) for s in snaps()]


def assert_same_runs(got, want) -> None:
    """Two compactions' results per pressure: snapshot, records, breaks and results equal."""
    assert len(got) == len(want)
    for g, w in zip(got, want):
        for key in ("pos", "vel", "omega", "bonds", "bond_intact", "plate_z"):
            assert np.array_equal(getattr(g.snapshot, key), getattr(w.snapshot, key), equal_nan=True), key
        for table in ("records", "breaks"):
            a, b = getattr(g, table), getattr(w, table)
            assert a.keys() == b.keys()
            assert [k for k in a if not np.array_equal(np.asarray(a[k]), np.asarray(b[k]))] == [], table
        drop = lambda r: {k: v for k, v in r.items() if k not in SHARED}  # noqa: E731
        assert drop(g.results) == drop(w.results)


def test_films_compacted_together_equal_each_compacted_alone(backend):
    from taichi_dem.scenes.compaction import compact_replicas

    together = compact_replicas(snaps(), CONFIG)
    steps = [runs[0].results["steps"] for runs in alone()]
    assert snaps()[0].n != snaps()[1].n and steps[0] != steps[1]  # one waited frozen for the other
    assert all(runs[0].results["reached"] and runs[0].results["broken_bridges"] >= 0 for runs in alone())
    for r, (got, want) in enumerate(zip(together, alone())):
        assert_same_runs(got, want)
        assert (got[0].results["replica"], got[0].results["replicas"], want[0].results["replicas"]) == (r, 2, 1)


class Killed(Exception):
    """The process killed right after a checkpoint was written (its meta)."""


@pytest.mark.slow  # about 2 minutes: three set-ups and the checkpoints
def test_films_compacted_together_resume_from_a_checkpoint_bit_for_bit(backend, tmp_path, monkeypatch):
    """Killed right after a checkpoint (one every 0.2 s) early in loading, resumed, killed again
    once one film is done and waits frozen, resumed: every film's result is the uninterrupted
    one."""
    from taichi_dem.checkpoint import Checkpoints
    from taichi_dem.scenes.compaction import compact_replicas

    kills = [lambda meta: meta["step"] >= 3000, lambda meta: any("results" in r for r in meta["replicas"])]
    original = Checkpoints.write

    def write(self, arrays, meta):
        original(self, arrays, meta)
        if kills and kills[0](meta):
            kills.pop(0)
            raise Killed(meta)
    monkeypatch.setattr(Checkpoints, "write", write)
    checkpoints = Checkpoints(tmp_path / "c.npz", 0.2, "c")
    for _ in range(2):
        with pytest.raises(Killed) as killed:
            compact_replicas(snaps(), CONFIG, checkpoints=checkpoints)
    assert sum("results" in r for r in killed.value.args[0]["replicas"]) == 1  # one film done, one not
    resumed = compact_replicas(snaps(), CONFIG, checkpoints=checkpoints)
    for got, want in zip(resumed, alone()):
        assert_same_runs(got, want)


def test_films_and_frame_sinks_must_match(backend):
    """No film, or another number of frame sinks than films: a clear error before anything runs."""
    from taichi_dem.scenes.compaction import compact_replicas

    with pytest.raises(ValueError, match="at least one film"):
        compact_replicas([], CONFIG)
    with pytest.raises(ValueError, match="2 films, 1 frame sinks"):
        compact_replicas(snaps(), CONFIG, frames=[None])

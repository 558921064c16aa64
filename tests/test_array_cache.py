"""The on-disk cache of costly arrays (`taichi_dem.array_cache`): computed once per inputs and
source, read back exactly, recomputed when the entry is damaged or the inputs or the source
change, never half-written, nothing kept without the offline cache; the capillary table read
from it is the table computed afresh."""
import dataclasses

import numpy as np
import pytest

from taichi_dem import array_cache
from taichi_dem.backend import Backend


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A backend whose cache folder is tmp_path; returns the folder the entries go to."""
    backend = Backend("cpu", "f64", 1, str(tmp_path), True)
    monkeypatch.setattr(array_cache, "running_backend", lambda: backend)
    return tmp_path / "taichi_dem"


def counted(values):
    calls = []

    def compute():
        calls.append(1)
        return {"a": np.asarray(values, float), "b": np.arange(3)}
    return compute, calls


def test_computed_once_then_read_back_exactly(cache, tmp_path):
    source = tmp_path / "source.py"
    source.write_text("x = 1\n")
    compute, calls = counted([0.1, 1 / 3])
    first = array_cache.cached_arrays("t", {"k": 1}, str(source), compute)
    again = array_cache.cached_arrays("t", {"k": 1}, str(source), compute)
    assert len(calls) == 1 and first.keys() == again.keys()
    assert all(np.array_equal(first[k], again[k]) and first[k].dtype == again[k].dtype for k in first)
    assert [p.suffix for p in cache.iterdir()] == [".npz"]  # no temporary file left
    array_cache.cached_arrays("t", {"k": 2}, str(source), compute)  # other inputs
    source.write_text("x = 2\n")  # other source
    array_cache.cached_arrays("t", {"k": 1}, str(source), compute)
    assert len(calls) == 3


def test_a_damaged_entry_is_computed_again(cache, tmp_path):
    source = tmp_path / "source.py"
    source.write_text("")
    compute, calls = counted([2.0])
    array_cache.cached_arrays("t", {}, str(source), compute)
    (entry,) = cache.iterdir()
    entry.write_bytes(entry.read_bytes()[:40])
    assert np.array_equal(array_cache.cached_arrays("t", {}, str(source), compute)["a"], [2.0])
    assert len(calls) == 2
    assert np.array_equal(array_cache.cached_arrays("t", {}, str(source), compute)["a"], [2.0]) and len(calls) == 2


def test_nothing_is_kept_without_the_offline_cache(tmp_path, monkeypatch):
    backend = Backend("cpu", "f64", 1, str(tmp_path), False)
    monkeypatch.setattr(array_cache, "running_backend", lambda: backend)
    compute, calls = counted([1.0])
    for _ in range(2):
        array_cache.cached_arrays("t", {}, __file__, compute)
    assert len(calls) == 2 and not (tmp_path / "taichi_dem").exists()


def test_the_cached_capillary_table_is_the_computed_one(backend, cache):
    from taichi_dem.physics.capillary import CapillaryTable

    args = (np.array([1.5, 11.5]), 0.5, 0.25, 0.01, 8)
    fresh = CapillaryTable(*args)
    assert len(list(cache.iterdir())) == 1
    cached = CapillaryTable(*args)
    assert np.array_equal(fresh.values.to_numpy(), cached.values.to_numpy())
    assert dataclasses.asdict(fresh.grid) == dataclasses.asdict(cached.grid)
    other = CapillaryTable(np.array([1.5, 11.5]), 0.6, 0.25, 0.01, 8)  # another humidity: its own entry
    assert len(list(cache.iterdir())) == 2 and not np.array_equal(other.values.to_numpy(), fresh.values.to_numpy())

"""The relax scene end to end: a tiny film relaxed through the command line."""
import csv
import json
import os

import numpy as np

from taichi_dem.cli import main
from taichi_dem.config import embedded_config_path
from taichi_dem.snapshot import load_snapshot

PRECISION = os.environ.get("TAICHI_DEM_TEST_PRECISION", "f64")


def test_relax_small_film_comes_to_rest(backend, tmp_path):
    out = tmp_path / "relax"
    config = embedded_config_path("relax_small")
    assert main(["run", str(config), "--out", str(out), "--precision", PRECISION]) == 0
    result = json.loads((out / "results.json").read_text())["relax"]
    assert result["relaxed"] and result["kinetic_energy_J"] < result["kinetic_energy_threshold_J"]
    assert result["terms"] == ["repulsion", "capillary", "solvation", "damping", "tangential", "rolling"]
    assert 0 < result["time_step"]["safety"] <= 0.05 + 1e-12
    with open(out / "relax.csv") as f:
        rows = list(csv.DictReader(f))
    energy = np.array([float(r["kinetic_energy_J"]) for r in rows])
    assert energy[-1] < 0.1 * energy[0]
    assert max(float(r["max_overlap_m"]) for r in rows) < 0.72e-9  # cores never touch
    before, after = load_snapshot(out / "state_film.npz"), load_snapshot(out / "state_relax.npz")
    assert after.n == before.n and np.array_equal(after.bonds, before.bonds)
    moved = np.linalg.norm(after.pos - before.pos, axis=1)
    assert 0 < moved.max() < 20e-9  # the film settles, it does not fly apart
    assert (after.pos[:, 2] > 0).all()
    assert after.meta["step"] == result["steps"]
    analysed = json.loads((out / "results.json").read_text())["analysis"]
    assert 0.9 < analysed["porosity"]["porosity"] < 1.0 and analysed["particles"] == after.n
    assert 0 < analysed["pore_sizes"]["diameter_median_m"] < 100e-9

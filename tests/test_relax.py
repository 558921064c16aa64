"""The relax scene end to end: a tiny film relaxed through the command line."""
import csv
import json

import numpy as np
import pytest

from helpers import assert_plot
from taichi_dem.cli import main
from taichi_dem.config import embedded_config_path
from taichi_dem.snapshot import load_snapshot
from tolerance import PRECISION


def test_relax_small_film_comes_to_rest(backend, tmp_path):
    out = tmp_path / "relax"
    config = embedded_config_path("relax_small")
    assert main(["run", str(config), "--out", str(out), "--precision", PRECISION]) == 0
    result = json.loads((out / "results.json").read_text())["relax"]
    assert result["relaxed"] and result["kinetic_energy_J"] < result["kinetic_energy_threshold_J"]
    balance = result["force_balance"]
    assert balance["force_ratio"] < result["force_tolerance"] == 1.0  # measured 0.61
    assert balance["max_net_force_N"] == pytest.approx(balance["force_ratio"] * balance["typical_contact_force_N"])
    assert result["terms"] == ["repulsion", "capillary", "solvation", "damping", "tangential", "rolling"]
    assert result["model"]["plate"] == "not compiled (no plate in this scene)"
    assert result["model"]["van_der_waals"] == "not compiled (contact.van_der_waals = false)"
    assert result["model"]["sinter bridges"].startswith("compiled (dem.mode = bridges: ")
    assert 0 < result["time_step"]["safety"] <= 0.05 + 1e-12
    with open(out / "relax.csv") as f:
        rows = list(csv.DictReader(f))
    energy = np.array([float(r["kinetic_energy_J"]) for r in rows])
    assert energy[-1] < 0.1 * energy[0]
    assert max(float(r["max_overlap_m"]) for r in rows) < 0.72e-9  # cores never touch
    before, after = load_snapshot(out / "state_film.npz"), load_snapshot(out / "state_relax.npz")
    assert after.n == before.n and np.array_equal(after.bonds, before.bonds)
    assert_plot(out / "plots" / "film_side_relax.png", coloured=0.05)  # before and after, side by side
    assert "frames" not in result and not (out / "vtk" / "relax").exists()  # no frames asked for
    assert after.meta["step"] == result["steps"] and after.bond_intact.all()
    # at rest is close to a fixed point: relaxed again, the film is at rest within three checks
    # and moves by a fraction of what it moved to get there (measured: 1,500 steps, 0.30 nm
    # against 1.92 nm; a relax that stopped anywhere would move it as far again)
    from taichi_dem.config import load_config
    from taichi_dem.scenes.relax import relax

    cfg = load_config(config, [f"backend.precision='{PRECISION}'"])
    again, second, _, _ = relax(after, cfg)
    assert second["relaxed"] and second["steps"] <= 3 * cfg.relax.record_every
    moved = np.linalg.norm(after.pos - before.pos, axis=1)
    moved_again = np.linalg.norm(again.pos - after.pos, axis=1)
    assert moved.max() > 0.5e-9 and moved_again.max() < 0.25 * moved.max()
    # the analysed porosity against random points (scipy k-d trees) in the slab of the stated
    # definition: substrate to the 0.99 quantile of the particle tops (2 nm grid: measured
    # within 4.2e-4 of three such estimates, whose error is 3.1e-4)
    from taichi_dem.generation.deposition import monte_carlo_porosity

    analysed = json.loads((out / "results.json").read_text())["analysis"]
    porosity = analysed["porosity"]
    assert analysed["particles"] == after.n
    top = float(np.quantile(after.pos[:, 2] + after.radius, 0.99))
    assert porosity["evaluated_to_m"] == pytest.approx(top, rel=1e-12)
    mc, error = monte_carlo_porosity(after.pos * 1e9, after.radius * 1e9, tuple(after.box[:2] * 1e9), top * 1e9,
                                     400_000, seed=1)
    assert abs(porosity["porosity"] - mc) < 4 * error + 1e-3


def _pair(gap_nm: float):
    """Two free 2.5 nm particles at nominal gap gap_nm (adhesive), at rest, and a third far off."""
    from taichi_dem.snapshot import Snapshot

    pos = np.array([[50.0, 50.0, 50.0], [55.0 + gap_nm, 50.0, 50.0], [20.0, 20.0, 80.0]]) * 1e-9
    return Snapshot(pos=pos, radius=np.full(3, 2.5e-9), box=np.array([100.0, 100.0, 100.0]) * 1e-9)


def test_force_balance_of_a_stretched_pair(backend):
    """A pair held at 0.3 nm of gap pulls each particle with the pair force: the largest net force
    is the typical contact force (ratio 1); no walls, no wall imbalance."""
    from taichi_dem.config import validate_config
    from taichi_dem.dem import simulation_for

    sim, _ = simulation_for(_pair(0.3), validate_config({"dem": {"substrate": False}}))
    balance = sim.force_balance()
    force = float(np.linalg.norm(sim.f_pair.to_numpy()[0])) * 1e-6  # kernel force units -> N
    assert force > 0.1e-9  # the capillary bridge
    assert balance["max_net_force_N"] == pytest.approx(force, rel=1e-12)
    assert balance["force_ratio"] == pytest.approx(1.0, rel=1e-12) and balance["wall_imbalance"] == 0.0


def test_low_kinetic_energy_with_unbalanced_forces_is_not_rest(backend):
    """Below the kinetic-energy threshold from the first check, the stretched pair still pulls
    at the full pair force: not relaxed under a force tolerance, relaxed without one."""
    from taichi_dem.config import validate_config
    from taichi_dem.scenes.relax import relax

    base = {"dem": {"substrate": False}, "relax": {"kinetic_energy": "1e-15 J", "max_time": "20 ps",
                                                   "record_every": 10}}
    _, strict, _, _ = relax(_pair(0.3), validate_config({**base, "relax": {**base["relax"], "force_tolerance": 0.01}}))
    assert not strict["relaxed"] and strict["kinetic_energy_J"] < strict["kinetic_energy_threshold_J"]
    assert strict["force_balance"]["force_ratio"] > 0.5
    _, loose, _, _ = relax(_pair(0.3), validate_config({**base, "relax": {**base["relax"], "force_tolerance": 2.0}}))
    assert loose["relaxed"] and loose["steps"] == 10

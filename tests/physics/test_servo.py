"""The compaction servo holds the target from 1 kPa to 10 MPa (README: "within
compaction.hold_tolerance"), and says so only when it did: a hold that cannot meet its tolerance
and a film whose cores interpenetrate end the run with exit 1, a message naming the pressure and
what to change, and the state and records at the failure. Slow: three compactions of a small
film (about two minutes on two cores) and two failing runs."""
import csv
import json

import numpy as np
import pytest

from taichi_dem.cli import main
from taichi_dem.snapshot import load_snapshot

pytestmark = pytest.mark.slow

FILM = """
[run]
name = "servo"
seed = 5
stages = ["aggregates", "film", "compaction"]

[aggregates]
count = 10
cluster_size = 4

[aggregates.size]
kind = "monodisperse"
value = 20

[aggregates.radius]
kind = "monodisperse"
value = "{radius}"

[film]
width = ["150 nm", "150 nm"]
porosity_samples = 2000

[dem]
time_step_safety = 0.08

[compaction]
pressures = {pressures}
plate_speed = "20 m/s"
hold_time = "0.5 ns"
record_every = 500
{extra}

[compaction.relax]
background_damping = "200 1/ns"
max_time = "1 ns"
record_every = 500
"""
PRESSURES = (1e3, 1e5, 1e7)


def run_film(tmp_path, name, radius="3 nm", pressures='["1 kPa", "100 kPa", "10 MPa"]', extra=""):
    config = tmp_path / f"{name}.toml"
    config.write_text(FILM.format(radius=radius, pressures=pressures, extra=extra))
    out = tmp_path / name
    return main(["run", str(config), "--out", str(out)]), out


@pytest.fixture(scope="module")
def series(backend, tmp_path_factory):
    code, out = run_film(tmp_path_factory.mktemp("servo"), "series")
    assert code == 0
    return json.loads((out / "results.json").read_text())["compaction"]["runs"]


@pytest.mark.parametrize("k", range(len(PRESSURES)))
def test_hold_mean_is_the_target(series, k):
    run = series[k]
    assert run["pressure_target_Pa"] == PRESSURES[k]
    assert run["reached"] and run["hold_tolerance"] == 0.05
    assert run["hold_stress_mean_Pa"] == pytest.approx(PRESSURES[k], rel=0.05)
    assert run["hold_time_s"] >= 0.5e-9


@pytest.mark.parametrize("k", range(len(PRESSURES)))
def test_substrate_carries_what_the_plate_presses(series, k):
    """An independent measurement: over the hold the substrate pushes back with the plate's
    stress (static balance across the film) to within 5 % of the target at every pressure."""
    run = series[k]
    assert abs(run["hold_substrate_stress_mean_Pa"] - run["hold_stress_mean_Pa"]) < 0.05 * PRESSURES[k]
    assert run["hold_stress_imbalance"] < 0.05


def test_a_higher_pressure_compacts_more(series):
    heights = [run["film_height_m"] for run in series]
    assert heights[0] > heights[1] > heights[2]


def test_an_unmet_tolerance_is_an_error(backend, tmp_path, capsys):
    code, out = run_film(tmp_path, "strict", pressures='["100 kPa"]',
                         extra='hold_tolerance = 1e-7\nmax_time = "20 ns"')
    err = capsys.readouterr().err
    assert code == 1
    assert "compaction at 100000 Pa" in err and "hold_tolerance = 1e-07" in err and "averaged" in err
    assert "raise compaction.servo_time or compaction.max_time" in err
    assert "Traceback" not in err and "saved compaction.csv, broken_bridges.csv, state_failed.npz" in err
    with open(out / "compaction.csv") as f:
        phases = [r["phase"] for r in csv.DictReader(f)]
    assert phases[0] == "load" and phases[-1] == "hold"
    failed = load_snapshot(out / "state_failed.npz")
    assert failed.meta["failed"] and failed.meta["step"] > 0
    assert json.loads((out / "manifest.json").read_text())["attempts"][-1]["ended"].startswith("CompactionError")


def test_interpenetrating_cores_stop_the_run_with_the_state(backend, tmp_path, capsys):
    """A sparse film of 5 nm particles cannot carry 10 MPa: a column of three particles takes
    most of the load and its cores meet before the target."""
    code, out = run_film(tmp_path, "sparse", radius="5 nm", pressures='["10 MPa"]')
    err = capsys.readouterr().err
    assert code == 1 and "the particle cores interpenetrate" in err and "state_failed.npz" in err
    failed = load_snapshot(out / "state_failed.npz")
    assert np.isfinite(failed.pos).all() and failed.meta["scene"] == "compaction"
    with open(out / "compaction.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and all(r["phase"] == "load" for r in rows)

"""The 2D-to-3D mixing estimator: its fit on data with a known answer, the estimate from a CSV of
measured particles, and (slow) the study: calibrated on two seeds, the estimator's 95 % interval
holds the known 3D c_Het of the held-back seed's aggregates in at least 90 % of projections."""
import json

import numpy as np
import pytest

from taichi_dem.analysis.mixing import _predict, estimate, fit_calibration
from taichi_dem.cli import main
from taichi_dem.config import embedded_config_path

TRUE = (0.01, 1.0, 1.4)  # c_Het,3D = 0.01 + x + 1.4 x^2


def synthetic(rng, n):
    """Projections of a made-up world with the known quadratic, scatter growing with x as the
    real one does, and N_pc = 1.5 (2D cluster size)^1.2 with a log-normal scatter."""
    x = rng.uniform(0.0, 0.6, n)
    y = np.polyval(TRUE[::-1], x) + rng.normal(size=n) * (0.02 + 0.3 * x)
    size = rng.uniform(2.0, 10.0, n)
    n_pc = np.exp(np.log(1.5) + 1.2 * np.log(size) + 0.3 * rng.normal(size=n))
    return {"c_het_normalised": x, "c_het_3d": y, "cluster_size": size, "n_pc": n_pc}


def test_the_fit_recovers_a_known_correlation_and_its_intervals_hold(backend):
    rng = np.random.default_rng(1)
    fit = fit_calibration(synthetic(rng, 4000))
    for value, (low, high) in zip(TRUE, fit["c_het_3d"]["coefficients_ci"]):
        assert low < value < high
    low, high = fit["log_n_pc"]["coefficients_ci"][1]
    assert low < 1.2 < high
    fresh = synthetic(rng, 2000)
    inside = [(lo <= y <= hi) for x, y in zip(fresh["c_het_normalised"], fresh["c_het_3d"])
              for _, _, lo, hi in [_predict(fit["c_het_3d"], x)]]
    assert 0.93 < np.mean(inside) < 0.97  # a 95 % interval, within its sampling error


def test_estimate_from_a_csv_of_measured_particles(backend, tmp_path, capsys):
    """Four discs in a row A A B B, touching: 3 contacts, 1 heterogeneous, c_2D = 1.5, c_Het,2D =
    0.5, two 2D clusters of 2; the estimate is the calibration's curve there, with its interval;
    a CSV in nm reads the same; bad files are refused naming the file."""
    fit = fit_calibration(synthetic(np.random.default_rng(2), 3000))
    rows = ["x_nm,y_nm,radius_nm,component"] + [f"{10 * k},0,5,{c}" for k, c in enumerate("AABB")]
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "calibration.json").write_text(json.dumps(fit))
    result = estimate(tmp_path / "m.csv", tmp_path / "calibration.json")
    measured = result["measured"]
    assert (measured["contacts"], measured["heterogeneous_contacts"], measured["clusters"]) == (3, 1, 2)
    assert measured["c_het_normalised"] == pytest.approx(1 / 3)
    value, sigma, low, high = _predict(fit["c_het_3d"], 1 / 3)
    assert result["c_het_3d"] == {"value": value, "uncertainty": sigma, "interval": [low, high]}
    assert result["n_pc"]["interval"][0] < result["n_pc"]["value"] < result["n_pc"]["interval"][1]
    metres = tmp_path / "m_si.csv"
    metres.write_text("x,y,radius,component\n" + "".join(f"{k * 1e-8},0,5e-9,{c}\n" for k, c in enumerate("0011")))
    assert estimate(metres, fit)["measured"] == measured
    assert main(["mixing", "estimate", str(tmp_path / "m.csv"), "--calibration", str(tmp_path / "calibration.json")]) == 0
    assert json.loads(capsys.readouterr().out)["measured"] == measured
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="bad.csv: columns"):
        estimate(tmp_path / "bad.csv", fit)
    assert main(["mixing", "estimate", str(tmp_path / "m.csv"), "--calibration", str(tmp_path)]) == 1
    assert "no calibration" in capsys.readouterr().err


@pytest.mark.slow
def test_the_study_calibrated_on_two_seeds_holds_the_third(backend, tmp_path):
    """configs/studies/mixing_small.toml (N_pc 1-16, 30 aggregates, 8 directions, 3 seeds) through
    the sweep; calibrated on seeds 1 and 2 (`taichi-dem mixing calibrate`), the 95 % interval of
    every projection of seed 3 holds its aggregate's true 3D c_Het in at least 90 % of cases
    (measured 93 %) and at every N_pc in at least 80 %; the figures are drawn; one aggregate
    through `taichi-dem project` and `mixing estimate` gives the 2D values of its projections."""
    import csv

    from helpers import assert_plot
    from taichi_dem.snapshot import load_snapshot, save_snapshot
    from taichi_dem.sweep import load_sweep, run_sweep

    out = tmp_path / "study"
    status = run_sweep(load_sweep(embedded_config_path("studies/mixing_small")), out, workers=2, show_progress=False)
    assert all(s["status"] == "done" for s in status.values())
    assert main(["mixing", "calibrate", str(out), "--seeds", "1", "2"]) == 0
    calibration = json.loads((out / "mixing_calibration.json").read_text())
    assert calibration["seeds"] == [1, 2] and calibration["n_pc_values"] == [1, 2, 4, 8, 16]
    held = []
    for point in json.loads((out / "sweep.json").read_text())["points"]:
        if point["seed"] == 3:
            with open(out / "points" / point["key"] / "projections.csv") as f:
                held += list(csv.DictReader(f))
    inside = {}
    for row in held:
        x = float(row["c_het_normalised"])
        if np.isfinite(x):
            _, _, low, high = _predict(calibration["c_het_3d"], x)
            inside.setdefault(int(row["n_pc"]), []).append(low <= float(row["c_het_3d"]) <= high)
    assert np.mean([v for values in inside.values() for v in values]) >= 0.9
    assert all(np.mean(values) >= 0.8 for values in inside.values()), {k: np.mean(v) for k, v in inside.items()}
    assert_plot(out / "plots" / "c_het_3d_vs_n_pc.png")
    assert_plot(out / "plots" / "c_het_2d_vs_3d.png")
    point = next(p for p in json.loads((out / "sweep.json").read_text())["points"] if p["seed"] == 3)
    folder = out / "points" / point["key"]
    snap = load_snapshot(folder / "state_aggregates.npz")
    save_snapshot(snap.subset(snap.aggregate == 0), tmp_path / "one.npz")
    assert main(["project", str(tmp_path / "one.npz"), "--direction", "0,0,-1", "--out", str(tmp_path / "p")]) == 0
    projected = json.loads((tmp_path / "p" / "results.json").read_text())
    result = estimate(tmp_path / "p" / "state_particles.csv", out)
    assert result["measured"]["contacts"] == projected["contacts"]
    assert result["measured"]["c_het_normalised"] == pytest.approx(projected["c_het_normalised"], nan_ok=True)

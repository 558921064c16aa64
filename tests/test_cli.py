"""End-to-end runs of the command line (in process: one Taichi start per session)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from helpers import assert_plot
from taichi_dem.cli import main
from taichi_dem.snapshot import load_snapshot
from test_neighbors import reference_pairs
from tolerance import PRECISION

SMALL = ["--set", "run.stages=['particles', 'neighbors', 'export']", "--set", "particles.count=400",
         "--set", "particles.box=['80 nm', '80 nm', '60 nm']"]


def run(tmp_path, name="run", *extra):
    out = tmp_path / name
    code = main(["run", "--out", str(out), "--precision", PRECISION, *SMALL, *extra])
    return code, out


def test_quickstart_run_folder(backend, tmp_path):
    code, out = run(tmp_path)
    assert code == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert [s["name"] for s in manifest["stages"]] == ["particles", "neighbors", "export"]
    assert all(s["completed"] and s["wall_s"] >= 0 for s in manifest["stages"])
    assert manifest["seed"] == 42 and manifest["backend"]["arch"] == "cpu"
    assert manifest["backend"]["precision"] == PRECISION
    assert manifest["config"]["particles"]["count"] == 400 and "finished_utc" in manifest
    for name in ("state_particles.npz", "state_neighbors.npz", "state_export.npz", "results.json", "log.txt",
                 "vtk/particles.vtp", "vtk/particles.pvd", "state.data"):
        assert (out / name).is_file(), name
    assert not list(out.rglob("*.tmp"))
    # the reported pair count is the brute-force one for the saved particles
    snap = load_snapshot(out / "state_neighbors.npz")
    results = json.loads((out / "results.json").read_text())
    expected = reference_pairs(snap.pos * 1e9, snap.radius * 1e9, snap.box * 1e9, 1.6)
    assert results["neighbors"]["pairs"] == len(expected) > 0
    assert "stage export: done" in (out / "log.txt").read_text()


def test_existing_folder_is_refused(backend, tmp_path, capsys):
    assert run(tmp_path)[0] == 0
    before = (tmp_path / "run" / "manifest.json").read_text()
    code, _ = run(tmp_path)
    assert code == 1 and "exists and is not empty" in capsys.readouterr().err
    assert (tmp_path / "run" / "manifest.json").read_text() == before


def test_resume_skips_completed_stages(backend, tmp_path):
    _, out = run(tmp_path)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["stages"] = manifest["stages"][:2]  # as if the run stopped before export
    (out / "manifest.json").write_text(json.dumps(manifest))
    (out / "vtk" / "particles.vtp").unlink()
    first = load_snapshot(out / "state_particles.npz")
    code, _ = run(tmp_path, "run", "--resume")
    assert code == 0
    stages = json.loads((out / "manifest.json").read_text())["stages"]
    assert [s.get("resumed", False) for s in stages] == [True, True, False]
    assert (out / "vtk" / "particles.vtp").is_file()
    np.testing.assert_array_equal(load_snapshot(out / "state_particles.npz").pos, first.pos)


def test_resume_with_another_config_is_refused(backend, tmp_path, capsys):
    run(tmp_path)
    code, _ = run(tmp_path, "run", "--resume", "--set", "neighbors.skin=0.2 nm")
    assert code == 1 and "config differs" in capsys.readouterr().err


def test_overwrite(backend, tmp_path, capsys):
    run(tmp_path)
    assert run(tmp_path, "run", "--overwrite", "--seed", "3")[0] == 0
    assert json.loads((tmp_path / "run" / "manifest.json").read_text())["seed"] == 3
    stranger = tmp_path / "notarun"
    stranger.mkdir()
    (stranger / "thesis.tex").write_text("keep me")
    code, _ = run(tmp_path, "notarun", "--overwrite")
    assert code == 1 and "not a taichi-dem run folder" in capsys.readouterr().err
    assert (stranger / "thesis.tex").read_text() == "keep me"


def test_same_seed_same_result(backend, tmp_path):
    _, a = run(tmp_path, "a")
    _, b = run(tmp_path, "b")
    _, c = run(tmp_path, "c", "--seed", "43")
    sa, sb, sc = (load_snapshot(p / "state_export.npz") for p in (a, b, c))
    np.testing.assert_array_equal(sa.pos, sb.pos)
    np.testing.assert_array_equal(sa.radius, sb.radius)
    assert json.loads((a / "results.json").read_text())["neighbors"]["pairs"] == \
        json.loads((b / "results.json").read_text())["neighbors"]["pairs"]
    assert not np.array_equal(sa.pos, sc.pos)


def test_bad_config_exits_2(backend, tmp_path, capsys):
    assert main(["run", "--out", str(tmp_path / "x"), "--set", "particles.count=0"]) == 2
    assert "particles.count" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_export_and_import(backend, tmp_path, capsys):
    _, out = run(tmp_path)
    assert main(["export", str(out), "--vtk", str(tmp_path / "vtk"), "--lammps", str(tmp_path / "s.data"),
                 "--atom-style", "sphere"]) == 0
    assert (tmp_path / "vtk" / "particles.vtp").is_file()
    assert main(["import", str(tmp_path / "s.data"), "--out", str(tmp_path / "s.npz")]) == 0
    original = load_snapshot(out / "state_export.npz")
    back = load_snapshot(tmp_path / "s.npz")
    np.testing.assert_allclose(back.pos, original.pos, rtol=1e-12)
    assert main(["export", str(tmp_path / "nothing")]) == 2
    assert main(["export", str(tmp_path / "nothing"), "--vtk", str(tmp_path / "v2")]) == 1


def test_info(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "taichi-dem" in out and "backends" in out and "cpu" in out and "cache" in out


def test_gpu_request_without_gpu_is_clear():
    from taichi_dem.backend import BackendError, available_archs, resolve_arch

    if available_archs() != ["cpu"]:
        pytest.skip("this machine has a GPU backend")
    with pytest.raises(BackendError, match="no GPU backend"):
        resolve_arch("gpu")
    with pytest.raises(BackendError, match="not available"):
        resolve_arch("cuda")


def test_console_script_f32_subprocess(tmp_path):
    """`python -m taichi_dem` in its own process, in float32: same pairs as the f64 reference."""
    out = tmp_path / "f32"
    proc = subprocess.run([sys.executable, "-m", "taichi_dem", "run", "--out", str(out), "--precision", "f32",
                           *SMALL], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    snap = load_snapshot(out / "state_neighbors.npz")
    results = json.loads((out / "results.json").read_text())
    assert results["neighbors"]["pairs"] == len(reference_pairs(snap.pos * 1e9, snap.radius * 1e9,
                                                                snap.box * 1e9, 1.6))


@pytest.mark.parametrize("name", ["aggregates", "aggregates_mixed"])
def test_aggregate_configs_run(backend, tmp_path, name):
    from pathlib import Path

    config = Path(__file__).parent.parent / "configs" / f"{name}.toml"
    out = tmp_path / name
    assert main(["run", str(config), "--out", str(out), "--precision", PRECISION,
                 "--set", "aggregates.count=30"]) == 0
    results = json.loads((out / "results.json").read_text())["aggregates"]
    assert results["aggregates"] == 30 and results["law_error_max"] < 1e-6
    snap = load_snapshot(out / "state_aggregates.npz")
    assert snap.n == results["particles"] and snap.n_bonds == results["bridges"] >= snap.n - 30
    assert (snap.cluster >= 0).all() and (snap.aggregate >= 0).all()
    for name_ in ("aggregates.csv", "vtk/particles.vtp", "vtk/particles_bonds.vtp"):
        assert (out / name_).is_file(), name_
    assert_plot(out / "plots" / "aggregates_rg.png", colours=["r"])  # the fit
    assert_plot(out / "plots" / "aggregates_sizes.png", coloured=0.02)  # the sampled histogram
    bonds = snap.bonds[snap.bond_intact]
    het = snap.component[bonds[:, 0]] != snap.component[bonds[:, 1]]
    assert results["coordination"]["heterogeneous"] == pytest.approx(2 * het.sum() / snap.n, rel=1e-12)
    assert results["coordination"]["bonded"] == pytest.approx(2 * len(bonds) / snap.n, rel=1e-12)
    assert (het.sum() > 0) == ("c_het_predicted" in results)  # two components mix, one has no A-B bond


@pytest.mark.slow
def test_default_main_job(backend, tmp_path):
    """`taichi-dem run` with no config: the embedded quickstart, end to end; fewer aggregates at the
    same density in a smaller box, a faster plate and a lower pressure keep the test quick (the
    full job takes a few minutes on 2 cores)."""
    out = tmp_path / "quickstart"
    assert main(["run", "--out", str(out), "--precision", PRECISION, "--set", "aggregates.count=10", "--set",
                 "film.width=[\"250 nm\", \"250 nm\"]", "--set", "compaction.plate_speed=50 m/s", "--set",
                 "compaction.pressures=[\"0.3 MPa\"]"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert [s["name"] for s in manifest["stages"]] == ["aggregates", "film", "compaction", "analysis", "export"]
    results = json.loads((out / "results.json").read_text())
    assert results["aggregates"]["aggregates"] == 10
    assert 0.9 < results["film"]["porosity"] < 0.995
    run = results["compaction"]["runs"][0]
    assert run["reached"] and run["relaxed"] and run["hold_stress_relative_error"] < 0.05
    assert run["film_height_m"] < run["film_height_before_m"]
    grid = results["analysis"]["porosity"]
    assert grid["film_height_m"] == pytest.approx(run["film_height_m"])
    assert grid["porosity"] < results["film"]["porosity"] - 0.02  # compacted
    coordination = results["analysis"]["coordination"]
    assert coordination["bridges"]["broken"] == run["broken_bridges"]
    for name in ("vtk/particles.pvd", "porosity_profile.csv", "coordination.csv", "compaction.csv",
                 "broken_bridges.csv"):
        assert (out / name).is_file(), name
    assert_plot(out / "plots" / "porosity_profile.png", colours=["r", "b"])
    assert_plot(out / "plots" / "compaction_stress.png", colours=["C0"])


def test_diffusive_method_run(backend, tmp_path):
    from pathlib import Path

    config = Path(__file__).parent.parent / "configs" / "aggregates.toml"
    out = tmp_path / "dlca"
    assert main(["run", str(config), "--out", str(out), "--precision", PRECISION,
                 "--set", "aggregates.method=diffusive", "--set", "aggregates.count=10",
                 "--set", "aggregates.diffusive.particles=300"]) == 0
    results = json.loads((out / "results.json").read_text())["aggregates"]
    assert results["method"] == "diffusive" and results["aggregates"] <= 10 and results["particles"] == 300
    assert results["diffusive"]["sweeps"] > 0
    assert_plot(out / "plots" / "aggregates_sizes.png", coloured=0.02)

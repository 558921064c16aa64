"""Sweeps on Dask (taichi_dem.sweep, docs/sweeps.md): a 3 x 2 sweep of tiny configs on a
LocalCluster of 2 worker processes. The table equals the point folders' results; a value the
config refuses fails its point and the others finish; an interrupted point is continued by
--resume and the finished ones are not run again; an unknown key is refused before any work.
The tests that run the sweep start Dask workers (about 50 s together): marked slow."""
import json
import math

import matplotlib.image
import pytest

from tolerance import PRECISION

BASE = f"""
[run]
name = "tiny"
stages = ["aggregates", "film", "analysis"]
[backend]
threads = 1
precision = "{PRECISION}"
[aggregates]
count = 4
[film]
width = ["250 nm", "250 nm"]
porosity_samples = 2000
[analysis]
grid_spacing = "2 nm"
pore_sizes = false
[analysis.resistance]
enabled = false
"""
SWEEP = """
base = "tiny.toml"
seeds = [1, 2]
[axes]
"aggregates.count" = [3, 5, -1]
"""


def write_sweep(folder, text=SWEEP):
    (folder / "tiny.toml").write_text(BASE)
    (folder / "sweep.toml").write_text(text)
    return folder / "sweep.toml"


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    from taichi_dem.sweep import load_sweep, run_sweep

    folder = tmp_path_factory.mktemp("sweep")
    plan = load_sweep(write_sweep(folder))
    status = run_sweep(plan, folder / "out", workers=2, show_progress=False)
    return plan, status, folder / "out"


@pytest.mark.slow
def test_the_table_is_the_point_folders(swept):
    from taichi_dem.analysis.sweep_report import HEADLINES, lookup, table

    plan, status, out = swept
    assert [p.key for p in plan.points] == ["count=3_seed=1", "count=3_seed=2", "count=5_seed=1", "count=5_seed=2",
                                            "count=-1_seed=1", "count=-1_seed=2"]
    rows = {r["point"]: r for r in table(out)}
    header = (out / "sweep.csv").read_text().splitlines()[0].split(",")
    assert len((out / "sweep.csv").read_text().splitlines()) == 1 + len(plan.points)
    for p in plan.points[:4]:
        assert status[p.key]["status"] == "done"
        results = json.loads((out / "points" / p.key / "results.json").read_text())
        manifest = json.loads((out / "points" / p.key / "manifest.json").read_text())
        assert manifest["seed"] == p.seed and manifest["config"]["aggregates"]["count"] == p.values["aggregates.count"]
        row = rows[p.key]
        assert row["aggregates.count (number)"] == p.values["aggregates.count"] and row["seed"] == p.seed
        for column, path in HEADLINES.items():
            value = lookup(results, path)
            assert row[column] == value or (value is None and math.isnan(row[column])), column
        assert row["porosity"] == results["analysis"]["porosity"]["porosity"] and 0.5 < row["porosity"] < 1
        assert row["wall_s"] == pytest.approx(sum(s["wall_s"] for s in manifest["stages"]))
    assert {"porosity", "film_height_m", "coordination_total", "wall_s", "seed"} <= set(header)
    assert rows["count=3_seed=1"]["particles"] != rows["count=5_seed=1"]["particles"]  # the axis reached the run
    assert rows["count=3_seed=1"]["porosity"] != rows["count=3_seed=2"]["porosity"]  # so did the seed
    image = matplotlib.image.imread(out / "plots" / "porosity_vs_aggregates.count.png")
    assert image.shape[0] > 200 and image.shape[1] > 200 and image[..., :3].std() > 0.05  # drawn, not blank


@pytest.mark.slow
def test_sweep_report_rebuilds_the_table_from_the_points(swept, capsys):
    from taichi_dem.cli import main

    _, _, out = swept
    before = (out / "sweep.csv").read_text()
    (out / "sweep.csv").unlink()
    assert main(["sweep-report", str(out)]) == 0
    assert (out / "sweep.csv").read_text() == before
    assert str(out / "sweep.csv") in capsys.readouterr().out
    assert main(["sweep-report", str(out / "points")]) == 1  # not a sweep folder: said so
    assert "no sweep.json" in capsys.readouterr().err


@pytest.mark.slow
def test_a_refused_value_fails_its_point_and_the_rest_finish(swept):
    plan, status, out = swept
    for key in ("count=-1_seed=1", "count=-1_seed=2"):
        assert status[key]["status"] == "failed"
        assert "aggregates.count" in status[key]["error"]
        assert not (out / "points" / key).exists()  # refused before it ran
    assert sum(s["status"] == "done" for s in status.values()) == 4
    csv = (out / "sweep.csv").read_text()
    assert "count=-1_seed=1,failed," in csv
    assert json.loads((out / "sweep.json").read_text())["status"]["count=-1_seed=2"]["status"] == "failed"


@pytest.mark.slow
def test_resume_reruns_the_interrupted_point_only(swept):
    from taichi_dem.sweep import SweepError, load_sweep, run_sweep

    plan, _, out = swept
    killed = out / "points" / "count=5_seed=2"
    manifest = json.loads((killed / "manifest.json").read_text())
    finished_results = (killed / "results.json").read_text()
    manifest.pop("finished_utc")  # as a kill during its analysis leaves it: two stages done
    manifest["stages"] = manifest["stages"][:2]
    (killed / "manifest.json").write_text(json.dumps(manifest))
    (killed / "state_analysis.npz").unlink()
    attempts = {p.key: _attempts(out, p.key) for p in plan.points[:4]}
    with pytest.raises(SweepError, match="not empty"):
        run_sweep(plan, out, workers=1, show_progress=False)
    status = run_sweep(plan, out, workers=1, resume=True, show_progress=False)
    assert _attempts(out, "count=5_seed=2") == attempts["count=5_seed=2"] + 1
    for key in ("count=3_seed=1", "count=3_seed=2", "count=5_seed=1"):
        assert _attempts(out, key) == attempts[key] and status[key].get("skipped")
    again = json.loads((killed / "manifest.json").read_text())
    assert "finished_utc" in again and [s["name"] for s in again["stages"]] == ["aggregates", "film", "analysis"]
    assert again["stages"][0].get("resumed")  # continued from its stages, not started again
    assert json.loads((killed / "results.json").read_text())["analysis"] == json.loads(finished_results)["analysis"]
    other = load_sweep(write_sweep(out.parent, SWEEP.replace("[3, 5, -1]", "[3, 5]")))
    with pytest.raises(SweepError, match="another sweep"):
        run_sweep(other, out, resume=True, show_progress=False)


def _attempts(out, key):
    return len(json.loads((out / "points" / key / "manifest.json").read_text())["attempts"])


@pytest.mark.parametrize("text, message", [
    (SWEEP.replace('"aggregates.count"', '"aggregates.cont"'), "no key 'cont' in \\[aggregates\\]; allowed: "),
    (SWEEP + '[set]\n"film.widht" = 3\n', "'film.widht'"),
    (SWEEP.replace("seeds", "seed"), "seed"),
    ('base = "tiny.toml"\n[axes]\n"aggregates.count" = []\n', "aggregates.count"),
    ('combine = "zip"\n' + SWEEP + '"run.name" = ["a"]\n', "one length"),
    (SWEEP.replace("[3, 5, -1]", "[3, 3]"), "appear twice"),
])
def test_bad_sweep_files_are_refused_before_any_work(tmp_path, text, message):
    from taichi_dem.config import ConfigError
    from taichi_dem.sweep import load_sweep

    with pytest.raises(ConfigError, match=message) as err:
        load_sweep(write_sweep(tmp_path, text))
    assert "sweep.toml" in str(err.value)


def test_sweep_cli_refuses_an_unknown_key_with_exit_2(tmp_path, capsys):
    from taichi_dem.cli import main

    path = write_sweep(tmp_path, SWEEP.replace('"aggregates.count"', '"aggregates.cont"'))
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "aggregates.cont" in capsys.readouterr().err and not (tmp_path / "out").exists()
    assert main(["sweep", str(write_sweep(tmp_path)), "--dry-run"]) == 2  # the -1 points
    printed = capsys.readouterr().out
    assert "count=3_seed=1: ok" in printed and "count=-1_seed=1: invalid config" in printed


def test_batch_jobs_book_the_points_threads_and_run_one_point_each():
    import importlib

    import dask

    importlib.import_module("dask_jobqueue")  # loads its config defaults before the test changes them

    from taichi_dem.sweep import jobqueue_cluster

    with dask.config.set({"jobqueue.slurm.memory": "4GB"}):
        cluster = jobqueue_cluster("slurm", 4)
        try:
            script = cluster.job_script()
        finally:
            cluster.close()
    assert "--cpus-per-task=4" in script and "--nthreads 1" in script
    with pytest.raises(ValueError, match="jobqueue.yaml"):  # dask-jobqueue sets no memory by default
        jobqueue_cluster("slurm", 4)
    with pytest.raises(ValueError, match="allowed are local, slurm, pbs"):
        jobqueue_cluster("lsf", 1)


def test_a_sweep_of_seeds_alone_is_an_ensemble(tmp_path):
    from taichi_dem.sweep import load_sweep

    plan = load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\nseeds = [4, 5, 6]\ncombine = "zip"\n'))
    assert [(p.key, p.seed, p.config["run"]["seed"]) for p in plan.points] == [
        ("seed=4", 4, 4), ("seed=5", 5, 5), ("seed=6", 6, 6)]
    one = load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\n'))  # the base's own seed
    assert [p.seed for p in one.points] == [one.points[0].config["run"]["seed"]] and len(one.points) == 1


def test_zip_pairs_the_axes_and_product_crosses_them(tmp_path):
    from taichi_dem.sweep import load_sweep

    axes = '[axes]\n"aggregates.count" = [3, 5]\n"compaction.pressures" = [["1 MPa"], ["0.1 MPa", "10 MPa"]]\n'
    zipped = load_sweep(write_sweep(tmp_path, f'base = "tiny.toml"\ncombine = "zip"\n{axes}'))
    crossed = load_sweep(write_sweep(tmp_path, f'base = "tiny.toml"\n{axes}'))
    assert [p.key for p in zipped.points] == ["count=3_pressures=1MPa_seed=0", "count=5_pressures=0.1MPa+10MPa_seed=0"]
    assert len(crossed.points) == 4
    last = zipped.points[1].config
    assert last["aggregates"]["count"] == 5 and last["compaction"]["pressures"] == ["0.1 MPa", "10 MPa"]
    assert last["film"]["width"] == ["250 nm", "250 nm"]  # the base reached the point


def test_one_at_a_time_varies_each_knob_alone_on_the_reference(tmp_path):
    """A knob study: the reference with every seed, then each axis value alone (the other axes
    at the base's value) with the knob seeds."""
    from taichi_dem.sweep import load_sweep

    plan = load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\ncombine = "one_at_a_time"\nseeds = [1, 2, 3]\n'
                                  'knob_seeds = [1]\n[set]\n"film.porosity_samples" = 3000\n[axes]\n'
                                  '"aggregates.count" = [3, 5]\n"analysis.grid_spacing" = ["1 nm"]\n'))
    assert [p.key for p in plan.points] == ["reference_seed=1", "reference_seed=2", "reference_seed=3",
                                            "count=3_seed=1", "count=5_seed=1", "grid_spacing=1nm_seed=1"]
    configs = {p.key: p.config for p in plan.points}
    assert configs["reference_seed=2"]["aggregates"]["count"] == 4 and configs["reference_seed=2"]["run"]["seed"] == 2
    assert configs["count=5_seed=1"]["aggregates"]["count"] == 5
    assert configs["count=5_seed=1"]["analysis"]["grid_spacing"] == "2 nm"  # the other knob at the base value
    assert configs["grid_spacing=1nm_seed=1"]["analysis"]["grid_spacing"] == "1 nm"
    assert all(c["film"]["porosity_samples"] == 3000 for c in configs.values())
    crossed = load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\ncombine = "one_at_a_time"\nseeds = [1, 2]\n'
                                     'knob_seeds = [1]\n[cross]\n"compaction.pressures" = [["1 MPa"], ["10 MPa"]]\n'
                                     '[axes]\n"aggregates.count" = [3]\n'))
    assert [p.key for p in crossed.points] == [
        "pressures=1MPa_reference_seed=1", "pressures=1MPa_reference_seed=2", "pressures=1MPa_count=3_seed=1",
        "pressures=10MPa_reference_seed=1", "pressures=10MPa_reference_seed=2", "pressures=10MPa_count=3_seed=1"]
    assert crossed.axes == ("compaction.pressures", "aggregates.count")
    assert crossed.points[5].config["compaction"]["pressures"] == ["10 MPa"]
    for text in ('knob_seeds = [1]\n', '[cross]\n"aggregates.count" = [3]\n',
                 'combine = "one_at_a_time"\n[cross]\n"aggregates.count" = [3]\n[axes]\n"aggregates.count" = [5]\n'):
        with pytest.raises(Exception, match="knob_seeds|cross"):
            load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\n' + text))


def test_the_table_of_a_knob_study_has_every_knobs_column(tmp_path):
    """A one_at_a_time row sets one axis: the table has every axis column, empty in the other rows."""
    import csv

    from taichi_dem.analysis.sweep_report import write_report
    from taichi_dem.sweep import _record, load_sweep

    plan = load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\ncombine = "one_at_a_time"\n[axes]\n'
                                  '"aggregates.count" = [3]\n"analysis.grid_spacing" = ["1 nm", "3 nm"]\n'))
    _record(tmp_path / "out", plan, {})
    write_report(tmp_path / "out")
    with open(tmp_path / "out" / "sweep.csv") as f:
        rows = {r["point"]: r for r in csv.DictReader(f)}
    assert float(rows["grid_spacing=3nm_seed=0"]["analysis.grid_spacing [nm]"]) == 3.0
    assert rows["grid_spacing=3nm_seed=0"]["aggregates.count"] == ""
    assert rows["count=3_seed=0"]["aggregates.count"] == "3" and rows["reference_seed=0"]["aggregates.count"] == ""


def test_a_preset_axis_sets_the_presets_values_over_the_base(tmp_path):
    from taichi_dem.config import preset_table
    from taichi_dem.sweep import load_sweep

    plan = load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\ncombine = "one_at_a_time"\n'
                                  '[axes]\n"run.preset" = ["fast"]\n'))
    fast = preset_table("fast")["dem"]["time_step_safety"]
    reference, preset = (p.config for p in plan.points)
    assert reference["dem"]["time_step_safety"] == 0.05 != fast  # the base's
    assert preset["dem"]["time_step_safety"] == fast and preset["run"]["preset"] == "fast"


def test_axis_columns_hold_numbers_in_one_unit(tmp_path):
    """A quantity axis becomes a number in the unit the config displays it in, whatever unit each
    value was written in; a list counts by its last item; a text axis has no number."""
    from taichi_dem.analysis.sweep_report import table
    from taichi_dem.sweep import _record, load_sweep

    plan = load_sweep(write_sweep(tmp_path, 'base = "tiny.toml"\ncombine = "zip"\n[axes]\n'
                                  '"compaction.pressures" = [["1 MPa"], ["100 kPa"], ["0.1 MPa", "2e7 Pa"]]\n'
                                  '"compaction.series" = ["independent", "independent", "sequential"]\n'))
    _record(tmp_path / "out", plan, {})
    rows = table(tmp_path / "out")
    assert [r["compaction.pressures [MPa]"] for r in rows] == [1.0, 0.1, 20.0]
    assert [r["status"] for r in rows] == ["not run"] * 3 and math.isnan(rows[0]["porosity"])
    assert rows[2]["compaction.series"] == "sequential" and "compaction.series (number)" not in rows[0]


@pytest.mark.slow
def test_a_point_of_another_precision_runs_in_a_process_of_its_own(backend, tmp_path):
    """Taichi cannot change precision inside a process: a worker running one precision hands a
    point of another to `taichi-dem run`, and the point's manifest shows the precision it ran in."""
    from taichi_dem.sweep import load_sweep, run_point

    other = "f32" if backend.precision != "f32" else "f64"
    plan = load_sweep(write_sweep(tmp_path, f'base = "tiny.toml"\n[set]\n"backend.precision" = "{other}"\n'))
    folder = tmp_path / "points" / plan.points[0].key
    result = run_point(plan.points[0].config, str(folder), "test", str(tmp_path / "logs" / "point.txt"))
    assert result["status"] == "done", result["error"]
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["backend"]["precision"] == other and "finished_utc" in manifest
    assert (folder / "results.json").exists() and not list(tmp_path.glob("points/.*.toml"))


@pytest.mark.slow
def test_a_sweep_interrupted_mid_point_resumes_that_point_only(tmp_path):
    """SIGINT while the second point runs: exit 130 with the resume command; --resume runs that
    point again (continuing its completed stages) and leaves the finished one alone."""
    import os
    import signal
    import subprocess
    import sys
    import time

    path = write_sweep(tmp_path, SWEEP.replace("[3, 5, -1]", "[3, 12]").replace("seeds = [1, 2]", "seeds = [1]"))
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "taichi_dem", "sweep", str(path), "--out", str(out), "--workers", "1"]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env={**os.environ, "COLUMNS": "200"})
    first, second = out / "points" / "count=3_seed=1", out / "points" / "count=12_seed=1"
    deadline = time.monotonic() + 300
    while not (second / "manifest.json").exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 130, err[-2000:]
    assert "--resume" in err and "keeps the finished points" in err
    assert _attempts(out, "count=3_seed=1") == 1 and "finished_utc" in json.loads((first / "manifest.json").read_text())
    assert "finished_utc" not in json.loads((second / "manifest.json").read_text())
    done = subprocess.run(argv + ["--resume"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert _attempts(out, "count=3_seed=1") == 1 and _attempts(out, "count=12_seed=1") == 2
    assert "finished_utc" in json.loads((second / "manifest.json").read_text())
    assert "count=12_seed=1,done," in (out / "sweep.csv").read_text()


def test_seeds_as_replicas_make_one_point_of_run_replicas(tmp_path):
    """replicas = true: each point's seeds are the replicas of one run (run.replicas, run.seed
    the first); seeds that are not s, s + 1, ... are refused, naming the key."""
    from taichi_dem.config import ConfigError
    from taichi_dem.sweep import load_sweep

    text = 'base = "tiny.toml"\nseeds = [4, 5, 6]\nreplicas = true\n[axes]\n"aggregates.count" = [3, 5]\n'
    plan = load_sweep(write_sweep(tmp_path, text))
    assert [(p.key, p.seed, p.replicas, p.config["run"]["seed"], p.config["run"]["replicas"]) for p in plan.points] \
        == [("count=3_seeds=4-6", 4, 3, 4, 3), ("count=5_seeds=4-6", 4, 3, 4, 3)]
    with pytest.raises(ConfigError, match=r"seeds \[4, 6\]: .* give consecutive seeds, e.g. \[4, 5\]"):
        load_sweep(write_sweep(tmp_path, text.replace("[4, 5, 6]", "[4, 6]")))


@pytest.mark.slow  # a Dask worker compacting two films together: about 2 minutes
def test_a_sweep_of_replicas_has_a_row_per_replica(tmp_path):
    """A point of two replicas (seeds 3 and 4) runs as one ensemble run folder; the table has a
    row per replica, its seed and results those of the replica's own folder."""
    from taichi_dem.analysis.sweep_report import table
    from taichi_dem.config import config_to_toml, validate_config
    from taichi_dem.sweep import load_sweep, run_sweep
    from test_run_replicas import CONFIG

    base = validate_config({**CONFIG, "run": {**CONFIG["run"], "replicas": 1}, "backend": {"threads": 1}})
    (tmp_path / "base.toml").write_text(config_to_toml(base))
    (tmp_path / "sweep.toml").write_text('base = "base.toml"\nseeds = [3, 4]\nreplicas = true\n')
    status = run_sweep(load_sweep(tmp_path / "sweep.toml"), tmp_path / "out", workers=1, show_progress=False)
    assert status["seeds=3-4"]["status"] == "done", status
    rows = table(tmp_path / "out")
    assert [(r["point"], r["seed"], r["status"]) for r in rows] == [
        ("seeds=3-4/replica_0", 3, "done"), ("seeds=3-4/replica_1", 4, "done")]
    folder = tmp_path / "out" / "points" / "seeds=3-4"
    for r, row in enumerate(rows):
        results = json.loads((folder / f"replica_{r}" / "results.json").read_text())
        assert row["porosity"] == results["analysis"]["porosity"]["porosity"]
        assert row["bridges_broken"] == results["compaction"]["runs"][-1]["broken_bridges"]
    assert rows[0]["porosity"] != rows[1]["porosity"]
    assert "seeds=3-4/replica_1,done," in (tmp_path / "out" / "sweep.csv").read_text()

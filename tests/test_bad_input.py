"""Bad input gets a clear error before any work: every case the README's "Checking a config"
lists, and the bad state and data files, each with the key or file, the value and what is
allowed; exit 2 for a config or command line, 1 for a file; never a traceback."""
import contextlib
import io
import pickle
import shutil

import numpy as np
import pytest

from taichi_dem.cli import main
from taichi_dem.config import embedded_config_path
from taichi_dem.snapshot import Snapshot, save_snapshot

CONFIG = str(embedded_config_path("compaction_small"))


def cli(*argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(list(argv))
    return code, err.getvalue()


@pytest.mark.parametrize("override, expected", [
    ('neighbors.skin="inf nm"', "neighbors.skin: expected length"),
    ('compaction.pressures=["inf Pa"]', "compaction.pressures.0: expected pressure"),
    ("compaction.hold_tolerance=inf", "compaction.hold_tolerance: not a finite number"),
    ('neighbors.skin="5..nm"', "not a number followed by a unit"),
    ('neighbors.skin="nm"', "not a number followed by a unit"),
    ("neighbors.skin=5", "5 m is far outside the scale"),
    ("walls.plate.adhesion=1", "walls.plate.adhesion: Input should be a valid boolean"),
    ('walls.plate.adhesion="yes"', "walls.plate.adhesion: Input should be a valid boolean"),
    ("compaction.plate_adhesion=true", "compaction: compaction.plate_adhesion moved to walls.plate.adhesion"),
    ('run.stages=["compaction", "film", "aggregates"]', "a valid order: ['aggregates', 'film', 'compaction']"),
    ('run.stages=["particles", "film"]', "'film' deposits aggregates"),
    ("contact.relative_humidity=0", "relative_humidity = 0 (dry) leaves no meniscus"),
    ('dem.time_step="1 ns"', "is above the stable limit"),
    ('aggregates.size.table="no/such.csv"', "aggregates.size.table: size table no/such.csv: cannot read"),
    ('backend.cache_dir="/etc/passwd"', "backend.cache_dir '/etc/passwd': /etc/passwd is not a folder"),
    ('compaction.max_time="1 s"', "more than run.max_steps"),
    ('film.width=["1 nm", "1 nm"]', "smaller than the largest particle"),
    ('dem.time_step="fast"', "dem.time_step: expected time"),
    ('aggregates.size.kind="weird"', "aggregates.size.kind: 'weird' is not a kind"),
])
def test_config_mistakes_are_caught_before_any_work(backend, override, expected):
    code, err = cli("validate", CONFIG, "--set", override)
    assert code == 2, err
    assert expected in err and CONFIG in err
    assert "Traceback" not in err and "function-after" not in err and err.count("\n") == 1  # one line


def test_run_refuses_the_same_mistakes_before_the_folder(backend, tmp_path):
    code, err = cli("run", CONFIG, "--out", str(tmp_path / "r"), "--set", 'run.stages=["film"]')
    assert code == 2 and "a valid order" in err and not (tmp_path / "r").exists()


def test_dry_without_capillary_is_allowed(backend):
    code, err = cli("validate", CONFIG, "--set", "contact.relative_humidity=0", "--set", "contact.capillary=false")
    assert code == 0, err


def test_an_allowed_unstable_time_step_warns_with_its_ratio(backend, caplog):
    code, _ = cli("validate", CONFIG, "--set", 'dem.time_step="1 ps"', "--set", "dem.allow_unstable_time_step=true")
    assert code == 0
    warning = next(r.getMessage() for r in caplog.records if "stable limit" in r.getMessage())
    ratio = float(warning.split(" is ")[1].split(" x ")[0])
    limit = float(warning.split("stable limit ")[1].split(" s ")[0])
    assert ratio > 1 and ratio == pytest.approx(1e-12 / limit, rel=2e-3)


@pytest.fixture
def files(tmp_path):
    rng = np.random.default_rng(0)
    save_snapshot(Snapshot(pos=rng.uniform(0, 50e-9, (20, 3)), radius=np.full(20, 3e-9), box=[50e-9, 50e-9, 60e-9]),
                  tmp_path / "good.npz")
    save_snapshot(Snapshot(pos=np.zeros((0, 3)), radius=np.zeros(0), box=[50e-9] * 3), tmp_path / "empty.npz")
    np.save(tmp_path / "arr.npy", np.zeros(3))
    shutil.copy(tmp_path / "arr.npy", tmp_path / "renamed.npz")
    (tmp_path / "pickled.npz").write_bytes(pickle.dumps({"a": 1}))
    arrays = dict(np.load(tmp_path / "good.npz"))
    arrays["meta"] = np.array("not json {")
    np.savez(tmp_path / "badmeta.npz", **arrays)
    head = "LAMMPS data\n\n2 atoms\n1 atom types\n0 {L} xlo xhi\n0 {L} ylo yhi\n0 {L} zlo zhi\n\nAtoms # sphere\n\n"
    (tmp_path / "dup.data").write_text(head.format(L="1e-7") + "1 1 6e-9 4230 1e-8 1e-8 1e-8\n"
                                       "1 1 6e-9 4230 3e-8 3e-8 3e-8\n")
    (tmp_path / "nano.data").write_text(head.format(L="100") + "1 1 6 4.23e-18 10 10 10\n2 1 6 4.23e-18 30 30 30\n")
    (tmp_path / "tiny_box.data").write_text(head.format(L="1e-9") + "1 1 6e-9 4230 1e-10 1e-10 1e-10\n"
                                            "2 1 6e-9 4230 5e-10 5e-10 5e-10\n")
    return tmp_path


@pytest.mark.parametrize("argv, expected", [
    (["analyze", "empty.npz"], "empty.npz: holds no particles"),
    (["analyze", "renamed.npz"], "renamed.npz: not a readable state file (a single numpy array (.npy)"),
    (["analyze", "pickled.npz"], "pickled.npz: not a readable state file (pickled Python data"),
    (["analyze", "badmeta.npz"], "badmeta.npz: its 'meta' entry is not JSON"),
    (["export", "renamed.npz", "--vtk", "v"], "renamed.npz: not a readable state file (a single numpy array"),
    (["export", "good.npz", "--lammps", "x.data", "--density", "-5"], "density -5 kg/m^3: must be a positive number"),
    (["import", "dup.data", "--out", "d.npz"], "dup.data:12: duplicate atom ID 1 (also on line 11)"),
    (["import", "tiny_box.data", "--out", "t.npz"], "is not larger than the largest particle"),
    (["import", "good.npz", "--out", "g.npz"], "good.npz: not a text file"),
])
def test_bad_files_are_refused_with_the_file_named(backend, files, monkeypatch, argv, expected):
    monkeypatch.chdir(files)
    code, err = cli(*argv)
    assert code == 1 and expected in err and "Traceback" not in err
    assert not list(files.rglob("*.tmp"))


def test_analyze_takes_only_analysis_keys(backend, files):
    code, err = cli("analyze", str(files / "good.npz"), "--set", 'dem.time_step="1 ps"')
    assert code == 2 and "analyze takes only [analysis] keys" in err


def test_a_file_in_the_wrong_units_is_named_with_the_likely_ones(backend, files, caplog):
    assert cli("import", str(files / "nano.data"), "--out", str(files / "n.npz"))[0] == 0
    assert any("is the file in --units nano (median radius 3e-09 m)" in r.getMessage() for r in caplog.records)
    assert cli("import", str(files / "nano.data"), "--out", str(files / "n2.npz"), "--units", "nano")[0] == 0


def test_too_large_an_analysis_grid_is_refused_with_its_estimate(backend, files):
    code, err = cli("analyze", str(files / "good.npz"), "--set", "analysis.max_grid_points=1000",
                    "--set", "analysis.grid_spacing='0.5 nm'")
    assert code == 1 and "above analysis.max_grid_points = 1e+03" in err and "GB" in err


def test_a_failed_rename_leaves_no_temporary_file(tmp_path):
    from taichi_dem.files import write_json

    (tmp_path / "results.json").mkdir()  # a folder where the file should go: the rename fails
    with pytest.raises(OSError):
        write_json(tmp_path / "results.json", {"a": 1})
    assert not list(tmp_path.glob("*.tmp"))

"""Interrupted runs: a signal inside a DEM stage writes its checkpoint and stops with exit 130;
`--resume` continues from the checkpoint to the uninterrupted result, bit for bit; a folder
stopped in its first stage can be resumed or overwritten. The real signals (SIGINT, SIGTERM from
outside the process) on the compaction are the slow test at the end."""
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from taichi_dem import interrupts
from taichi_dem.checkpoint import Checkpoints
from taichi_dem.cli import main
from taichi_dem.config import embedded_config_path
from taichi_dem.snapshot import load_snapshot
from tolerance import PRECISION

RELAX = ["--set", "run.stages=['aggregates', 'film', 'relax']", "--set", "relax.max_time='600 ps'",
         "--precision", PRECISION]  # not to rest: 600 ps (2,400 steps) are enough to stop and go on


def run_relax(out, *extra):
    return main(["run", str(embedded_config_path("relax_small")), "--out", str(out), *RELAX, *extra])


def signal_at_safe_point(monkeypatch, count: int, signum=signal.SIGINT):
    """Make a signal arrive (as the handler notes it) just before the count-th safe point."""
    calls = {"n": 0}
    original = Checkpoints.safe_point

    def safe_point(self, payload):
        calls["n"] += 1
        if calls["n"] == count:
            interrupts._pending = signum
        return original(self, payload)
    monkeypatch.setattr(Checkpoints, "safe_point", safe_point)
    return calls


@pytest.fixture(scope="module")
def uninterrupted(backend, tmp_path_factory):
    out = tmp_path_factory.mktemp("relax") / "whole"
    assert run_relax(out) == 0
    return out


def test_resume_from_a_checkpoint_is_bit_identical(uninterrupted, tmp_path, monkeypatch, capsys):
    out = tmp_path / "interrupted"
    signal_at_safe_point(monkeypatch, 3)
    assert run_relax(out) == 130
    err = capsys.readouterr().err
    assert "interrupted (SIGINT)" in err and "saved checkpoint_relax.npz at step 1500" in err
    assert "--resume" in err and "Traceback" not in err
    assert (out / "checkpoint_relax.npz").is_file() and not (out / "state_relax.npz").exists()
    monkeypatch.undo()
    assert run_relax(out, "--resume") == 0
    assert not (out / "checkpoint_relax.npz").exists()  # removed once the stage completed
    whole, resumed = load_snapshot(uninterrupted / "state_relax.npz"), load_snapshot(out / "state_relax.npz")
    for key in ("pos", "vel", "omega", "bond_intact"):
        assert np.array_equal(getattr(whole, key), getattr(resumed, key)), key
    assert (out / "relax.csv").read_text() == (uninterrupted / "relax.csv").read_text()
    assert (out / "broken_bridges.csv").read_text() == (uninterrupted / "broken_bridges.csv").read_text()
    attempts = json.loads((out / "manifest.json").read_text())["attempts"]
    assert [a.get("ended") for a in attempts] == ["interrupted by SIGINT", None]
    assert attempts[0]["started_utc"] <= attempts[1]["started_utc"]


FRAMES = ["--set", "export.frames_every_steps=300"]  # the records come every 500 steps


@pytest.fixture(scope="module")
def framed(backend, tmp_path_factory):
    """The relax of `uninterrupted` with frames."""
    out = tmp_path_factory.mktemp("relax") / "framed"
    assert run_relax(out, *FRAMES) == 0
    return out


def test_frames_change_nothing_and_a_resumed_run_writes_the_same_frames(uninterrupted, framed, tmp_path, monkeypatch):
    """Frames every 300 steps: the relaxed state and relax.csv are those of the run without
    frames; stopped at a safe point and resumed, the run ends with the frames and series of an
    uninterrupted one, file for file."""
    frames, whole = FRAMES, framed
    a, b = load_snapshot(uninterrupted / "state_relax.npz"), load_snapshot(whole / "state_relax.npz")
    assert np.array_equal(a.pos, b.pos) and np.array_equal(a.vel, b.vel)
    assert (whole / "relax.csv").read_text() == (uninterrupted / "relax.csv").read_text()
    written = sorted(p.name for p in (whole / "vtk" / "relax").iterdir())
    steps = json.loads((whole / "results.json").read_text())["relax"]["steps"]
    at = list(range(0, steps + 1, 300)) + ([steps] if steps % 300 else [])  # every 300 steps and the end
    assert written == sorted([f"{k}.pvd" for k in ("bonds", "particles", "walls")] +
                             [f"{k}_{step:09d}.vtp" for k in ("bonds", "particles", "walls") for step in at])
    out = tmp_path / "resumed"
    signal_at_safe_point(monkeypatch, 3)
    assert run_relax(out, *frames) == 130
    monkeypatch.undo()
    assert run_relax(out, *frames, "--resume") == 0
    assert sorted(p.name for p in (out / "vtk" / "relax").iterdir()) == written
    for name in written:
        assert (out / "vtk" / "relax" / name).read_bytes() == (whole / "vtk" / "relax" / name).read_bytes(), name


def test_xdmf_frames_of_a_run_are_its_vtp_frames(framed, tmp_path):
    """series_format = "xdmf": one HDF5 file and an .xdmf per series whose every frame VTK's XDMF
    reader reads back as the .vtp frame of the same run; results.json counts them; the ParaView
    script opens the .xdmf."""
    from test_frames import read_xdmf
    from vtkmodules.util.numpy_support import vtk_to_numpy

    from taichi_dem.analysis.vtk_io import read_polydata

    out = tmp_path / "xdmf"
    assert run_relax(out, *FRAMES, "--set", "export.series_format='xdmf'", "--set", "run.stages=['aggregates', "
                     "'film', 'relax', 'export']") == 0
    folder, vtp = out / "vtk" / "relax", framed / "vtk" / "relax"
    assert (folder / "frames.h5").is_file() and not list(folder.glob("particles_*.vtp"))
    steps = sorted(int(p.stem.split("_")[1]) for p in vtp.glob("particles_*.vtp"))
    results = json.loads((out / "results.json").read_text())["relax"]["frames"]
    assert results == {"every_steps": 300, "frames": {"vtk/relax": len(steps)}}
    for step in steps[:: max(len(steps) // 4, 1)] + steps[-1:]:
        frame = read_polydata(vtp / f"particles_{step:09d}.vtp")
        grid, times = read_xdmf(folder / "particles.xdmf", times_of(vtp)[step])
        assert len(times) == len(steps)
        assert np.array_equal(vtk_to_numpy(grid.GetPoints().GetData()), frame["points"])
        assert np.array_equal(vtk_to_numpy(grid.GetPointData().GetArray("force")), frame["force"])
    assert "'particles': 'relax/particles.xdmf'" in (out / "vtk" / "open_in_paraview.py").read_text()


def times_of(folder):
    """{step: time} of folder/particles.pvd."""
    import xml.etree.ElementTree as ET

    sets = ET.parse(folder / "particles.pvd").getroot().findall("./Collection/DataSet")
    return {int(d.get("file").split("_")[1][:-4]): float(d.get("timestep")) for d in sets}


def test_checkpoint_round_trip_and_config_check(tmp_path):
    arrays = {"sim.state.pos": np.arange(6.0).reshape(2, 3), "records.phase": np.array(["load", "hold"])}
    Checkpoints(tmp_path / "checkpoint_x.npz", 1.0, "abc").write(arrays, {"step": 7})
    loaded, meta = Checkpoints(tmp_path / "checkpoint_x.npz", 1.0, "abc").load()
    assert meta["step"] == 7 and loaded.keys() == arrays.keys()
    assert all(np.array_equal(loaded[k], arrays[k]) for k in arrays)
    with pytest.raises(ValueError, match="another config"):
        Checkpoints(tmp_path / "checkpoint_x.npz", 1.0, "other").load()
    assert Checkpoints(tmp_path / "none.npz", 1.0, "abc").load() is None


def test_a_folder_stopped_in_its_first_stage_resumes_and_overwrites(backend, tmp_path, monkeypatch, capsys):
    from taichi_dem import stages

    def stopped(ctx, snapshot):
        raise interrupts.Interrupted(signal.SIGTERM)
    monkeypatch.setitem(stages.STAGES, "aggregates", stopped)
    out = tmp_path / "first"
    assert run_relax(out) == 143
    assert "holds no completed stage yet" in capsys.readouterr().err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stages"] == [] and manifest["attempts"][0]["ended"] == "interrupted by SIGTERM"
    monkeypatch.undo()
    assert run_relax(out, "--overwrite") == 0
    (out / ".state_relax.npz.abc.tmp").write_text("left by a killed process")
    assert run_relax(out, "--resume") == 0
    assert not list(out.rglob("*.tmp"))


def compaction_command(folder):
    """The command line of a small compaction (the relax_small film at 0.2 MPa) in `folder`."""
    config = embedded_config_path("relax_small").read_text().replace(
        'stages = ["aggregates", "film", "relax", "analysis", "export"]', 'stages = ["aggregates", "film", "compaction"]')
    config += '\n[compaction]\npressures = ["0.2 MPa"]\nplate_speed = "20 m/s"\nhold_time = "0.2 ns"\n' \
              'record_every = 500\n\n[compaction.relax]\nbackground_damping = "200 1/ns"\nmax_time = "1 ns"\n'
    (folder / "c.toml").write_text(config)
    return [sys.executable, "-m", "taichi_dem", "run", str(folder / "c.toml"), "--precision", PRECISION]


@pytest.fixture(scope="module")
def whole_compaction(tmp_path_factory):
    folder = tmp_path_factory.mktemp("compaction")
    subprocess.run([*compaction_command(folder), "--out", str(folder / "whole")], check=True, capture_output=True)
    return folder / "whole"


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_real_signal_during_compaction(whole_compaction, tmp_path, signum):
    """The command line in its own process, stopped from outside once the compaction has written
    a checkpoint: one line, exit 128 + signal, then --resume gives the uninterrupted film."""
    command = compaction_command(tmp_path)
    out = tmp_path / "stopped"
    proc = subprocess.Popen([*command, "--out", str(out), "--set", "run.checkpoint_every='0.5 s'"],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    deadline = time.monotonic() + 300
    while not (out / "checkpoint_compaction.npz").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signum)
    err = proc.communicate(timeout=300)[1]
    assert proc.returncode == 128 + signum
    assert "Traceback" not in err and "saved checkpoint_compaction.npz" in err
    resumed = subprocess.run([*command, "--out", str(out), "--resume"], capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr
    a, b = load_snapshot(whole_compaction / "state_compaction.npz"), load_snapshot(out / "state_compaction.npz")
    assert np.array_equal(a.pos, b.pos) and np.array_equal(a.vel, b.vel)
    assert (whole_compaction / "compaction.csv").read_text() == (out / "compaction.csv").read_text()


@pytest.mark.parametrize("mode", ["bridges", pytest.param("rigid", marks=pytest.mark.slow)])
def test_save_and_restore_continue_bit_for_bit(uninterrupted, mode):
    """Simulation.save_state after 300 steps, given to a fresh simulation of the same start
    state: 300 more steps there match 600 steps of one simulation, field for field (but the
    largest overlap of the last `run` call, a report of that call)."""
    from taichi_dem.config import validate_config
    from taichi_dem.dem import simulation_for

    film = load_snapshot(uninterrupted / "state_film.npz")
    config = validate_config({"dem": {"mode": mode}, "relax": {"background_damping": "100 1/ns"}})
    whole, _ = simulation_for(film, config, background_damping=0.1)
    whole.run(600)
    first, _ = simulation_for(film, config, background_damping=0.1)
    first.run(300)
    saved = first.save_state()
    second, _ = simulation_for(film, config, background_damping=0.1)
    second.restore_state(saved)
    second.run(300)
    assert second.steps == whole.steps == 600 and second.rebuilds == whole.rebuilds
    continued = second.save_state()
    for key, value in whole.save_state().items():
        assert np.array_equal(continued[key], value, equal_nan=True), key

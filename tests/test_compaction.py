"""The compaction protocol end to end (a small bonded film through the command line), and the
model modes of the DEM."""
import csv
import json

import numpy as np
import pytest

from helpers import assert_plot
from taichi_dem.cli import main
from taichi_dem.snapshot import load_snapshot
from tolerance import PRECISION

TARGET = 0.3e6  # Pa
CONFIG = """
[run]
name = "compaction_test"
seed = 5
stages = ["aggregates", "film", "compaction", "analysis", "export"]

[aggregates]
count = 12
cluster_size = 4

[aggregates.size]
kind = "monodisperse"
value = 40

[film]
width = ["300 nm", "300 nm"]
max_height = "150 nm"
porosity_samples = 20000

[dem]
time_step_safety = 0.08

[compaction]
pressures = ["0.3 MPa"]
plate_speed = "20 m/s"
hold_time = "0.5 ns"
record_every = 500

[compaction.relax]
background_damping = "200 1/ns"
max_time = "3 ns"
record_every = 500

[analysis]
grid_spacing = "2 nm"

[analysis.resistance]
enabled = false

[export]
frames_every_steps = 1000
movie_frames = 20
"""
FRAME_EVERY = 1000  # steps: every other record


@pytest.fixture(scope="module")
def compacted(backend, tmp_path_factory):
    folder = tmp_path_factory.mktemp("compaction")
    config = folder / "compaction_test.toml"
    config.write_text(CONFIG)
    out = folder / "run"
    assert main(["run", str(config), "--out", str(out), "--precision", PRECISION]) == 0
    with open(out / "compaction.csv") as f:
        records = list(csv.DictReader(f))
    with open(out / "broken_bridges.csv") as f:
        breaks = list(csv.DictReader(f))
    return out, json.loads((out / "results.json").read_text()), records, breaks


def column(rows, key, phase=None):
    return np.array([float(r[key]) for r in rows if phase is None or r["phase"] == phase])


def test_target_pressure_is_reached_and_held(compacted):
    _, results, records, _ = compacted
    run = results["compaction"]["runs"][0]
    assert run["reached"] and run["pressure_target_Pa"] == pytest.approx(TARGET)
    assert run["hold_stress_relative_error"] < 0.05
    assert run["hold_stress_mean_Pa"] == pytest.approx(TARGET, rel=0.05)
    assert [p for p in dict.fromkeys(r["phase"] for r in records)] == ["load", "hold", "unload", "relax"]


def test_stress_rises_with_plate_displacement(compacted):
    _, _, records, _ = compacted
    z = column(records, "plate_z_m", "load")
    stress = column(records, "plate_stress_Pa", "load")
    displacement = z[0] - z
    assert (np.diff(displacement) >= -1e-12).all()  # the plate only comes down while loading
    quarter = len(stress) // 4
    assert stress[-quarter:].mean() > 5 * max(stress[:quarter].mean(), 1e3)
    height = column(records, "film_height_m")
    assert height[-1] < 0.7 * height[0]


def test_relaxed_film_is_at_rest(compacted):
    out, results, records, _ = compacted
    run = results["compaction"]["runs"][0]
    assert run["relaxed"] and run["kinetic_energy_J"] < run["kinetic_energy_threshold_J"]
    assert column(records, "kinetic_energy_J", "relax")[-1] < run["kinetic_energy_threshold_J"]
    assert column(records, "plate_stress_Pa", "relax")[-1] == 0.0  # the plate has lifted off
    after = load_snapshot(out / "state_compaction.npz")
    assert (after.pos[:, 2] > 0).all() and after.meta["scene"] == "compaction"


def test_broken_bridges_never_decrease_and_are_logged(compacted):
    out, results, records, breaks = compacted
    run = results["compaction"]["runs"][0]
    broken = column(records, "broken_bridges")
    intact = column(records, "intact_bridges")
    assert (np.diff(broken) >= 0).all() and (broken + intact == run["bridges"]).all()
    assert broken[-1] == run["broken_bridges"] == len(breaks) > 0
    film, after = load_snapshot(out / "state_film.npz"), load_snapshot(out / "state_compaction.npz")
    assert np.array_equal(after.bonds, film.bonds) and film.bond_intact.all()
    assert int((~after.bond_intact).sum()) == run["broken_bridges"]
    logged = np.array([int(b["bond"]) for b in breaks])
    assert np.array_equal(np.sort(logged), np.flatnonzero(~after.bond_intact))
    assert {b["criterion"] for b in breaks} <= {"tension", "shear", "tension+shear"}
    steps = np.array([int(b["step"]) for b in breaks])
    assert (np.diff(steps) >= 0).all()
    points = np.array([[float(b[k]) for k in ("x_m", "y_m", "z_m")] for b in breaks])
    assert ((points[:, :2] >= 0) & (points[:, :2] < after.box[:2])).all()  # wrapped into the box
    assert (points[:, 2] > 0).all() and (points[:, 2] < film.box[2]).all()
    assert_plot(out / "plots" / "compaction_stress.png", colours=["C0"])  # the stress curve
    assert_plot(out / "plots" / "compaction_broken_bridges.png")


def test_analysis_sees_the_compacted_film(compacted):
    _, results, _, _ = compacted
    before = results["film"]["porosity"]
    after = results["analysis"]["porosity"]["porosity"]
    assert after < before - 0.02


def frame_series(out, name):
    """(time, step, file) of each dataset of vtk/compaction/<name>.pvd."""
    import xml.etree.ElementTree as ET

    sets = ET.parse(out / "vtk" / "compaction" / f"{name}.pvd").getroot().findall("./Collection/DataSet")
    return [(float(d.get("timestep")), int(d.get("file").rsplit("_", 1)[1][:-4]), out / "vtk" / "compaction" / d.get("file"))
            for d in sets]


def test_frames_follow_the_compaction_in_simulated_time(compacted):
    """vtk/compaction/: a frame every 1000 steps, at the start and at the end, timestep = step x
    dt; the walls frame has the plate where compaction.csv has it, the bonds frame the intact
    bridges it counts; every particle frame carries the arrays the README names."""
    from taichi_dem.analysis.vtk_io import WALL_PARTS, read_polydata

    out, results, records, _ = compacted
    run = results["compaction"]["runs"][0]
    dt = run["time_s"] / run["steps"]
    series = {name: frame_series(out, name) for name in ("particles", "bonds", "walls")}
    steps = [s for _, s, _ in series["particles"]]
    assert steps == list(range(0, run["steps"], FRAME_EVERY)) + [run["steps"]]
    assert all([s for _, s, _ in series[k]] == steps for k in series)
    np.testing.assert_allclose([t for t, _, _ in series["particles"]], np.array(steps) * dt, rtol=1e-12)
    assert results["compaction"]["frames"] == {"every_steps": FRAME_EVERY, "frames": {"vtk/compaction": len(steps)}}
    by_step = {int(r["step"]): r for r in records}  # the last record of a step (phase ends add one)
    n = load_snapshot(out / "state_film.npz").n
    checked = 0
    for (_, step, particles), (_, _, bonds), (_, _, walls) in zip(*series.values()):
        p = read_polydata(particles)
        assert len(p["points"]) == n and all(k in p for k in ("diameter", "velocity", "force_magnitude", "coordination",
                                                                "component", "aggregate"))
        np.testing.assert_allclose(p["force_magnitude"], np.linalg.norm(p["force"], axis=1))
        w = read_polydata(walls)
        plate = w["z_m"][w["part"] == WALL_PARTS["plate"]]
        if step in by_step:
            row = by_step[step]
            assert plate == pytest.approx(float(row["plate_z_m"]), rel=1e-12)
            assert int(read_polydata(bonds)["intact"].sum()) == int(row["intact_bridges"])
            checked += 1
    assert checked >= len(steps) - 2


def test_frames_count_contacts_and_bridge_stresses_as_the_model_does(compacted):
    """The last frame: coordination recounted by brute force from its positions (1.01 rule,
    periodic in x and y); every intact bridge within its strengths (it would have broken),
    the tensile ratio (axial + bending) / sigma_c with the config's sigma_c; broken bridges carry
    no stress and the time broken_bridges.csv logs for them."""
    from taichi_dem.analysis.vtk_io import read_polydata

    out, results, _, breaks = compacted
    (_, _, particles), (t_end, _, bonds) = frame_series(out, "particles")[-1], frame_series(out, "bonds")[-1]
    p, b = read_polydata(particles), read_polydata(bonds)
    box = load_snapshot(out / "state_film.npz").box
    d = p["points"][:, None, :] - p["points"][None, :, :]
    d[..., :2] -= box[:2] * np.round(d[..., :2] / box[:2])
    touching = np.linalg.norm(d, axis=-1) < 1.01 * (p["radius"][:, None] + p["radius"][None, :])
    np.fill_diagonal(touching, False)
    assert np.array_equal(p["coordination"], touching.sum(axis=1)) and p["coordination"].sum() > 0
    intact = b["intact"] == 1
    assert (b["tensile_ratio"][intact] <= 1.0).all() and (b["shear_ratio"][intact] <= 1.0).all()
    fibre = b["axial_stress_Pa"] + b["bending_stress_Pa"]
    loaded = intact & (np.abs(b["tensile_ratio"]) > 1e-3)
    assert loaded.sum() > 10
    np.testing.assert_allclose(fibre[loaded] / b["tensile_ratio"][loaded], 4.2e9, rtol=1e-9)  # the default sigma_c
    assert np.isnan(b["axial_stress_Pa"][~intact]).all() and np.isnan(b["broken_time_s"][intact]).all()
    logged = {int(r["bond"]): float(r["time_s"]) for r in breaks}
    assert sorted(logged) == list(np.flatnonzero(~intact))
    np.testing.assert_allclose(b["broken_time_s"][~intact], [logged[k] for k in np.flatnonzero(~intact)], rtol=1e-12)
    assert (b["broken_time_s"][~intact] <= t_end).all()


def test_pictures_of_the_compaction(compacted):
    """plots/film_side_compaction.png (before and after) and plots/compaction.gif: the side view
    of frames spread over the run, at most 2 x movie_frames (+ the end), the plate coming down;
    the frame pictures removed once joined; the ParaView script opens the compaction's frames."""
    from PIL import Image

    from taichi_dem.analysis.frames import PLATE_GREY

    out, results, _, _ = compacted
    assert_plot(out / "plots" / "film_side_compaction.png", coloured=0.02)
    assert results["compaction"]["movie"] == "plots/compaction.gif"
    assert not (out / "plots" / "compaction_frames").exists()
    movie = Image.open(out / "plots" / "compaction.gif")
    assert 8 <= movie.n_frames <= 2 * 20 + 1
    plate_rows = []
    for k in range(movie.n_frames):
        movie.seek(k)
        image = np.asarray(movie.convert("RGB"))
        grey = (np.abs(image.astype(int) - PLATE_GREY).max(axis=2) <= 2).mean(axis=1) > 0.99
        plate_rows.append(np.flatnonzero(grey).max())
    low = int(np.argmax(plate_rows))  # the plate's face, in image rows from the top: lowest at the hold
    assert plate_rows[low] > plate_rows[0] + 10 and low < movie.n_frames - 1 and plate_rows[-1] < plate_rows[low]
    script = (out / "vtk" / "open_in_paraview.py").read_text()
    assert "'particles': 'compaction/particles.pvd'" in script


def pressed(snap, mode, steps, speed=0.05):
    from taichi_dem.config import validate_config
    from taichi_dem.dem import simulation_for
    from taichi_dem.physics.walls import Plate

    config = validate_config({"dem": {"mode": mode, "time_step_safety": 0.08}})
    plate = Plate(float((snap.pos[:, 2] + snap.radius).max()) * 1e9, v=-speed)  # nm/ps, 50 m/s down
    sim, _ = simulation_for(snap, config, plate=plate)
    sim.run(steps)
    return sim


def test_same_input_same_bonded_compaction(compacted):
    out, _, _, _ = compacted
    film = load_snapshot(out / "state_film.npz")
    a, b = (pressed(film, "bridges", 3000) for _ in range(2))
    for key in ("pos", "vel", "omega"):
        assert np.array_equal(getattr(a.state, key).to_numpy(), getattr(b.state, key).to_numpy())
    for key in ("f_s", "m_b", "f_n", "intact"):
        assert np.array_equal(getattr(a.bonds.data, key).to_numpy(), getattr(b.bonds.data, key).to_numpy())
    assert a.bond_energy() > 0


def test_single_mode_has_no_bonds(compacted):
    out, _, _, _ = compacted
    film = load_snapshot(out / "state_film.npz")
    sim = pressed(film, "single", 200)
    assert sim.bonds.n == 0 and sim.bond_energy() == 0.0
    assert sim.snapshot().n_bonds == 0


def test_rigid_mode_keeps_every_aggregate_exact(compacted):
    out, _, _, _ = compacted
    film = load_snapshot(out / "state_film.npz")
    sim = pressed(film, "rigid", 3000, speed=0.002)  # a rigid body takes the plate's push whole: slower
    after = sim.snapshot()
    assert after.n_bonds == film.n_bonds and after.bond_intact.all()
    moved = np.linalg.norm(after.pos - film.pos, axis=1)
    assert moved.max() > 1e-9  # the plate pushed bodies around
    same = film.aggregate[:, None] == film.aggregate[None, :]
    def distances(p):
        d = p[:, None, :] - p[None, :, :]
        d[..., :2] -= film.box[:2] * np.round(d[..., :2] / film.box[:2])
        return np.linalg.norm(d, axis=-1)[same]
    np.testing.assert_allclose(distances(after.pos), distances(film.pos), atol=1e-9 * 1e-9 * 50)


def test_free_rigid_aggregate_conserves_angular_momentum_and_energy(backend):
    from taichi_dem.config import ContactSection
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.model import ContactModel
    from taichi_dem.snapshot import Snapshot

    pos = np.array([[50, 50, 50], [55, 50, 50], [55, 55, 50], [55, 55, 55.0], [48, 52, 53]]) * 1e-9
    radius = np.full(5, 2.5e-9)
    snap = Snapshot(pos=pos, radius=radius, box=[100e-9] * 3, aggregate=np.zeros(5, np.int32),
                    vel=np.array([[1.0, 0, 0]] * 5), omega=np.zeros((5, 3)))
    model = ContactModel.from_config(ContactSection(), radius * 1e9)
    state = dem_state(snap, model, 64)
    sim = Simulation(state, model, 0.2, substrate=False, mode="rigid")
    b = sim.scheme.bodies
    b.angmom.from_numpy(np.pad(np.array([[3e-2, -2e-2, 5e-2]]), ((0, b.angmom.shape[0] - 1), (0, 0))))
    energy0 = None
    for _ in range(20):
        sim.run(500)
        energy = sim.kinetic_energy()
        energy0 = energy0 or energy
        np.testing.assert_allclose(b.angmom.to_numpy()[0], [3e-2, -2e-2, 5e-2], rtol=1e-12)
        assert energy == pytest.approx(energy0, rel=1e-4)
    p = sim.state.pos.to_numpy()[:5].astype(float)
    d0 = np.linalg.norm(pos[:, None] - pos[None], axis=-1) * 1e9
    np.testing.assert_allclose(np.linalg.norm(p[:, None] - p[None], axis=-1), d0, atol=1e-9)


@pytest.mark.slow
def test_sequential_series_starts_each_pressure_from_the_last_relaxed_film(compacted):
    from taichi_dem.config import validate_config
    from taichi_dem.scenes.compaction import compact

    out, _, _, _ = compacted
    film = load_snapshot(out / "state_film.npz")
    config = validate_config({"dem": {"time_step_safety": 0.08}, "compaction": {
        "pressures": ["0.1 MPa", "0.2 MPa"], "series": "sequential", "plate_speed": "50 m/s",
        "hold_time": "0.1 ns", "record_every": 1000, "relax": {"background_damping": "500 1/ns",
                                                                "max_time": "1 ns", "record_every": 500}}})
    first, second = compact(film, config)
    assert [r.results["pressure_target_Pa"] for r in (first, second)] == [0.1e6, 0.2e6]
    np.testing.assert_allclose(second.records["film_height_m"][0], first.results["film_height_m"])
    assert second.results["film_height_before_m"] == pytest.approx(first.results["film_height_m"])
    assert second.results["broken_bridges"] >= first.results["broken_bridges"]
    assert (second.records["run"] == 1).all() and second.results["hold_stress_relative_error"] < 0.05

"""`[run] replicas = R` (README, "Replicas"): R runs of one config, replica r with run.seed + r and
dem.perturbation_seed + r, each a complete run folder replica_<r>/, their relax and compaction
stepped together; each replica's folder holds what the run of its own config alone writes."""
import json

import numpy as np
import pytest

from taichi_dem.cli import main
from taichi_dem.snapshot import load_snapshot
from tolerance import PRECISION

# two films of 4 aggregates of one radius (one model and time step alone or together), perturbed
CONFIG = {
    "run": {"name": "replicas", "seed": 3, "replicas": 2,
            "stages": ["aggregates", "film", "relax", "compaction", "analysis"]},
    "aggregates": {"count": 4, "radius": {"kind": "monodisperse", "value": "2.5 nm"}},
    "film": {"width": ["300 nm", "300 nm"], "porosity_samples": 2000},
    "dem": {"time_step_safety": 0.08, "perturbation": 1e-4},
    "relax": {"background_damping": "200 1/ns", "kinetic_energy": "1e-23 J", "max_time": "1 ns", "record_every": 250},
    "compaction": {"pressures": ["0.3 MPa"], "plate_speed": "20 m/s", "hold_time": "0.5 ns", "record_every": 500,
                   "relax": {"background_damping": "200 1/ns", "max_time": "1 ns", "record_every": 500}},
    "analysis": {"grid_spacing": "1 nm", "pore_sizes": False},
    "backend": {"precision": PRECISION},
}
# what describes the ensemble's simulation (both films together) or the wall clock: not a film's own
SHARED = ("setup_s", "wall_s", "particle_steps_per_s", "neighbor_rebuilds", "steps_per_launch", "model", "replica",
          "replicas", "time_step")
FILES = ("state_film.npz", "state_relax.npz", "relax.csv", "state_compaction.npz", "state_analysis.npz",
         "compaction.csv", "broken_bridges.csv", "porosity_profile.csv")


def write_config(folder, config) -> str:
    """The config as a TOML file in `folder` (its run.input relative to it)."""
    from taichi_dem.config import config_to_toml, validate_config

    path = folder / "replicas.toml"
    path.write_text(config_to_toml(validate_config(config)))
    return str(path)


@pytest.fixture(scope="module")
def ensemble(backend, tmp_path_factory):
    """The run folder of the two replicas, run from the command line."""
    folder = tmp_path_factory.mktemp("ensemble")
    assert main(["run", write_config(folder, CONFIG), "--out", str(folder / "out")]) == 0
    return folder / "out"


def same_file(a, b) -> bool:
    if a.suffix != ".npz":
        return a.read_bytes() == b.read_bytes()
    x, y = load_snapshot(a), load_snapshot(b)
    return all(np.array_equal(getattr(x, k), getattr(y, k), equal_nan=True)
               for k in ("pos", "vel", "omega", "radius", "bonds", "bond_intact", "plate_z"))


def dem_results(folder) -> list[dict]:
    """The relax and compaction results of a run folder but what describes the ensemble."""
    results = json.loads((folder / "results.json").read_text())
    return [{k: v for k, v in run.items() if k not in SHARED} for run in (results["relax"],
                                                                          *results["compaction"]["runs"])]


def test_each_replica_folder_is_its_config_run_alone(ensemble, tmp_path):
    """Replica 1's folder holds the run of its manifest's config (seed 4, perturbation seed 1),
    run alone, bit for bit; replica 0 is another film (seed 3); the ensemble's folder lists them."""
    from taichi_dem.config import validate_config
    from taichi_dem.stages import run

    manifest = json.loads((ensemble / "replica_1" / "manifest.json").read_text())
    assert manifest["ensemble"] == {"folder": "..", "replica": 1, "replicas": 2} and "finished_utc" in manifest
    cfg = validate_config(manifest["config"])
    assert (cfg.run.seed, cfg.run.replicas, cfg.dem.perturbation_seed) == (4, 1, 1)
    alone = run(cfg, tmp_path / "alone")
    for name in FILES:
        assert same_file(ensemble / "replica_1" / name, alone / name), name
    assert dem_results(ensemble / "replica_1") == dem_results(alone)
    results = json.loads((ensemble / "replica_1" / "results.json").read_text())
    assert results["compaction"]["runs"][0]["replicas"] == 2 and results["compaction"]["runs"][0]["reached"]
    assert results["relax"]["replicas"] == 2 and results["relax"]["relaxed"]
    assert results["analysis"] == json.loads((alone / "results.json").read_text())["analysis"]
    # replica 0 is seed 3's film: another one
    assert load_snapshot(ensemble / "replica_0" / "state_film.npz").n != load_snapshot(alone / "state_film.npz").n
    top = json.loads((ensemble / "manifest.json").read_text())
    assert [(r["folder"], r["seed"], r["perturbation_seed"]) for r in top["replicas"]] == \
        [("replica_0", 3, 0), ("replica_1", 4, 1)]
    assert [s["name"] for s in top["stages"]] == CONFIG["run"]["stages"] and "finished_utc" in top
    # a joint stage's wall time: each replica's manifest has its share of the ensemble's
    share = next(s for s in manifest["stages"] if s["name"] == "compaction")
    assert share["wall_s"] == pytest.approx(share["ensemble_wall_s"] / 2, abs=1e-3)
    assert share["ensemble_wall_s"] <= next(s for s in top["stages"] if s["name"] == "compaction")["wall_s"]
    assert "stage compaction: done" in (ensemble / "log.txt").read_text()


def test_the_ensemble_folder_names_its_replicas(ensemble, capsys):
    """A command that reads one state, given the ensemble's folder, names a replica folder."""
    assert main(["analyze", str(ensemble)]) != 0
    assert "replica_0" in capsys.readouterr().err


@pytest.mark.parametrize("change, says", [
    ({"run": {"stages": ["aggregates", "film", "analysis"]}}, "has neither 'relax' nor 'compaction'"),
    ({"dem": {"mode": "rigid"}}, "replicas of rigid aggregates are not supported"),
    ({"run": {"input": "film.npz", "stages": ["compaction"]}, "dem": {"perturbation": 0.0}},
     "every replica would be the same run"),
])
def test_replicas_that_cannot_run_are_refused(tmp_path, capsys, change, says):
    """Before any work: exit 2, the key, the value and what to do instead (the replicas given
    on the command line)."""
    from taichi_dem.config import merged

    (tmp_path / "film.npz").write_bytes(b"")
    config = merged(CONFIG, {**change, "run": {**change.get("run", {}), "replicas": 1}})
    assert main(["run", write_config(tmp_path, config), "--replicas", "2", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "run.replicas = 2" in err and says in err and not (tmp_path / "out").exists()


@pytest.mark.slow  # about 2 minutes: a compaction killed, resumed, and one replica's written again
def test_a_killed_replica_run_resumes_to_the_same_folders(ensemble, tmp_path, monkeypatch):
    """Killed right after a checkpoint of the replicas' compaction, resumed with --resume: every
    replica's folder is the uninterrupted one. Then, as if killed after replica 0's compaction
    was written but before replica 1's: resumed, the compaction runs again for both (one
    simulation) and replica 1's files are the same."""
    from taichi_dem.checkpoint import Checkpoints

    class Killed(Exception):
        pass

    original = Checkpoints.write

    def write(self, arrays, meta):
        original(self, arrays, meta)
        if meta["step"] >= 3000:
            raise Killed
    config = merged_config(tmp_path, {"run": {"checkpoint_every": "0.5 s"}})
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        m.setattr(Checkpoints, "write", write)
        with pytest.raises(Killed):
            main(["run", config, "--out", str(out)])
    assert (out / "checkpoint_compaction.npz").exists()
    assert main(["run", config, "--out", str(out), "--resume"]) == 0
    assert not (out / "checkpoint_compaction.npz").exists()
    for r in (0, 1):
        for name in FILES:
            assert same_file(out / f"replica_{r}" / name, ensemble / f"replica_{r}" / name), (r, name)
    manifest_path = out / "replica_1" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["stages"] = [s for s in manifest["stages"] if s["name"] == "aggregates" or s["name"] == "film"]
    manifest_path.write_text(json.dumps(manifest))
    (out / "replica_1" / "compaction.csv").unlink()
    assert main(["run", config, "--out", str(out), "--resume"]) == 0
    for name in FILES:
        assert same_file(out / "replica_1" / name, ensemble / "replica_1" / name), name


def merged_config(folder, change) -> str:
    from taichi_dem.config import merged

    return write_config(folder, merged(CONFIG, change))

"""Input states (`[run] input`, `taichi-dem run --input`, `taichi-dem import`): a run starts from a
state .npz or a LAMMPS/LIGGGHTS data file (docs/input_states.md)."""
import json

import numpy as np
import pytest

from taichi_dem.cli import main
from taichi_dem.config import ContactSection
from taichi_dem.snapshot import load_snapshot, save_snapshot
from helpers import make_snapshot

SHELL = ContactSection().contact_shell


def liggghts_file(path, n_types=15):
    """A LIGGGHTS-NANO style file: hybrid granular molecular, SI, contact diameters, one molecule
    of a chain of touching particles (radius sum x 1.005 apart) plus one far particle of molecule 2,
    atom types 1..n_types by size."""
    radii = 2.5e-9 + 0.5e-9 * np.arange(6)
    x = np.concatenate([[0.0], np.cumsum(1.005 * (radii[:-1] + radii[1:]))]) - 30e-9
    rows = [f"{k + 1} {min(k + 1, n_types)} {x[k]:.9e} 0 2e-8 {2 * (radii[k] + SHELL):.9e} 4230 1"
            for k in range(6)]
    rows.append(f"7 {n_types} 3e-8 3e-8 4e-8 {2 * (3e-9 + SHELL):.9e} 4230 2")
    path.write_text("LIGGGHTS data file\n\n7 atoms\n%d atom types\n-5e-8 5e-8 xlo xhi\n-5e-8 5e-8 ylo yhi\n"
                    "0 1e-7 zlo zhi\n\nAtoms\n\n%s\n" % (n_types, "\n".join(rows)))
    return path, np.append(radii, 3e-9)


def test_import_maps_types_radius_convention_and_molecule_bonds(tmp_path, capsys):
    data, radii = liggghts_file(tmp_path / "agg.data")
    out = tmp_path / "agg.npz"
    assert main(["import", str(data), "--out", str(out), "--atom-style", "hybrid granular molecular",
                 "--type-map", "1-13:A,14-15:B", "--radius", "contact", "--bonds", "molecules"]) == 0
    snap = load_snapshot(out)
    np.testing.assert_allclose(snap.radius, radii, rtol=1e-9)
    assert snap.component.tolist() == [0, 0, 0, 0, 0, 0, 1]
    np.testing.assert_array_equal(snap.bonds, [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]])  # not the far one
    np.testing.assert_allclose(snap.bond_r, 0.48 * radii[:5], rtol=1e-9)
    assert "5 bonds (molecules)" in capsys.readouterr().out
    # nominal: the diameters as radii with the shell; none: no bonds; a type outside the map: its line
    assert main(["import", str(data), "--out", str(out), "--atom-style", "hybrid granular molecular",
                 "--bonds", "none"]) == 0
    snap = load_snapshot(out)
    np.testing.assert_allclose(snap.radius, radii + SHELL, rtol=1e-9)
    assert snap.n_bonds == 0 and (snap.component == 0).all()  # default: every type A
    assert main(["import", str(data), "--out", str(out), "--atom-style", "hybrid granular molecular",
                 "--type-map", "1-13:A"]) == 1
    assert "agg.data:17: atom type 15 is not in the type map (it maps types 1-13)" in capsys.readouterr().err
    assert main(["import", str(data), "--out", str(out), "--type-map", "1-13=A"]) == 2
    assert "--type-map" in capsys.readouterr().err


def _config(tmp_path, text):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


def test_run_starts_from_a_data_file_beside_the_config(backend, tmp_path, capsys):
    """A relative run.input is relative to the config file; the stages start from it; manifest and
    results.json name the file, its SHA-256 and the conversion."""
    folder = tmp_path / "scene"
    folder.mkdir()
    data, radii = liggghts_file(folder / "agg.data")
    cfg = _config(folder, '[run]\ninput = "agg.data"\nstages = ["neighbors", "export"]\n'
                  '[run.import]\natom_style = "hybrid granular molecular"\nradius = "contact"\nbonds = "molecules"\n'
                  '[run.import.types]\n"1-14" = "A"\n"15" = "B"\n')
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    snap = load_snapshot(out / "state_export.npz")
    np.testing.assert_allclose(snap.radius, radii, rtol=1e-9)
    assert snap.n_bonds == 5 and snap.component.tolist() == [0] * 6 + [1]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["input"]["path"] == str(data.resolve()) and len(manifest["input"]["sha256"]) == 64
    assert manifest["input"]["import"]["radius"] == "contact" and manifest["input"]["kind"] == "data file"
    assert json.loads((out / "results.json").read_text())["input"] == manifest["input"]
    assert manifest["config"]["run"]["import"]["types"] == {"1-14": "A", "15": "B"}
    # resume: refused once the input changed
    data.write_text(data.read_text().replace("4230 2", "4231 2"))
    assert main(["run", str(cfg), "--out", str(out), "--resume"]) == 1
    assert f"the input state {data.resolve()} changed since" in capsys.readouterr().err


def test_run_input_option_takes_a_state(backend, tmp_path, capsys):
    snap = make_snapshot(n=30, m=4)
    state = save_snapshot(snap, tmp_path / "mine.npz")
    out = tmp_path / "out"
    assert main(["run", "--out", str(out), "--input", str(state), "--set", "run.stages=['neighbors']"]) == 0
    back = load_snapshot(out / "state_neighbors.npz")
    np.testing.assert_array_equal(back.pos, snap.pos)
    np.testing.assert_array_equal(back.bonds, snap.bonds)
    assert json.loads((out / "manifest.json").read_text())["input"]["kind"] == "state"


@pytest.mark.parametrize("stages, input_name, what", [
    ("['particles', 'neighbors']", "mine.npz", "'particles' would replace the input state of run.input"),
    ("['neighbors']", "missing.npz", "run.input"),
])
def test_bad_inputs_are_config_errors(tmp_path, capsys, stages, input_name, what):
    save_snapshot(make_snapshot(n=5, m=0), tmp_path / "mine.npz")
    cfg = _config(tmp_path, f'[run]\ninput = "{input_name}"\nstages = {stages}\n')
    assert main(["validate", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert what in err and "Traceback" not in err
    if input_name == "missing.npz":
        assert str(tmp_path / "missing.npz") in err and "no such file" in err


def test_a_broken_data_file_is_named_at_validate(tmp_path, capsys):
    (tmp_path / "bad.data").write_text("title\n\n2 atoms\n")
    cfg = _config(tmp_path, '[run]\ninput = "bad.data"\nstages = ["neighbors"]\n')
    assert main(["validate", str(cfg)]) == 2
    assert "bad.data: no atoms" in capsys.readouterr().err


def test_the_input_is_read_once_while_it_is_unchanged(tmp_path, monkeypatch):
    """validate's checks and the run share one read of run.input; a changed file (or other
    options) is read again."""
    import os

    from taichi_dem import inputs
    from taichi_dem.config import validate_config

    data, _ = liggghts_file(tmp_path / "agg.data")
    reads = []
    real = inputs.read_data_file
    monkeypatch.setattr(inputs, "read_data_file", lambda *a: reads.append(a) or real(*a))
    cfg = validate_config({"run": {"input": str(data), "import": {"atom_style": "hybrid granular molecular"}}})
    first = inputs.load_input(cfg)
    assert inputs.load_input(cfg) is first and len(reads) == 1
    contact = validate_config({"run": {"input": str(data), "import": {"atom_style": "hybrid granular molecular",
                                                                        "radius": "contact"}}})
    assert inputs.load_input(contact).radius[0] < first.radius[0] and len(reads) == 2
    os.utime(data, ns=(1, 1))  # the file changed: read again
    inputs.load_input(contact)
    assert len(reads) == 3

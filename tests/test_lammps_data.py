import numpy as np
import pytest

from helpers import make_snapshot
from taichi_dem.lammps_data import STYLES, LammpsDataError, molecule_bonds, parse_type_map, read_data, write_data


@pytest.mark.parametrize("style", ["bpm/sphere", "hybrid granular molecular"])
@pytest.mark.parametrize("units", ["si", "nano", "cgs"])
def test_round_trip_with_bonds(tmp_path, style, units):
    s = make_snapshot(n=25, m=7)
    s = type(s)(**{**{k: getattr(s, k) for k in ("pos", "radius", "box", "vel", "omega", "component",
                                                   "aggregate", "bonds", "bond_r")},
                   "bond_intact": np.ones(7, bool)})
    s.pos[3, 0] += 2 * s.box[0]  # unwrapped: comes back through the image flags
    t = read_data(write_data(s, tmp_path / "f.data", atom_style=style, units=units), units=units,
                  bridge_ratio=0.48)
    np.testing.assert_allclose(t.pos, s.pos, rtol=1e-12, atol=1e-22)
    np.testing.assert_allclose(t.radius, s.radius, rtol=1e-14)
    np.testing.assert_allclose(t.vel, s.vel, rtol=1e-12)
    np.testing.assert_allclose(t.omega, s.omega, rtol=1e-12)
    np.testing.assert_array_equal(t.component, s.component)
    np.testing.assert_array_equal(t.aggregate, s.aggregate)
    np.testing.assert_array_equal(t.bonds, s.bonds)
    np.testing.assert_allclose(t.bond_r, 0.48 * np.minimum(s.radius[s.bonds[:, 0]], s.radius[s.bonds[:, 1]]))
    np.testing.assert_allclose(t.box[:2], s.box[:2], rtol=1e-14)
    assert t.meta["atom_style"] == style
    assert t.meta["density_kg_m3"]["min"] == pytest.approx(4230.0)


@pytest.mark.parametrize("style", ["sphere", "granular"])
def test_round_trip_without_molecules(tmp_path, style):
    s = make_snapshot(n=12, m=0)
    t = read_data(write_data(s, tmp_path / "f.data", atom_style=style))
    np.testing.assert_allclose(t.pos, s.pos, rtol=1e-12)
    assert (t.aggregate == -1).all()


def test_density_per_particle_is_written_per_particle(tmp_path):
    """Per-component densities (contact.A/B.density) reach the data file: SnO2 B next to TiO2 A."""
    s = make_snapshot(n=12, m=0)
    density = np.where(s.component == 0, 4230.0, 6950.0)
    assert 0 < (s.component == 1).sum() < s.n
    t = read_data(write_data(s, tmp_path / "f.data", atom_style="sphere", density=density))
    assert t.meta["density_kg_m3"] == pytest.approx({"min": 4230.0, "max": 6950.0})
    with pytest.raises(LammpsDataError, match="density -1 kg/m"):
        write_data(s, tmp_path / "g.data", atom_style="sphere", density=np.where(s.component == 0, 4230.0, -1.0))


def test_bonds_need_a_molecular_style(tmp_path):
    with pytest.raises(LammpsDataError, match="bpm/sphere"):
        write_data(make_snapshot(n=5, m=2), tmp_path / "f.data", atom_style="sphere")


GOOD = """LAMMPS data file

3 atoms
1 bonds
2 atom types

0 10 xlo xhi
0 10 ylo yhi
-1 10 zlo zhi

Atoms # bpm/sphere

1 1 1 2.0 1.0 1 1 1
2 1 2 2.0 1.0 3 1 1
3 0 1 4.0 1.0 7 7 7

Velocities

2 0.1 0 0 0 0 1
1 0 0 0 0 0 0
3 0 0 0 0 0 0

Bonds

1 1 1 2
"""


def test_reads_a_handwritten_file(tmp_path):
    path = tmp_path / "f.data"
    path.write_text(GOOD)
    s = read_data(path, units="nano", types={1: 0, 2: 1})
    np.testing.assert_allclose(s.pos[0], [1e-9, 1e-9, 2e-9])  # z shifted by zlo = -1
    np.testing.assert_allclose(s.radius, [1e-9, 1e-9, 2e-9])
    np.testing.assert_array_equal(s.component, [0, 1, 0])
    np.testing.assert_array_equal(s.aggregate, [0, 0, -1])
    np.testing.assert_allclose(s.vel[1], [0.1, 0, 0])  # nano: nm/ns = 1 m/s
    np.testing.assert_allclose(s.omega[1], [0, 0, 1e9])
    np.testing.assert_array_equal(s.bonds, [[0, 1]])
    np.testing.assert_allclose(s.box, [10e-9, 10e-9, 11e-9])


def test_substrate_z_moves_a_wall_face_to_z_0(tmp_path):
    """The file's atoms at z 1, 1, 7 (nano, zlo -1): a substrate face at 0.5 puts them at 0.5, 0.5,
    6.5 and the box top at 9.5; a face above an atom centre or outside the box is refused."""
    path = tmp_path / "f.data"
    path.write_text(GOOD)
    s = read_data(path, units="nano", substrate_z=0.5e-9)
    np.testing.assert_allclose(s.pos[:, 2], [0.5e-9, 0.5e-9, 6.5e-9])
    np.testing.assert_allclose(s.pos[:, :2], read_data(path, units="nano").pos[:, :2])
    np.testing.assert_allclose(s.box, [10e-9, 10e-9, 9.5e-9])
    assert s.meta["substrate_z_m"] == 0.5e-9
    with pytest.raises(LammpsDataError, match=r"f.data:13: atom 1 lies below the substrate"):
        read_data(path, units="nano", substrate_z=1.5e-9)
    with pytest.raises(LammpsDataError, match=r"substrate_z 1.2e-08 m is outside the box's z range"):
        read_data(path, units="nano", substrate_z=12e-9)


@pytest.mark.parametrize("change, line, what", [
    (("2 1 2 2.0 1.0 3 1 1", "2 1 2 2.0 1.0 3 1"), 14, "values"),
    (("3 0 1 4.0 1.0 7 7 7", "3 0 1 4.0 abc 7 7 7"), 15, "not a number"),
    (("1 1 1 2", "1 1 1 9"), 25, "atom ID 9"),
    (("3 atoms", "3 atomz"), 3, "not a header line"),
    (("Atoms # bpm/sphere", "Atoms # ellipsoid"), 11, "not supported"),
    (("3 0 1 4.0 1.0 7 7 7\n", ""), 14, "has 2 lines"),
    (("2 1 2 2.0 1.0 3 1 1", "2 1 3 2.0 1.0 3 1 1"), 14, "atom type 3 is not in the type map (it maps types 1-2)"),
    (("2 1 2 2.0 1.0 3 1 1", "2 1 0 2.0 1.0 3 1 1"), 14, "atom type 0"),
])
def test_malformed_files_name_the_line(tmp_path, change, line, what):
    path = tmp_path / "bad.data"
    path.write_text(GOOD.replace(*change))
    with pytest.raises(LammpsDataError) as info:
        read_data(path, types={1: 0, 2: 1})
    assert f"bad.data:{line}:" in str(info.value) and what in str(info.value)


def test_unknown_unit_style(tmp_path):
    path = tmp_path / "f.data"
    path.write_text(GOOD)
    with pytest.raises(LammpsDataError, match="unit style"):
        read_data(path, units="lj")


def test_styles_documented():
    assert set(STYLES) == {"sphere", "granular", "bpm/sphere", "hybrid granular molecular"}


def test_type_map_default_is_all_a_and_ranges_map_any_number_of_types(tmp_path):
    path = tmp_path / "f.data"
    path.write_text(GOOD.replace("2 1 2 2.0", "2 1 14 2.0"))
    assert read_data(path, units="nano").component.tolist() == [0, 0, 0]
    assert read_data(path, units="nano", types=parse_type_map("1-13:A, 14:B")).component.tolist() == [0, 1, 0]
    assert parse_type_map("1-3:B,4:A") == {1: 1, 2: 1, 3: 1, 4: 0}


@pytest.mark.parametrize("text, what", [("1-13", "TYPES:COMPONENT"), ("1:C", "A or B"), ("x:A", "atom type"),
                                        ("3-1:A", "lo <= hi"), ("1-3:A,3:B", "mapped twice"), ("0:A", "positive")])
def test_bad_type_maps_say_what_is_allowed(text, what):
    with pytest.raises(LammpsDataError, match=what):
        parse_type_map(text)


def test_contact_diameters_read_and_write_back(tmp_path):
    """LIGGGHTS-NANO's files hold the DEM (contact) diameter 2 (R + contact_shell)."""
    s = make_snapshot(n=10, m=0)
    path = write_data(s, tmp_path / "f.data", atom_style="sphere", radius="contact", contact_shell=0.1e-9)
    text = path.read_text()
    assert f"{2 * (s.radius[0] + 0.1e-9):.17g}" in text
    back = read_data(path, radius="contact", contact_shell=0.1e-9)
    np.testing.assert_allclose(back.radius, s.radius, rtol=1e-12)
    np.testing.assert_allclose(read_data(path).radius, s.radius + 0.1e-9, rtol=1e-12)
    np.testing.assert_array_equal(back.component, s.component)  # the title's type map, not the default
    with pytest.raises(LammpsDataError, match="nominal radius must be positive"):
        read_data(path, radius="contact", contact_shell=1e-6)


def _brute_molecule_bonds(pos, radius, box, molecule, factor):
    out = []
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            d = pos[j] - pos[i]
            d[:2] -= box[:2] * np.round(d[:2] / box[:2])
            if molecule[i] == molecule[j] > 0 and np.linalg.norm(d) < factor * (radius[i] + radius[j]):
                out.append((i, j))
    return np.array(out, dtype=np.int64).reshape(-1, 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_molecule_bonds_equal_brute_force_across_the_periodic_edges(seed):
    rng = np.random.default_rng(seed)
    n, box = 300, np.array([40e-9, 30e-9, 50e-9])
    pos = rng.uniform(0, 1, (n, 3)) * box
    pos[:20, 0] = rng.uniform(-1e-9, 1e-9, 20)  # across x = 0
    radius = rng.uniform(1.5e-9, 4e-9, n)
    molecule = rng.integers(0, 4, n)
    got = molecule_bonds(pos, radius, box, molecule, 1.01)
    want = _brute_molecule_bonds(pos, radius, box, molecule, 1.01)
    assert len(want) > 20
    np.testing.assert_array_equal(got, want)


def test_bonds_from_molecules_or_none(tmp_path):
    path = tmp_path / "f.data"
    path.write_text(GOOD.replace("2 1 2 2.0 1.0 3 1 1", "2 1 2 2.0 1.0 2.9 1 1"))  # r = 1.9 < 1.01 x 2
    assert read_data(path, units="nano", bonds="none").n_bonds == 0
    s = read_data(path, units="nano", bonds="molecules", bond_distance=1.01)
    np.testing.assert_array_equal(s.bonds, [[0, 1]])
    assert read_data(path, units="nano", bonds="molecules", bond_distance=0.9).n_bonds == 0
    sphere = write_data(make_snapshot(n=5, m=0), tmp_path / "g.data", atom_style="sphere")
    with pytest.raises(LammpsDataError, match="need molecule IDs"):
        read_data(sphere, bonds="molecules")

import numpy as np
import pytest

from helpers import make_snapshot
from taichi_dem.lammps_data import STYLES, LammpsDataError, read_data, write_data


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
    s = read_data(path, units="nano")
    np.testing.assert_allclose(s.pos[0], [1e-9, 1e-9, 2e-9])  # z shifted by zlo = -1
    np.testing.assert_allclose(s.radius, [1e-9, 1e-9, 2e-9])
    np.testing.assert_array_equal(s.component, [0, 1, 0])
    np.testing.assert_array_equal(s.aggregate, [0, 0, -1])
    np.testing.assert_allclose(s.vel[1], [0.1, 0, 0])  # nano: nm/ns = 1 m/s
    np.testing.assert_allclose(s.omega[1], [0, 0, 1e9])
    np.testing.assert_array_equal(s.bonds, [[0, 1]])
    np.testing.assert_allclose(s.box, [10e-9, 10e-9, 11e-9])


@pytest.mark.parametrize("change, line, what", [
    (("2 1 2 2.0 1.0 3 1 1", "2 1 2 2.0 1.0 3 1"), 14, "values"),
    (("3 0 1 4.0 1.0 7 7 7", "3 0 1 4.0 abc 7 7 7"), 15, "not a number"),
    (("1 1 1 2", "1 1 1 9"), 25, "atom ID 9"),
    (("3 atoms", "3 atomz"), 3, "not a header line"),
    (("Atoms # bpm/sphere", "Atoms # ellipsoid"), 11, "not supported"),
    (("3 0 1 4.0 1.0 7 7 7\n", ""), 14, "has 2 lines"),
    (("2 1 2 2.0 1.0 3 1 1", "2 1 3 2.0 1.0 3 1 1"), 14, "atom type 3"),
])
def test_malformed_files_name_the_line(tmp_path, change, line, what):
    path = tmp_path / "bad.data"
    path.write_text(GOOD.replace(*change))
    with pytest.raises(LammpsDataError) as info:
        read_data(path)
    assert f"bad.data:{line}:" in str(info.value) and what in str(info.value)


def test_unknown_unit_style(tmp_path):
    path = tmp_path / "f.data"
    path.write_text(GOOD)
    with pytest.raises(LammpsDataError, match="unit style"):
        read_data(path, units="lj")


def test_styles_documented():
    assert set(STYLES) == {"sphere", "granular", "bpm/sphere", "hybrid granular molecular"}

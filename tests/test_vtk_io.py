"""VTK files read back with vtk's XML readers, every array compared."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from taichi_dem.analysis.vtk_io import ImageStream, export_vtk, read_image, read_polydata, write_bonds, write_particles
from helpers import make_snapshot


def test_particles_read_back(tmp_path):
    s = make_snapshot(n=40, m=6)
    coord = np.arange(40) % 5
    data = read_polydata(write_particles(tmp_path / "p.vtp", s, {"coordination": coord}))
    np.testing.assert_array_equal(data["points"], s.pos)
    np.testing.assert_array_equal(data["cells"], np.arange(40))
    np.testing.assert_array_equal(data["radius"], s.radius)
    np.testing.assert_array_equal(data["diameter"], 2 * s.radius)
    np.testing.assert_array_equal(data["component"], s.component)
    np.testing.assert_array_equal(data["aggregate"], s.aggregate)
    np.testing.assert_array_equal(data["cluster"], s.cluster)
    np.testing.assert_array_equal(data["velocity"], s.vel)
    np.testing.assert_array_equal(data["id"], np.arange(40))
    np.testing.assert_array_equal(data["coordination"], coord)


def test_bonds_read_back(tmp_path):
    s = make_snapshot(n=40, m=6)
    ratio = np.linspace(0, 1, 6)
    data = read_polydata(write_bonds(tmp_path / "b.vtp", s, {"stress_ratio": ratio}))
    assert len(data["cells"]) == 12
    np.testing.assert_array_equal(data["intact"], s.bond_intact.astype(np.uint8))
    np.testing.assert_array_equal(data["radius"], s.bond_r)
    np.testing.assert_array_equal(data["stress_ratio"], ratio)
    np.testing.assert_array_equal(data["particle_i"], s.bonds[:, 0])
    # each line starts at its first particle and ends at the minimum image of the second
    start = data["points"][data["cells"][0::2]]
    end = data["points"][data["cells"][1::2]]
    np.testing.assert_allclose(start, s.pos[s.bonds[:, 0]])
    d = s.pos[s.bonds[:, 1]] - s.pos[s.bonds[:, 0]]
    d[:, :2] -= s.box[:2] * np.round(d[:, :2] / s.box[:2])
    np.testing.assert_allclose(end - start, d, atol=1e-20)


def test_export_writes_a_series_per_kind_of_dataset(tmp_path):
    s = make_snapshot(n=10, m=2).with_meta(time=2.5e-9)
    files = export_vtk(s, tmp_path / "vtk")
    assert [f.name for f in files] == ["particles.vtp", "particles.pvd", "particles_bonds.vtp", "bonds.pvd"]
    for series, member in (("particles.pvd", "particles.vtp"), ("bonds.pvd", "particles_bonds.vtp")):
        sets = ET.parse(tmp_path / "vtk" / series).getroot().findall("./Collection/DataSet")
        assert [d.get("file") for d in sets] == [member] and float(sets[0].get("timestep")) == 2.5e-9
    assert sorted(p.name for p in (tmp_path / "vtk").iterdir()) == sorted(f.name for f in files)
    assert [f.name for f in export_vtk(make_snapshot(n=10, m=0), tmp_path / "free")] == ["particles.vtp",
                                                                                        "particles.pvd"]


def test_glyphs_scaled_by_diameter_span_the_film_not_unit_spheres(tmp_path):
    """README "Viewing results in ParaView": open vtk/particles.pvd, Glyph with a Sphere scaled by
    `diameter` at factor 1. Every dataset the series lists carries `diameter`, and VTK's own glyph
    filter run that way gives glyphs of the particles' size: the bounds of the film, not of
    1 m spheres (what a block without the array gives)."""
    from vtkmodules.vtkFiltersCore import vtkGlyph3D
    from vtkmodules.vtkFiltersSources import vtkSphereSource
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    s = make_snapshot(n=40, m=6)
    folder = tmp_path / "vtk"
    export_vtk(s, folder)
    for entry in ET.parse(folder / "particles.pvd").getroot().findall("./Collection/DataSet"):
        reader = vtkXMLPolyDataReader()
        reader.SetFileName(str(folder / entry.get("file")))
        reader.Update()
        data = reader.GetOutput()
        assert data.GetPointData().HasArray("diameter")
        data.GetPointData().SetActiveScalars("diameter")
        sphere = vtkSphereSource()  # diameter 1: a glyph scaled by `diameter` is the particle
        glyph = vtkGlyph3D()
        glyph.SetInputData(data)
        glyph.SetSourceConnection(sphere.GetOutputPort())
        glyph.SetScaleModeToScaleByScalar()
        glyph.SetScaleFactor(1.0)
        glyph.Update()
        bounds = np.array(glyph.GetOutput().GetBounds()).reshape(3, 2)
        low, high = (s.pos - s.radius[:, None]).min(axis=0), (s.pos + s.radius[:, None]).max(axis=0)
        np.testing.assert_allclose(bounds[:, 0], low, rtol=0, atol=0.05 * s.radius.max())
        np.testing.assert_allclose(bounds[:, 1], high, rtol=0, atol=0.05 * s.radius.max())


@pytest.mark.parametrize("block_bytes", [64, 100, 1 << 20])
def test_image_streamed_in_slabs_reads_back(tmp_path, block_bytes):
    """A .vti written slab by slab (slabs across compression blocks, a block size the data is not a
    multiple of) reads back through VTK's reader equal to the whole array, with its geometry."""
    field = np.random.default_rng(0).random((7, 5, 11)).astype(np.float32)
    with ImageStream(tmp_path / "f.vti", "pore_diameter", field.shape, (1e-9, 2e-9, 3e-9), (5e-10, 1e-9, 0.0),
                     block_bytes=block_bytes) as image:
        for k0, k1 in ((0, 3), (3, 4), (4, 11)):
            image.write(field[:, :, k0:k1])
    back = read_image(tmp_path / "f.vti")
    assert np.array_equal(back["pore_diameter"], field)
    assert np.allclose(back["spacing"], (1e-9, 2e-9, 3e-9)) and np.allclose(back["origin"], (5e-10, 1e-9, 0.0))


def test_an_incomplete_image_is_not_left_behind(tmp_path):
    with pytest.raises(ValueError, match="3 of 4 slices"):
        with ImageStream(tmp_path / "f.vti", "x", (2, 2, 4), (1.0, 1.0, 1.0)) as image:
            image.write(np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match="does not fit"):
        with ImageStream(tmp_path / "f.vti", "x", (2, 2, 4), (1.0, 1.0, 1.0)) as image:
            image.write(np.zeros((2, 3, 4)))
    assert list(tmp_path.iterdir()) == []

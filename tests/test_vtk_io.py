"""VTK files read back with vtk's XML readers, every array compared."""
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from pathlib import Path

from taichi_dem.analysis.vtk_io import (WALL_PARTS, ImageStream, export_vtk, read_image, read_polydata, write_bonds,
                                        write_particles, write_walls)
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
    s = make_snapshot(n=10, m=2).with_meta(time_s=2.5e-9)
    files = export_vtk(s, tmp_path / "vtk")
    assert [f.name for f in files] == ["particles.vtp", "particles.pvd", "particles_bonds.vtp", "bonds.pvd",
                                       "walls.vtp", "walls.pvd", "open_in_paraview.py"]
    for series, member in (("particles.pvd", "particles.vtp"), ("bonds.pvd", "particles_bonds.vtp"),
                           ("walls.pvd", "walls.vtp")):
        sets = ET.parse(tmp_path / "vtk" / series).getroot().findall("./Collection/DataSet")
        assert [d.get("file") for d in sets] == [member] and float(sets[0].get("timestep")) == 2.5e-9
    assert sorted(p.name for p in (tmp_path / "vtk").iterdir()) == sorted(f.name for f in files)
    assert [f.name for f in export_vtk(make_snapshot(n=10, m=0), tmp_path / "free")] == [
        "particles.vtp", "particles.pvd", "walls.vtp", "walls.pvd", "open_in_paraview.py"]


@pytest.mark.parametrize("plate_z", [40e-9, float("nan")])
def test_walls_are_quads_at_their_heights_and_the_box_is_outlined(tmp_path, plate_z):
    """The substrate (and the plate) cover the periodic cell at their heights, the box outline
    is 12 edges of the cell's length, up to the box height or the plate, whichever is higher."""
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    box = np.array([30e-9, 20e-9, 25e-9])
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(write_walls(tmp_path / "w.vtp", box, plate_z)))
    reader.Update()
    poly = reader.GetOutput()
    plates = 1 if np.isfinite(plate_z) else 0
    assert poly.GetNumberOfPolys() == 1 + plates and poly.GetNumberOfLines() == 12
    data = read_polydata(tmp_path / "w.vtp")
    points, part = data["points"], data["part"]
    assert list(part) == [WALL_PARTS["box"]] * 12 + [WALL_PARTS["substrate"]] + [WALL_PARTS["plate"]] * plates
    top = max(box[2], plate_z) if plates else box[2]
    for k in range(poly.GetNumberOfCells()):
        ids = poly.GetCell(k).GetPointIds()
        corners = points[[ids.GetId(i) for i in range(ids.GetNumberOfIds())]]
        if k < 12:  # an edge of the box: along one axis, its whole length
            length = np.abs(corners[1] - corners[0])
            assert np.count_nonzero(length) == 1 and length.max() in (box[0], box[1], top)
        else:  # a wall: the cell at one height, a quad of area L_x L_y
            z = 0.0 if part[k] == WALL_PARTS["substrate"] else plate_z
            assert np.allclose(corners[:, 2], z) and data["z_m"][k] == z
            edges = np.roll(corners, -1, axis=0) - corners
            area = 0.5 * np.linalg.norm(np.cross(corners[2] - corners[0], corners[3] - corners[1]))
            assert area == pytest.approx(box[0] * box[1]) and np.allclose(np.linalg.norm(edges, axis=1)[[0, 2]], box[0])


def test_paraview_script_opens_the_series_with_glyphs_of_the_particles_size(tmp_path, monkeypatch):
    """vtk/open_in_paraview.py run against a stand-in for paraview.simple that records what it
    is asked: it opens files that exist, glyphs spheres of radius 0.5 scaled by `diameter` at
    factor 1 (the particle: test_glyphs_scaled_by_diameter...), colours by component, shows
    the bonds and the walls. ParaView itself is not installed here."""
    import runpy
    import sys
    import types

    calls = []

    class Proxy(types.SimpleNamespace):
        def __init__(self, kind, **kw):
            if "GlyphType" in kw:  # ParaView makes the named glyph source a proxy of its own
                kw["GlyphType"] = Proxy(kw["GlyphType"])
            super().__init__(kind=kind, **kw)
            calls.append(self)

        def __getattr__(self, name):  # sub-proxies (GlyphType.Radius), display properties, methods
            value = Proxy(name)
            object.__setattr__(self, name, value)
            return value

        def __call__(self, *args, **kw):
            calls.append((self.kind, args))

    simple = types.ModuleType("paraview.simple")
    for name in ("PVDReader", "XDMFReader", "Glyph", "Show", "GetActiveViewOrCreate", "GetAnimationScene"):
        setattr(simple, name, lambda *a, _n=name, **kw: Proxy(_n, args=a, **kw))
    for name in ("ColorBy", "Render", "ResetCamera", "Interact"):
        setattr(simple, name, lambda *a, _n=name, **kw: calls.append((_n, a)))
    monkeypatch.setitem(sys.modules, "paraview", types.ModuleType("paraview"))
    monkeypatch.setitem(sys.modules, "paraview.simple", simple)
    folder = tmp_path / "vtk"
    script = [f for f in export_vtk(make_snapshot(n=10, m=2), folder) if f.suffix == ".py"][0]
    runpy.run_path(str(script))
    readers = [c for c in calls if isinstance(c, Proxy) and c.kind == "PVDReader"]
    assert sorted(r.registrationName for r in readers) == ["bonds", "particles", "walls"]
    assert all((folder / r.FileName).is_file() and Path(r.FileName).parent == folder for r in readers)
    glyph = next(c for c in calls if isinstance(c, Proxy) and c.kind == "Glyph")
    assert glyph.Input.registrationName == "particles"
    assert glyph.GlyphType.kind == "Sphere" and glyph.GlyphType.Radius == 0.5
    assert glyph.ScaleArray == ["POINTS", "diameter"] and glyph.ScaleFactor == 1.0 and glyph.GlyphMode == "All Points"
    colours = [c[1][1] for c in calls if isinstance(c, tuple) and c[0] == "ColorBy"]
    assert colours == [("POINTS", "component"), ("CELLS", "intact"), ("CELLS", "part")]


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

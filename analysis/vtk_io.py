"""VTK writers for ParaView: particles as `.vtp` vertices, bonds as `.vtp` lines, `.pvd` series.

Coordinates and lengths are SI (m) like every file of taichi-dem. In ParaView, show particles
with the Point Gaussian representation (or the Glyph filter, Sphere glyph, scale array `diameter`,
scale factor 1) and colour by `component`, `aggregate` or `velocity`.

Particle point data: `radius`, `diameter` (m), `component`, `aggregate`, `cluster`, `velocity`
(m/s), `omega` (1/s), `id`,
plus any per-particle arrays the caller adds (`coordination`, potential, ...). Bond cell data:
`intact`, plus caller arrays such as `stress_ratio`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Mapping
from xml.sax.saxutils import quoteattr

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkImageData, vtkPolyData
from vtkmodules.vtkIOXML import vtkXMLImageDataWriter, vtkXMLPolyDataWriter

from taichi_dem.files import atomic_path, write_text
from taichi_dem.snapshot import Snapshot


def _array(name: str, values: np.ndarray):
    values = np.ascontiguousarray(values)
    if values.dtype == np.bool_:
        values = values.astype(np.uint8)
    arr = numpy_to_vtk(values, deep=True)
    arr.SetName(name)
    return arr


def _points(pos: np.ndarray) -> vtkPoints:
    pts = vtkPoints()
    pts.SetDataTypeToDouble()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(pos, dtype=np.float64), deep=True))
    return pts


def _cells(conn: np.ndarray) -> vtkCellArray:
    """Cells of equal size from an (M, k) connectivity array."""
    conn = np.asarray(conn, dtype=np.int64)
    m, k = conn.shape
    cells = vtkCellArray()
    cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, (m + 1) * k, k, dtype=np.int64), deep=True),
                  numpy_to_vtkIdTypeArray(np.ascontiguousarray(conn.reshape(-1)), deep=True))
    return cells


def _write(poly: vtkPolyData | vtkImageData, path: Path) -> Path:
    with atomic_path(path) as tmp:
        writer = vtkXMLPolyDataWriter() if isinstance(poly, vtkPolyData) else vtkXMLImageDataWriter()
        writer.SetFileName(str(tmp))
        writer.SetInputData(poly)
        writer.SetDataModeToAppended()
        writer.SetCompressorTypeToZLib()
        if writer.Write() != 1:
            raise OSError(f"VTK could not write {path}")
    return path


def particle_arrays(snap: Snapshot) -> dict[str, np.ndarray]:
    """The standard per-particle point data of a snapshot."""
    return {"radius": snap.radius, "diameter": 2.0 * snap.radius, "component": snap.component,
            "aggregate": snap.aggregate, "cluster": snap.cluster, "velocity": snap.vel, "omega": snap.omega,
            "id": np.arange(snap.n, dtype=np.int64)}


def write_particles(path: str | Path, snap: Snapshot,
                    point_data: Mapping[str, np.ndarray] | None = None) -> Path:
    """Particles as vertices with the standard point data and `point_data` (one row per particle)."""
    poly = vtkPolyData()
    poly.SetPoints(_points(snap.pos))
    poly.SetVerts(_cells(np.arange(snap.n).reshape(-1, 1)))
    for name, values in {**particle_arrays(snap), **(point_data or {})}.items():
        if len(values) != snap.n:
            raise ValueError(f"point data {name!r} has {len(values)} rows for {snap.n} particles")
        poly.GetPointData().AddArray(_array(name, values))
    return _write(poly, Path(path))


def write_bonds(path: str | Path, snap: Snapshot, cell_data: Mapping[str, np.ndarray] | None = None) -> Path:
    """Bonds as lines between particle centres, cell data `intact`, `radius` and `cell_data`.
    A bond across the periodic boundary is drawn to the minimum image of its second particle
    (that end point is an extra point, so the line is short, not a box-wide streak)."""
    i, j = snap.bonds[:, 0], snap.bonds[:, 1]
    d = snap.pos[j] - snap.pos[i]
    d[:, :2] -= snap.box[:2] * np.round(d[:, :2] / snap.box[:2])
    pts = np.concatenate([snap.pos[i], snap.pos[i] + d]) if snap.n_bonds else np.zeros((0, 3))
    m = snap.n_bonds
    poly = vtkPolyData()
    poly.SetPoints(_points(pts))
    poly.SetLines(_cells(np.stack([np.arange(m), np.arange(m, 2 * m)], axis=1)))
    arrays = {"intact": snap.bond_intact, "radius": snap.bond_r, "particle_i": i, "particle_j": j,
              **(cell_data or {})}
    for name, values in arrays.items():
        if len(values) != m:
            raise ValueError(f"cell data {name!r} has {len(values)} rows for {m} bonds")
        poly.GetCellData().AddArray(_array(name, values))
    return _write(poly, Path(path))


def write_pvd(path: str | Path, entries: list[tuple[float, str]]) -> Path:
    """A ParaView collection: (time in s, file name relative to the .pvd) per entry."""
    rows = "\n".join(f'    <DataSet timestep="{t:.9g}" group="" part="0" file={quoteattr(f)}/>'
                     for t, f in entries)
    text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n")
    return write_text(path, text)


def write_image(path: str | Path, fields: Mapping[str, np.ndarray], spacing: tuple[float, float, float],
                origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Path:
    """A `.vti` grid of point data arrays (nx, ny, nz) at points origin + (i, j, k) x spacing (m)."""
    shape = next(iter(fields.values())).shape
    image = vtkImageData()
    image.SetDimensions(*shape)
    image.SetSpacing(*spacing)
    image.SetOrigin(*origin)
    for name, values in fields.items():
        if values.shape != shape:
            raise ValueError(f"image array {name!r} has shape {values.shape}, expected {shape}")
        image.GetPointData().AddArray(_array(name, np.ravel(values, order="F")))  # VTK: x fastest
    return _write(image, Path(path))


def read_image(path: str | Path) -> dict[str, np.ndarray]:
    """Read a `.vti` back: `dimensions`, `spacing`, `origin` and every point array as (nx, ny, nz)."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLImageDataReader

    reader = vtkXMLImageDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    image = reader.GetOutput()
    dims = image.GetDimensions()
    out = {"dimensions": np.array(dims), "spacing": np.array(image.GetSpacing()), "origin": np.array(image.GetOrigin())}
    data = image.GetPointData()
    for k in range(data.GetNumberOfArrays()):
        out[data.GetArrayName(k)] = vtk_to_numpy(data.GetArray(k)).reshape(dims, order="F")
    return out


def read_polydata(path: str | Path) -> dict[str, np.ndarray]:
    """Read a `.vtp` back: `points`, `cells` (flat connectivity) and every point/cell array."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    poly = reader.GetOutput()
    out = {"points": vtk_to_numpy(poly.GetPoints().GetData()) if poly.GetPoints() else np.zeros((0, 3))}
    lines = poly.GetLines() if poly.GetNumberOfLines() else poly.GetVerts()
    out["cells"] = vtk_to_numpy(lines.GetConnectivityArray())
    for data in (poly.GetPointData(), poly.GetCellData()):
        for k in range(data.GetNumberOfArrays()):
            out[data.GetArrayName(k)] = vtk_to_numpy(data.GetArray(k))
    return out


def export_vtk(snap: Snapshot, folder: str | Path, name: str = "particles") -> list[Path]:
    """`<name>.vtp` (particles), `<name>_bonds.vtp` when there are bonds, and `series.pvd`
    collecting them at the snapshot's time (meta 'time', s; 0 when absent)."""
    folder = Path(folder)
    written = [write_particles(folder / f"{name}.vtp", snap)]
    if snap.n_bonds:
        written.append(write_bonds(folder / f"{name}_bonds.vtp", snap))
    t = float(snap.meta.get("time", 0.0))
    written.append(write_pvd(folder / "series.pvd", [(t, p.name) for p in written]))
    return written

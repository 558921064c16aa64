"""VTK writers for ParaView: particles as `.vtp` vertices, bonds as `.vtp` lines, the walls and
the periodic box as `.vtp` quads and lines, a `.pvd` series of each (docs/viewing.md).

Coordinates and lengths are SI (m) like every file of taichi-dem. In ParaView, show particles
with the Point Gaussian representation (or the Glyph filter, Sphere glyph, scale array `diameter`,
scale factor 1) and colour by `component`, `aggregate` or `velocity`.

Particle point data: `radius`, `diameter` (m), `component`, `aggregate`, `cluster`, `velocity`
(m/s), `omega` (1/s), `id`,
plus any per-particle arrays the caller adds (`coordination`, potential, ...). Bond cell data:
`intact`, plus caller arrays such as `stress_ratio`. Wall cell data: `part` (0 substrate,
1 plate, 2 box edges).
"""
from __future__ import annotations

import zlib
from pathlib import Path
from typing import Mapping
from xml.sax.saxutils import quoteattr

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
from vtkmodules.vtkCommonCore import vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

from taichi_dem.files import atomic_path, write_text
from taichi_dem.measure import minimum_image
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


def _write(poly: vtkPolyData, path: Path) -> Path:
    """Appended raw binary, uncompressed: particle and bond arrays are mostly floats, which zlib
    shrinks by 0-3 % at 8x the write time (benchmarks/frames.py: 20,000 particles in 14 ms
    raw, 104-150 ms with zlib, 53 ms with LZ4, the raw file the smallest of the three)."""
    with atomic_path(path) as tmp:
        writer = vtkXMLPolyDataWriter()
        writer.SetFileName(str(tmp))
        writer.SetInputData(poly)
        writer.SetDataModeToAppended()
        writer.SetCompressorTypeToNone()
        writer.EncodeAppendedDataOff()
        if writer.Write() != 1:
            raise OSError(f"VTK could not write {path}")
    return path


def particle_arrays(snap: Snapshot, point_data: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """The standard per-particle point data of a snapshot and `point_data` (one row per particle)."""
    arrays = {"radius": snap.radius, "diameter": 2.0 * snap.radius, "component": snap.component,
              "aggregate": snap.aggregate, "cluster": snap.cluster, "velocity": snap.vel, "omega": snap.omega,
              "id": np.arange(snap.n, dtype=np.int64), **(point_data or {})}
    for name, values in arrays.items():
        if len(values) != snap.n:
            raise ValueError(f"point data {name!r} has {len(values)} rows for {snap.n} particles")
    return arrays


def write_particles(path: str | Path, snap: Snapshot,
                    point_data: Mapping[str, np.ndarray] | None = None) -> Path:
    """Particles as vertices with the point data of `particle_arrays`."""
    poly = vtkPolyData()
    poly.SetPoints(_points(snap.pos))
    poly.SetVerts(_cells(np.arange(snap.n).reshape(-1, 1)))
    for name, values in particle_arrays(snap, point_data).items():
        poly.GetPointData().AddArray(_array(name, values))
    return _write(poly, Path(path))


def bond_lines(snap: Snapshot, cell_data: Mapping[str, np.ndarray] | None = None
               ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The bonds as lines: end points (2M, 3), line k from point k to point M + k, and the cell
    data `intact`, `radius`, `particle_i`, `particle_j` and `cell_data`. A bond across the
    periodic boundary is drawn to the minimum image of its second particle (that end point is an
    extra point, so the line is short, not a box-wide streak)."""
    i, j = snap.bonds[:, 0], snap.bonds[:, 1]
    d = minimum_image(snap.pos[j] - snap.pos[i], snap.box)
    pts = np.concatenate([snap.pos[i], snap.pos[i] + d]) if snap.n_bonds else np.zeros((0, 3))
    arrays = {"intact": snap.bond_intact, "radius": snap.bond_r, "particle_i": i, "particle_j": j,
              **(cell_data or {})}
    for name, values in arrays.items():
        if len(values) != snap.n_bonds:
            raise ValueError(f"cell data {name!r} has {len(values)} rows for {snap.n_bonds} bonds")
    return pts, arrays


def write_bonds(path: str | Path, snap: Snapshot, cell_data: Mapping[str, np.ndarray] | None = None) -> Path:
    """Bonds as lines between particle centres (`bond_lines`)."""
    pts, arrays = bond_lines(snap, cell_data)
    m = snap.n_bonds
    poly = vtkPolyData()
    poly.SetPoints(_points(pts))
    poly.SetLines(_cells(np.stack([np.arange(m), np.arange(m, 2 * m)], axis=1)))
    for name, values in arrays.items():
        poly.GetCellData().AddArray(_array(name, values))
    return _write(poly, Path(path))


SERIES = ("particles", "bonds", "walls")  # one .pvd each
WALL_PARTS = {"substrate": 0, "plate": 1, "box": 2}
_BOX_EDGES = np.array([[0, 1], [1, 3], [3, 2], [2, 0], [4, 5], [5, 7], [7, 6], [6, 4], [0, 4], [1, 5], [2, 6], [3, 7]])


def write_walls(path: str | Path, box: np.ndarray, plate_z: float = float("nan"), meshes: Mapping | None = None
                ) -> Path:
    """The substrate (z = 0) and, when plate_z is finite, the plate as quads over the periodic
    cell [0, L_x] x [0, L_y], or as their meshes where `meshes` has one ({"substrate"/"plate":
    `wall_mesh.WallMesh` in the scene's frame}; the plate's moved so its face is at plate_z), and
    the box outline up to max(box height, plate) as 12 lines (m); cell data `part` (WALL_PARTS)
    and `z_m` (the face's height; NaN for the box)."""
    lx, ly, lz = (float(v) for v in box)
    meshes = meshes or {}
    walls = [("substrate", 0.0)] + ([("plate", float(plate_z))] if np.isfinite(plate_z) else [])
    corners = np.array([[x, y] for y in (0.0, ly) for x in (0.0, lx)])  # 0 (0,0), 1 (x,0), 2 (0,y), 3 (x,y)
    points, polys, part, z_m = [], [], [], []
    for name, z in walls:
        start = sum(len(p) for p in points)
        if name in meshes:
            mesh = meshes[name]
            points.append(mesh.points + [0.0, 0.0, z - mesh.face_z])
            polys.append(mesh.triangles + start)
        else:
            points.append(np.column_stack([corners, np.full(4, z)]))
            polys.append(np.array([[0, 1, 3, 2]]) + start)
        part += [WALL_PARTS[name]] * len(polys[-1])
        z_m += [z] * len(polys[-1])
    top = max([lz] + [z for _, z in walls])
    cube = np.concatenate([np.column_stack([corners, np.full(4, z)]) for z in (0.0, top)])
    offset = sum(len(p) for p in points)
    poly = vtkPolyData()
    poly.SetPoints(_points(np.concatenate(points + [cube])))
    cells = vtkCellArray()
    for block in polys:  # quads and triangles in one cell array
        for cell in block:
            cells.InsertNextCell(len(cell), [int(v) for v in cell])
    poly.SetPolys(cells)
    poly.SetLines(_cells(_BOX_EDGES + offset))
    # VTK orders the cells of a polydata verts, lines, polys, strips: the box edges come first
    poly.GetCellData().AddArray(_array("part", np.concatenate([np.full(12, WALL_PARTS["box"]), part]).astype(np.int32)))
    poly.GetCellData().AddArray(_array("z_m", np.concatenate([np.full(12, np.nan), z_m])))
    return _write(poly, Path(path))


def write_pvd(path: str | Path, entries: list[tuple[float, str]]) -> Path:
    """A ParaView collection: (time in s, file name relative to the .pvd) per entry."""
    rows = "\n".join(f'    <DataSet timestep="{t:.17g}" group="" part="0" file={quoteattr(f)}/>'
                     for t, f in entries)
    text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n")
    return write_text(path, text)


class ImageStream:
    """A `.vti` grid of one float32 point array (nx, ny, nz) at points origin + (i, j, k) x spacing
    (m), written slab by slab along z (VTK stores x fastest, so a slab of whole z-slices is one
    contiguous run): a grid analysed in chunks never has to be held whole. Appended raw data in
    zlib blocks, as VTK's own writer makes them (the block sizes are filled in at the end);
    written to a temporary name and renamed when complete, discarded on error or when the slabs
    do not add up to nz."""

    def __init__(self, path: str | Path, name: str, shape: tuple[int, int, int],
                 spacing: tuple[float, float, float], origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 block_bytes: int = 1 << 20):
        self.path, self.name, self.shape = Path(path), name, tuple(int(n) for n in shape)
        self.spacing, self.origin, self.block = spacing, origin, int(block_bytes)
        self.total = 4 * self.shape[0] * self.shape[1] * self.shape[2]
        self.blocks = max(1, -(-self.total // self.block))
        self.slices = 0

    def __enter__(self) -> "ImageStream":
        self._atomic = atomic_path(self.path)
        self._file = open(self._atomic.__enter__(), "wb")
        nx, ny, nz = self.shape
        extent = f"0 {nx - 1} 0 {ny - 1} 0 {nz - 1}"
        head = ('<?xml version="1.0"?>\n<VTKFile type="ImageData" version="1.0" byte_order="LittleEndian" '
                'header_type="UInt64" compressor="vtkZLibDataCompressor">\n'
                f'  <ImageData WholeExtent="{extent}" Origin="{" ".join(map(repr, map(float, self.origin)))}" '
                f'Spacing="{" ".join(map(repr, map(float, self.spacing)))}">\n'
                f'    <Piece Extent="{extent}">\n      <PointData Scalars={quoteattr(self.name)}>\n'
                f'        <DataArray type="Float32" Name={quoteattr(self.name)} format="appended" offset="0"/>\n'
                '      </PointData>\n    </Piece>\n  </ImageData>\n  <AppendedData encoding="raw">\n   _')
        self._file.write(head.encode())
        self._sizes_at = self._file.tell() + 24  # after: blocks, block size, last block size
        last = self.total - (self.blocks - 1) * self.block
        self._file.write(np.array([self.blocks, self.block, last] + [0] * self.blocks, "<u8").tobytes())
        self._pending, self._sizes = b"", []
        return self

    def write(self, slab: np.ndarray) -> None:
        """The next slices: an (nx, ny, k) array."""
        if slab.shape[:2] != self.shape[:2] or self.slices + slab.shape[2] > self.shape[2]:
            raise ValueError(f"slab of shape {slab.shape} after {self.slices} slices does not fit {self.shape}")
        self.slices += slab.shape[2]
        data = memoryview(np.asfortranarray(slab, dtype="<f4").ravel(order="F")).cast("B")  # x fastest
        start = 0
        if self._pending:  # first fill the block left open by the last slab
            start = min(len(data), self.block - len(self._pending))
            self._pending += bytes(data[:start])
            if len(self._pending) < self.block:
                return
            self._compress(self._pending)
        while len(data) - start >= self.block:
            self._compress(data[start:start + self.block])
            start += self.block
        self._pending = bytes(data[start:])

    def _compress(self, data: bytes | memoryview) -> None:
        packed = zlib.compress(data)
        self._sizes.append(len(packed))
        self._file.write(packed)

    def _finish(self) -> None:
        if self.slices != self.shape[2]:
            raise ValueError(f"{self.path}: {self.slices} of {self.shape[2]} slices written")
        if self._pending or not self._sizes:
            self._compress(self._pending)
        self._file.write(b"\n  </AppendedData>\n</VTKFile>\n")
        self._file.seek(self._sizes_at)
        self._file.write(np.array(self._sizes, "<u8").tobytes())

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._finish()
        except BaseException as err:
            exc_type, exc, tb = type(err), err, err.__traceback__
            raise
        finally:
            self._file.close()
            self._atomic.__exit__(exc_type, exc, tb)  # renamed when complete, removed otherwise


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


def export_vtk(snap: Snapshot, folder: str | Path, name: str = "particles", meshes: Mapping | None = None
               ) -> list[Path]:
    """`<name>.vtp` (particles) and `particles.pvd`, its series; with bonds `<name>_bonds.vtp`
    and `bonds.pvd`; `walls.vtp` (the substrate, the plate where the state has one, the box) and
    `walls.pvd` (the walls' `meshes` where given, `write_walls`); each series at the snapshot's time (meta 'time_s', s; 0 when absent). One
    series per kind of dataset: ParaView reads a collection of several files of one time step as
    one multiblock, and a glyph filter scaled by the particles' `diameter` then finds no such
    array on the bonds block and draws unit spheres. Then `open_in_paraview.py`, showing the
    frames a DEM stage wrote into the folder, or these files (`series_to_show`)."""
    folder = Path(folder)
    t = float(snap.meta.get("time_s", 0.0))
    particles = write_particles(folder / f"{name}.vtp", snap)
    written = [particles, write_pvd(folder / "particles.pvd", [(t, particles.name)])]
    if snap.n_bonds:
        bonds = write_bonds(folder / f"{name}_bonds.vtp", snap)
        written += [bonds, write_pvd(folder / "bonds.pvd", [(t, bonds.name)])]
    walls = write_walls(folder / "walls.vtp", snap.box, snap.plate_z, meshes)
    written += [walls, write_pvd(folder / "walls.pvd", [(t, walls.name)])]
    return written + [write_paraview_script(folder / "open_in_paraview.py", series_to_show(folder))]


def series_to_show(folder: str | Path) -> dict[str, str]:
    """The series a ParaView script in `folder` opens: the frames of the last DEM stage that
    wrote some there (compaction, else relax; of a series' last run; .xdmf where written), else
    the state's own; paths relative to `folder`."""
    def files(where: Path) -> dict[str, str]:
        out = {}
        for name in SERIES:
            found = [where / f"{name}{ext}" for ext in (".xdmf", ".pvd") if (where / f"{name}{ext}").is_file()]
            if found:
                out[name] = found[0].relative_to(folder).as_posix()
        return out

    folder = Path(folder)
    for stage in ("compaction", "relax"):
        runs = sorted((folder / stage).glob("run_*/walls.pvd"), key=lambda p: int(p.parent.name[4:]))
        shown = files(runs[-1].parent if runs else folder / stage)
        if "particles" in shown:
            return shown
    return files(folder)


_PARAVIEW_SCRIPT = '''"""Open this run in ParaView (5.10 or newer): `pvpython {name}` from this folder (the window stays
open), or in ParaView Tools > Python Shell > Run Script. Written by taichi-dem's export stage.

Particles: spheres (Glyph, Sphere of radius 0.5 scaled by `diameter`) coloured by `component`;
bridges: lines coloured by `intact`; walls: the substrate and the plate as quads, the periodic
box as lines. Lengths are in metres. Press Play to run through a time series.
"""
import os
import sys

from paraview.simple import (ColorBy, GetActiveViewOrCreate, GetAnimationScene, Glyph, Interact, PVDReader,
                             Render, ResetCamera, Show, XDMFReader)

HERE = os.path.dirname(os.path.abspath(__file__)) if "__file__" in globals() else os.getcwd()
SERIES = {series!r}


def reader(name):
    path = os.path.join(HERE, SERIES[name])
    if path.endswith(".xdmf"):  # the frames as XDMF + HDF5 ([export] series_format = "xdmf")
        return XDMFReader(registrationName=name, FileNames=[path])
    return PVDReader(registrationName=name, FileName=path)


view = GetActiveViewOrCreate("RenderView")
particles = reader("particles")
spheres = Glyph(registrationName="spheres", Input=particles, GlyphType="Sphere")
spheres.ScaleArray = ["POINTS", "diameter"]
spheres.ScaleFactor = 1.0
spheres.GlyphMode = "All Points"
spheres.GlyphType.Radius = 0.5
ColorBy(Show(spheres, view), ("POINTS", "component"))
if "bonds" in SERIES:
    bonds = reader("bonds")
    ColorBy(Show(bonds, view), ("CELLS", "intact"))
walls = reader("walls")
wall_display = Show(walls, view)
ColorBy(wall_display, ("CELLS", "part"))
wall_display.Opacity = 0.35
GetAnimationScene().UpdateAnimationUsingDataTimeSteps()
view.CameraPosition = [0.5, -3.0, 0.6]
view.CameraFocalPoint = [0.5, 0.5, 0.4]
view.CameraViewUp = [0.0, 0.0, 1.0]
ResetCamera(view)
Render(view)
if sys.argv and sys.argv[0].endswith("{name}"):  # run by pvpython: keep the window open
    Interact(view)
'''


def write_paraview_script(path: str | Path, series: Mapping[str, str]) -> Path:
    """A ParaView Python script at `path` that shows the series {"particles", "bonds" (optional),
    "walls"} (paths relative to the script's folder) with glyphs (docs/viewing.md)."""
    path = Path(path)
    missing = [f for f in series.values() if not (path.parent / f).is_file()]
    if missing or not {"particles", "walls"} <= set(series):
        raise ValueError(f"ParaView script {path}: series {dict(series)} incomplete or missing {missing}")
    return write_text(path, _PARAVIEW_SCRIPT.format(name=path.name, series=dict(series)))

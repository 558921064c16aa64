"""Walls from meshes (docs/models/walls.md, "Walls from meshes"): a LIGGGHTS scene describes its
walls as STL meshes (`fix mesh/surface file wall.stl scale S move dx dy dz`); `[walls.substrate]
mesh` and `[walls.plate] mesh` read them with meshio and make them the plane walls the solver has.

A mesh is accepted when every facet is horizontal (its normal along z) or vertical (the sides of a
slab, which touch no particle of a laterally periodic film); a tilted facet is refused, since
curved or inclined walls are not modelled. The working face is the mesh's highest level of
horizontal facets for the substrate (the particles are above it) and its lowest for the plate;
facets at other levels lie behind it. The face must span the periodic cell (`check_covers`).

The meshes are in the frame of the scene's input: the substrate's face becomes z = 0 (for a
LAMMPS/LIGGGHTS data file, `run.import.substrate_z`), the plate's face its start
(`compaction.plate_start`, above the substrate's face); `config.validate_config` fills both in.
Lengths in m.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FLAT = 1e-9  # |n_z| within this of 1 (horizontal) or of 0 (vertical)


class WallMeshError(ValueError):
    """A wall mesh that cannot be read or is not a plane wall; the message names the key and file."""


@dataclass(frozen=True)
class WallMesh:
    """A wall mesh after scale and move: `points` (P, 3) and `triangles` (T, 3) in the input's
    frame (m), the working face's height `face_z`, its area and lateral bounds (x0, x1, y0, y1)."""

    points: np.ndarray
    triangles: np.ndarray
    face_z: float
    face_area: float
    face_bounds: tuple[float, float, float, float]

    def moved(self, shift) -> "WallMesh":
        """The same mesh translated by `shift` (3,)."""
        shift = np.asarray(shift, dtype=np.float64)
        x0, x1, y0, y1 = self.face_bounds
        return WallMesh(self.points + shift, self.triangles, self.face_z + shift[2], self.face_area,
                        (x0 + shift[0], x1 + shift[0], y0 + shift[1], y1 + shift[1]))


def read_wall_mesh(path: str | Path, key: str, side: str, scale: float = 1.0, move=(0.0, 0.0, 0.0)) -> WallMesh:
    """The mesh file `path` (config key `key`, for error messages) as the wall `side`
    ("substrate" or "plate"), its points x scale + move (LIGGGHTS's order)."""
    import meshio

    path = Path(path)
    where = f"{key} = {str(path)!r}"
    if not path.is_file():
        raise WallMeshError(f"{where}: no such file (an STL mesh, or another format meshio reads)")
    try:
        with warnings.catch_warnings():  # meshio's binary-STL test overflows on ASCII files' first bytes
            warnings.simplefilter("ignore", RuntimeWarning)
            mesh = meshio.read(path)
    except Exception as exc:  # meshio raises its own ReadError and plain errors from its parsers
        raise WallMeshError(f"{where}: meshio cannot read it ({exc})") from None
    triangles = [c.data for c in mesh.cells if c.type == "triangle"]
    others = sorted({c.type for c in mesh.cells} - {"triangle"})
    if others or not triangles:
        raise WallMeshError(f"{where}: expected a surface of triangles, found {others or 'no cells'}")
    points = np.asarray(mesh.points, dtype=np.float64) * float(scale) + np.asarray(move, dtype=np.float64)
    tri = np.concatenate(triangles).astype(np.int64)
    corners = points[tri]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    area = 0.5 * np.linalg.norm(normal, axis=1)
    keep = area > 1e-12 * max(float(np.ptp(points, axis=0).max()), 1e-300) ** 2  # degenerate facets show no normal
    tri, corners, area = tri[keep], corners[keep], area[keep]
    n_z = np.abs(normal[keep, 2]) / (2.0 * area)
    tilted = np.flatnonzero((n_z < 1.0 - FLAT) & (n_z > FLAT))
    if len(tilted):
        k = tilted[0]
        raise WallMeshError(f"{where}: facet {int(np.flatnonzero(keep)[k])} is inclined (normal at "
                            f"{np.degrees(np.arccos(min(n_z[k], 1.0))):.3g} degrees to z): a wall must be a plane "
                            "parallel to the substrate (horizontal facets, vertical sides); curved or inclined walls "
                            "are not modelled")
    flat = n_z >= 1.0 - FLAT
    if not flat.any():
        raise WallMeshError(f"{where}: no horizontal facet: the mesh has no face parallel to the substrate")
    z = corners[flat, :, 2].mean(axis=1)
    face_z = float(z.max() if side == "substrate" else z.min())
    tol = 1e-9 * max(float(np.ptp(points, axis=0).max()), abs(face_z), 1e-300)
    on_face = np.abs(z - face_z) <= tol
    face = corners[flat][on_face]
    bounds = (float(face[..., 0].min()), float(face[..., 0].max()), float(face[..., 1].min()), float(face[..., 1].max()))
    return WallMesh(points, tri, face_z, float(area[flat][on_face].sum()), bounds)


def check_covers(mesh: WallMesh, key: str, cell: tuple[float, float], origin=(0.0, 0.0)) -> None:
    """WallMeshError unless the mesh's face spans the periodic cell [x0, x0 + L_x] x [y0, y0 + L_y]
    (m; its bounds reach the cell's and its area is at least the cell's): a plane wall acts
    everywhere in the cell, so a smaller face would be a wall where the mesh has none."""
    x0, y0 = (float(v) for v in origin)
    lx, ly = (float(v) for v in cell)
    fx0, fx1, fy0, fy1 = mesh.face_bounds
    slack = 1e-9 * max(lx, ly)
    if fx0 > x0 + slack or fx1 < x0 + lx - slack or fy0 > y0 + slack or fy1 < y0 + ly - slack or \
            mesh.face_area < lx * ly * (1.0 - 1e-9):
        raise WallMeshError(f"{key}: the mesh's face spans x [{fx0:.6g}, {fx1:.6g}] m, y [{fy0:.6g}, {fy1:.6g}] m "
                            f"({mesh.face_area:.6g} m^2), not the periodic cell x [{x0:.6g}, {x0 + lx:.6g}] m, "
                            f"y [{y0:.6g}, {y0 + ly:.6g}] m: a plane wall would act where the mesh has none")


def meshes(cfg) -> dict[str, WallMesh]:
    """The walls of `cfg` ([walls.substrate], [walls.plate]) given as meshes, read, in the frame
    of the scene's input: {"substrate": ..., "plate": ...} for those with a `mesh`."""
    out = {}
    for side in ("substrate", "plate"):
        wall = getattr(cfg.walls, side)
        if wall.mesh is not None:
            out[side] = read_wall_mesh(wall.mesh, f"walls.{side}.mesh", side, wall.mesh_scale, wall.mesh_move)
    return out


def resolved(cfg):
    """`cfg` with what its wall meshes say filled in: the substrate mesh's face is z = 0 (for a
    data-file input its `run.import.substrate_z`), the plate mesh's face above it is
    `compaction.plate_start`. A value the config gives as well must agree (to 1e-12 m); the plate
    mesh needs the substrate's height (a substrate mesh, run.import.substrate_z, or an input that
    is already a state) and displacement control (the force servo starts above the film)."""
    from taichi_dem.inputs import is_state_file

    found = meshes(cfg)
    if not found:
        return cfg
    data_file = cfg.run.input is not None and Path(cfg.run.input).is_file() and not is_state_file(Path(cfg.run.input))
    imp, comp = cfg.run.import_, cfg.compaction
    substrate = found["substrate"].face_z if "substrate" in found else None
    if substrate is not None and data_file:
        _agree("run.import.substrate_z", imp.substrate_z, substrate, "walls.substrate.mesh")
        imp = imp.model_copy(update={"substrate_z": substrate})
    if "plate" in found:
        if substrate is None:
            substrate = imp.substrate_z if data_file else 0.0
        if substrate is None:
            raise WallMeshError("walls.plate.mesh: the plate's height above the substrate needs the substrate's: give "
                                "walls.substrate.mesh or run.import.substrate_z")
        if comp.control != "displacement":
            raise WallMeshError("walls.plate.mesh places the plate's start (compaction.plate_start), a key of "
                                "compaction.control = \"displacement\"; the force servo starts start_gap above the film")
        start = found["plate"].face_z - substrate
        if not start > 0:
            raise WallMeshError(f"walls.plate.mesh: its face is {start:.6g} m above the substrate's face; the plate "
                                "must start above it")
        _agree("compaction.plate_start", comp.plate_start, start, "walls.plate.mesh")
        comp = comp.model_copy(update={"plate_start": start})
    run = cfg.run.model_copy(update={"import_": imp})
    return cfg.model_copy(update={"run": run, "compaction": comp})


def _agree(key: str, given: float | None, derived: float, source: str) -> None:
    if given is not None and abs(given - derived) > 1e-12:
        raise WallMeshError(f"{key} = {given:.9g} m disagrees with {source}, whose face gives {derived:.9g} m: "
                            f"leave {key} out or make them agree")


def scene_meshes(cfg, snap) -> dict[str, WallMesh]:
    """The wall meshes moved into the scene's frame (the one of `snap`, m): x and y by the data
    file's lower corner (`snap.meta["origin_m"]`, none for other inputs), z so that the
    substrate's face is at 0 and the plate's at the plate's start (it moves with the plate);
    WallMeshError when a face does not span the state's periodic cell (`check_covers`)."""
    found = meshes(cfg)
    origin = np.asarray(snap.meta.get("origin_m", (0.0, 0.0, 0.0)), dtype=np.float64)
    out = {}
    for side, mesh in found.items():
        face = 0.0 if side == "substrate" else float(cfg.compaction.plate_start or 0.0)
        out[side] = mesh.moved((-origin[0], -origin[1], face - mesh.face_z))
        check_covers(out[side], f"walls.{side}.mesh", snap.box[:2])
    return out

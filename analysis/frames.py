"""Sinks for the frames of a DEM stage (`taichi_dem.scenes.frames`; docs/viewing.md).

`VtkFrames` writes every frame as `particles_<step>.vtp`, `bonds_<step>.vtp` and
`walls_<step>.vtp` into a folder with their series `particles.pvd`, `bonds.pvd`, `walls.pvd`
(timestep = the scene's simulated time, s), rewritten after each frame so that a killed run
leaves series that open. `SideMovie` keeps side views of the film spread over the run (at most
2 x `frames` of them: when there are more, every other one is dropped and the spacing doubles)
as PNG files and joins them into a GIF at the end. `StageFrames` hands each frame to both.

A resumed stage starts again at its checkpoint's step: each sink drops what it holds from that
step on (frames of the killed run's future), so a resumed stage ends with the frames of an
uninterrupted one.
"""
from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from taichi_dem.analysis.projection import side_view
from taichi_dem.analysis.vtk_io import (SERIES, bond_lines, particle_arrays, write_bonds, write_particles, write_pvd,
                                        write_walls)
from taichi_dem.files import atomic_path, write_text
from taichi_dem.scenes.frames import Frame

PLATE_GREY = (120, 120, 120)


def frame_point_data(frame: Frame) -> dict[str, np.ndarray]:
    """What a frame adds to the particles' point data: `force` (N), `force_magnitude`, `coordination`."""
    force = frame.force_N
    return {"force": force, "force_magnitude": np.linalg.norm(force, axis=1), "coordination": frame.coordination}


class VtkFrames:
    """Frames of one run into `folder` (module docstring): the `series` named (all three by
    default), the walls as their `meshes` where the config gives some (`write_walls`)."""

    def __init__(self, folder: str | Path, meshes: dict | None = None, series: tuple[str, ...] = SERIES):
        self.folder, self.meshes, self.series = Path(folder), meshes, series
        self.entries: dict[str, list[tuple[float, str, int]]] | None = None  # series: (time, file, step)

    def _existing(self, step: int) -> dict[str, list[tuple[float, str, int]]]:
        """The entries before `step` of the series a killed run left (none for a fresh folder)."""
        out: dict[str, list[tuple[float, str, int]]] = {}
        for name in self.series:
            path = self.folder / f"{name}.pvd"
            sets = ET.parse(path).getroot().findall("./Collection/DataSet") if path.is_file() else []
            entries = [(float(d.get("timestep")), d.get("file"), int(d.get("file").rsplit("_", 1)[1].split(".")[0]))
                       for d in sets]
            out[name] = [e for e in entries if e[2] < step]
        return out

    def __call__(self, frame: Frame) -> None:
        if self.entries is None:
            self.entries = self._existing(frame.step)
        snap, files = frame.snapshot, {}
        if "particles" in self.series:
            files["particles"] = write_particles(self.folder / f"particles_{frame.step:09d}.vtp", snap,
                                                 frame_point_data(frame))
        if "bonds" in self.series and snap.n_bonds:
            files["bonds"] = write_bonds(self.folder / f"bonds_{frame.step:09d}.vtp", snap, frame.bond_stresses)
        if "walls" in self.series:
            files["walls"] = write_walls(self.folder / f"walls_{frame.step:09d}.vtp", snap.box, frame.plate_z_m,
                                         self.meshes)
        for name in self.series:
            kept = self.entries[name]
            if name in files:
                kept.append((frame.time_s, files[name].name, frame.step))
            if kept:
                write_pvd(self.folder / f"{name}.pvd", [(t, f) for t, f, _ in kept])

    @property
    def count(self) -> int:
        """Frames written (those of the first series)."""
        return len(self.entries[self.series[0]]) if self.entries else 0


class XdmfFrames:
    """Frames of one run into `folder` as one HDF5 file, `frames.h5`, and an XDMF 2 file per
    series, `particles.xdmf` and `bonds.xdmf`: a temporal collection of grids, each with its own
    geometry (the particles move), rewritten after each frame. In the HDF5 file a group per
    series and frame (/particles/<step>/points and one dataset per array, the frame's time as the
    group's `time_s`), the cells once per size (/cells/particles_<n>). The walls go as `.vtp`
    frames with `walls.pvd` (VtkFrames). One series per file, as with the .pvd: a file of both
    would open as one multiblock. ParaView opens the .xdmf files with its XDMF reader."""

    H5 = "frames.h5"

    def __init__(self, folder: str | Path, meshes: dict | None = None):
        self.folder = Path(folder)
        self.walls = VtkFrames(folder, meshes, ("walls",))
        self.grids: dict[str, dict[int, str]] | None = None  # series: {step: its <Grid> element}

    def __call__(self, frame: Frame) -> None:
        import h5py

        snap = frame.snapshot
        series = {"particles": (snap.pos, particle_arrays(snap, frame_point_data(frame)))}
        if snap.n_bonds:
            series["bonds"] = bond_lines(snap, frame.bond_stresses)
        self.folder.mkdir(parents=True, exist_ok=True)
        with h5py.File(self.folder / self.H5, "a") as h5:
            if self.grids is None:  # a fresh file, or the one a killed run left: its past kept
                self.grids = {}
                for name in ("particles", "bonds"):
                    group = h5.require_group(name)
                    for old in [k for k in group if int(k) >= frame.step]:
                        del group[old]
                    self.grids[name] = {int(k): _grid(name, h5, k, self.H5) for k in group}
            for name, (points, arrays) in series.items():
                key = self._write(h5, name, frame, points, arrays)
                self.grids[name][frame.step] = _grid(name, h5, key, self.H5)
        for name, grids in self.grids.items():
            if grids:
                write_text(self.folder / f"{name}.xdmf", _xdmf(name, [grids[k] for k in sorted(grids)]))
        self.walls(frame)

    @staticmethod
    def _write(h5, name: str, frame: Frame, points: np.ndarray, arrays: dict[str, np.ndarray]) -> str:
        """The frame's group of series `name`; returns its key."""
        key = f"{frame.step:09d}"
        step = h5[name].create_group(key)
        step.attrs["time_s"] = frame.time_s
        step.create_dataset("points", data=np.ascontiguousarray(points, dtype=np.float64))
        for array, values in arrays.items():
            values = np.asarray(values)
            step.create_dataset(array, data=values.astype(np.uint8) if values.dtype == np.bool_ else values)
        cells = _cells_key(name, len(points))
        if cells not in h5:
            n = len(points)
            h5.create_dataset(cells, data=np.arange(n).reshape(-1, 1) if name == "particles" else
                              np.stack([np.arange(n // 2), np.arange(n // 2, n)], axis=1))  # `bond_lines`
        return key

    @property
    def count(self) -> int:
        return self.walls.count


def _cells_key(name: str, points: int) -> str:
    return f"cells/{name}_{points}"


_XDMF_TYPES = {"f": "Float", "i": "Int", "u": "UInt"}


def _grid(name: str, h5, key: str, h5_name: str) -> str:
    """The XDMF 2 <Grid> of frame `key` of series `name`: particles as Polyvertex cells of 1 node,
    bonds as Polyline cells of 2, its geometry and arrays pointing into the HDF5 file."""
    nodes, topology = (1, "Polyvertex") if name == "particles" else (2, "Polyline")
    center = "Node" if name == "particles" else "Cell"
    step = h5[name][key]
    count = len(step["points"])
    items = [f'      <Topology TopologyType="{topology}" NumberOfElements="{count // nodes}" NodesPerElement="{nodes}">',
             _data_item(h5[_cells_key(name, count)], h5_name), "      </Topology>",
             '      <Geometry GeometryType="XYZ">', _data_item(step["points"], h5_name), "      </Geometry>"]
    for array in step:
        if array != "points":
            data = step[array]
            kind = "Vector" if data.ndim == 2 and data.shape[1] == 3 else "Scalar"
            items += [f'      <Attribute Name="{array}" AttributeType="{kind}" Center="{center}">',
                      _data_item(data, h5_name), "      </Attribute>"]
    return (f'    <Grid Name="{name}_{key}" GridType="Uniform">\n'
            f'      <Time Value="{step.attrs["time_s"]:.17g}"/>\n' + "\n".join(items) + "\n    </Grid>")


def _xdmf(name: str, grids: list[str]) -> str:
    """An XDMF 2 file of one series: a temporal collection of its frames' grids."""
    return ('<?xml version="1.0"?>\n<Xdmf Version="2.0">\n  <Domain>\n'
            f'  <Grid Name="{name}" GridType="Collection" CollectionType="Temporal">\n'
            + "\n".join(grids) + "\n  </Grid>\n  </Domain>\n</Xdmf>\n")


def _data_item(data, h5_name: str) -> str:
    """An XDMF DataItem pointing at the HDF5 dataset `data`."""
    shape = " ".join(str(v) for v in data.shape)
    return (f'        <DataItem Dimensions="{shape}" NumberType="{_XDMF_TYPES[data.dtype.kind]}" '
            f'Precision="{data.dtype.itemsize}" Format="HDF">{h5_name}:{data.name}</DataItem>')


class SideMovie:
    """Side views (along +y) of the frames of a stage, at most 2 x `frames` spread over the run,
    in `folder` (PNG files, the spacing in `movie.json`), joined by `finish` into a GIF.
    `z_top` (m): the height the pictures span (the plate's start); colours: (N, 3) per particle;
    `max_pixels`: the pictures' longer side."""

    def __init__(self, folder: str | Path, frames: int, width: float, z_top: float, colours: np.ndarray,
                 max_pixels: int = 480):
        self.folder, self.frames = Path(folder), int(frames)
        self.width, self.z_top, self.colours, self.max_pixels = float(width), float(z_top), colours, max_pixels
        self.every: int | None = None  # steps between the frames offered (set by StageFrames)
        self.state: dict | None = None
        self.kept: list[tuple[int, int]] = []  # (run, step) of the pictures on disk, in order

    def _load(self, run: int, step: int) -> dict:
        """The spacing and the pictures a killed run left before (run, step); its future removed."""
        path = self.folder / "movie.json"
        state = json.loads(path.read_text()) if path.is_file() else {"stride": 1}
        for png in self.folder.glob("frame_*.png"):
            run_k, step_k = (int(v) for v in png.stem.split("_")[1:])
            if (run_k, step_k) >= (run, step):
                png.unlink()
            else:
                self.kept.append((run_k, step_k))
        self.kept.sort()
        return state

    def _path(self, key: tuple[int, int]) -> Path:
        return self.folder / f"frame_{key[0]:03d}_{key[1]:09d}.png"

    def __call__(self, frame: Frame) -> None:
        if self.state is None:
            self.state = self._load(frame.run, frame.step)
        spacing = self.every * self.state["stride"]
        if frame.step % self.every == 0 and frame.step % spacing:  # between the kept ones
            return
        self._picture(frame)
        self.kept.append((frame.run, frame.step))
        multiples = [k for k in self.kept if k[1] % self.every == 0]
        if len(multiples) > 2 * self.frames:  # thin out: every other one, twice the spacing
            self.state["stride"] *= 2
            dropped = {k for k in multiples if k[1] % (self.every * self.state["stride"])}
            for key in dropped:
                self._path(key).unlink()
            self.kept = [k for k in self.kept if k not in dropped]
            write_text(self.folder / "movie.json", json.dumps(self.state))

    def _picture(self, frame: Frame) -> None:
        from PIL import Image, ImageDraw

        image, (_, _, z0, z1) = side_view(frame.pos_m, frame.radius_m, self.width, self.z_top, self.colours,
                                          self.max_pixels)
        if math.isfinite(frame.plate_z_m):  # the plate: a grey band from its face up
            face = image.shape[0] - int(round((frame.plate_z_m - z0) / (z1 - z0) * image.shape[0]))
            image[max(face - max(image.shape[0] // 25, 2), 0):max(face, 0)] = PLATE_GREY
        picture = Image.fromarray(image)
        ImageDraw.Draw(picture).text((3, 2), f"{frame.time_s * 1e9:.3f} ns  {frame.phase}", fill=(0, 0, 0))
        with atomic_path(self._path((frame.run, frame.step))) as tmp:
            picture.save(tmp, format="png")

    def finish(self, path: str | Path, seconds: float = 6.0) -> Path | None:
        """Join the pictures into the GIF `path` (about `seconds` long) and remove them; None when
        there were fewer than two."""
        from PIL import Image

        pictures = [self._path(k) for k in self.kept]
        if len(pictures) < 2:
            return None
        images = [Image.open(p).convert("P", palette=Image.Palette.ADAPTIVE) for p in pictures]
        with atomic_path(path) as tmp:
            images[0].save(tmp, format="gif", save_all=True, append_images=images[1:], loop=0,
                           duration=max(int(1000 * seconds / len(images)), 40))
        for p in pictures:
            p.unlink()
        (self.folder / "movie.json").unlink(missing_ok=True)
        if not any(self.folder.iterdir()):
            self.folder.rmdir()
        return Path(path)


class StageFrames:
    """The frame sink of a DEM stage: VTK frames every `every_s` seconds or `every_steps` steps
    into `vtk_folder` (per run `run_<k>/` when the stage has several runs; the walls as their
    `meshes` where given; as .vtp files or, `series_format` "xdmf", XDMF + HDF5), and a `movie`;
    without a VTK interval the frames come every `fallback_steps` (for the movie only)."""

    def __init__(self, vtk_folder: Path | None, every_s: float | None, every_steps: int | None, runs: int = 1,
                 movie: SideMovie | None = None, fallback_steps: int = 1000, meshes: dict | None = None,
                 series_format: str = "vtp"):
        self.vtk_folder, self.every_s, self.every_steps, self.meshes = vtk_folder, every_s, every_steps, meshes
        self.writer = {"vtp": VtkFrames, "xdmf": XdmfFrames}[series_format]
        self.runs, self.movie, self.fallback = runs, movie, fallback_steps
        self.vtk: dict[int, VtkFrames | XdmfFrames] = {}
        self.interval: int | None = None

    @property
    def writes_vtk(self) -> bool:
        return self.vtk_folder is not None and (self.every_s is not None or self.every_steps is not None)

    def every(self, dt_s: float) -> int:
        if self.every_steps is not None:
            self.interval = self.every_steps
        elif self.every_s is not None:
            self.interval = max(int(round(self.every_s / dt_s)), 1)
        else:
            self.interval = self.fallback
        if self.movie is not None:
            self.movie.every = self.interval
        return self.interval

    def __call__(self, frame: Frame) -> None:
        if self.writes_vtk:
            folder = self.vtk_folder if self.runs == 1 else self.vtk_folder / f"run_{frame.run}"
            if frame.run not in self.vtk:
                self.vtk[frame.run] = self.writer(folder, self.meshes)
            self.vtk[frame.run](frame)
        if self.movie is not None:
            self.movie(frame)

    def describe(self, root: Path) -> dict:
        """For results.json: the VTK frames per folder (relative to `root`) and their interval."""
        if not self.writes_vtk:
            return {}
        return {"every_steps": self.interval,
                "frames": {v.folder.relative_to(root).as_posix(): v.count for v in self.vtk.values()}}

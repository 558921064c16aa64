"""The side-view movie of a DEM stage: pictures spread evenly over a run of unknown length, the
same set after a stop and a resume, joined into a GIF. The VTK frames of real runs are tested in
test_compaction.py and test_checkpoint.py."""
import types

import numpy as np
import pytest

from taichi_dem.analysis.frames import SideMovie

EVERY = 10  # steps between the frames offered


def fake_frame(step, run=0, n=30):
    """What SideMovie reads of a Frame: the positions and radii (m) of a few particles falling
    by 0.01 nm a step, the plate above them, step, run, phase, time."""
    rng = np.random.default_rng(0)
    pos = (rng.random((n, 3)) * [100.0, 100.0, 50.0] + [0, 0, 60.0 - 0.01 * step]) * 1e-9
    return types.SimpleNamespace(pos_m=pos, radius_m=np.full(n, 4e-9), step=step, run=run, phase="load",
                                 time_s=step * 1e-13, plate_z_m=(120.0 - 0.02 * step) * 1e-9)


def offer(movie, steps, run=0):
    for step in steps:
        movie(fake_frame(step, run))


def new_movie(folder, frames=3):
    movie = SideMovie(folder, frames, 100e-9, 130e-9, np.tile([0.3, 0.5, 0.7], (30, 1)), max_pixels=64)
    movie.every = EVERY
    return movie


def kept(folder):
    return [tuple(int(v) for v in p.stem.split("_")[1:]) for p in sorted(folder.glob("frame_*.png"))]


def test_pictures_stay_few_and_evenly_spread(backend, tmp_path):
    movie = new_movie(tmp_path / "m")
    steps = list(range(0, 2001, EVERY)) + [2005]  # 201 frames and the end, off the interval
    offer(movie, steps)
    pictures = kept(tmp_path / "m")
    regular = [s for _, s in pictures if s % EVERY == 0]
    assert 3 < len(regular) <= 6 and regular[0] == 0  # at most 2 x frames, never fewer than frames
    assert len(set(np.diff(regular))) == 1  # evenly spaced
    assert pictures[-1] == (0, 2005)  # the end is always kept
    gif = movie.finish(tmp_path / "movie.gif")
    from PIL import Image

    assert Image.open(gif).n_frames == len(pictures) and not (tmp_path / "m").exists()


def test_a_resumed_stage_ends_with_the_pictures_of_an_uninterrupted_one(backend, tmp_path):
    whole = new_movie(tmp_path / "whole")
    offer(whole, range(0, 1501, EVERY), run=0)
    offer(whole, range(0, 801, EVERY), run=1)  # a series: the second pressure starts at step 0 again
    stopped = new_movie(tmp_path / "stopped")
    offer(stopped, range(0, 1501, EVERY), run=0)
    offer(stopped, range(0, 611, EVERY), run=1)  # killed at step 610 of the second run ...
    resumed = new_movie(tmp_path / "stopped")  # ... resumed from its checkpoint at step 400
    offer(resumed, range(400 + EVERY, 801, EVERY), run=1)
    assert kept(tmp_path / "stopped") == kept(tmp_path / "whole")
    for a, b in zip(sorted((tmp_path / "whole").glob("*.png")), sorted((tmp_path / "stopped").glob("*.png"))):
        assert a.read_bytes() == b.read_bytes()


def test_the_plate_is_drawn_where_the_frame_has_it(backend, tmp_path):
    from PIL import Image

    from taichi_dem.analysis.frames import PLATE_GREY

    movie = new_movie(tmp_path / "m")
    offer(movie, [0])
    image = np.asarray(Image.open(next((tmp_path / "m").glob("*.png"))).convert("RGB"))
    grey = np.flatnonzero((np.abs(image.astype(int) - PLATE_GREY).max(axis=2) == 0).all(axis=1))
    face_row = grey.max() + 1  # the first row below the band: z = 120 nm of the picture's 0-130 nm
    assert face_row == pytest.approx(image.shape[0] * (1 - 120 / 130), abs=1)


def fake_vtk_frame(step):
    """What the VTK and XDMF writers read of a Frame: a 40-particle state with 6 bonds moved by
    0.1 nm a step, its forces, coordination and bond stresses."""
    import dataclasses

    from helpers import make_snapshot

    snap = make_snapshot(n=40, m=6)
    snap = dataclasses.replace(snap, pos=snap.pos + step * 1e-10)
    return types.SimpleNamespace(snapshot=snap, force_N=np.full((40, 3), float(step)), coordination=np.arange(40) % 4,
                                 bond_stresses={"tensile_ratio": np.linspace(0, 1, 6) * step}, time_s=step * 1e-12,
                                 step=step, plate_z_m=3e-8, run=0)


def read_xdmf(path, time):
    """The dataset of an XDMF file at `time`, read by VTK's XDMF reader, and its time steps."""
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader

    reader = vtkXdmfReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    reader.UpdateTimeStep(time)
    return reader.GetOutputDataObject(0), times


def test_xdmf_frames_read_back_as_the_vtp_frames(tmp_path):
    """The same frames through both writers: VTK's XDMF reader finds the times of the .pvd,
    every frame's points and point and cell arrays equal to the .vtp's; one HDF5 file."""
    from vtkmodules.util.numpy_support import vtk_to_numpy

    from taichi_dem.analysis.frames import VtkFrames, XdmfFrames
    from taichi_dem.analysis.vtk_io import read_polydata

    steps = (0, 10, 20)
    for writer, folder in ((VtkFrames, tmp_path / "vtp"), (XdmfFrames, tmp_path / "xdmf")):
        sink = writer(folder)
        for step in steps:
            sink(fake_vtk_frame(step))
        assert sink.count == len(steps)
    assert sorted(p.name for p in (tmp_path / "xdmf").iterdir() if not p.name.startswith("walls_")) == [
        "bonds.xdmf", "frames.h5", "particles.xdmf", "walls.pvd"]
    for series, data in (("particles", "GetPointData"), ("bonds", "GetCellData")):
        for step in steps:
            grid, times = read_xdmf(tmp_path / "xdmf" / f"{series}.xdmf", step * 1e-12)
            assert times == tuple(s * 1e-12 for s in steps)
            vtp = read_polydata(tmp_path / "vtp" / f"{series}_{step:09d}.vtp")
            assert np.array_equal(vtk_to_numpy(grid.GetPoints().GetData()), vtp["points"])
            arrays = getattr(grid, data)()
            names = [arrays.GetArrayName(k) for k in range(arrays.GetNumberOfArrays())]
            assert names and all(np.array_equal(vtk_to_numpy(arrays.GetArray(k)), vtp[k]) for k in names), series
            assert grid.GetNumberOfCells() == (40 if series == "particles" else 6)


def test_a_resumed_xdmf_series_drops_the_future_of_the_killed_run(tmp_path):
    from taichi_dem.analysis.frames import XdmfFrames

    import h5py

    whole, killed = XdmfFrames(tmp_path / "whole"), XdmfFrames(tmp_path / "killed")
    for step in (0, 10, 20, 30):
        whole(fake_vtk_frame(step))
    for step in (0, 10, 20, 30, 40):  # killed after 40, its checkpoint at 15
        killed(fake_vtk_frame(step))
    resumed = XdmfFrames(tmp_path / "killed")
    for step in (20, 30):
        resumed(fake_vtk_frame(step))
    with h5py.File(tmp_path / "whole" / "frames.h5") as a, h5py.File(tmp_path / "killed" / "frames.h5") as b:
        assert sorted(a["particles"]) == sorted(b["particles"]) == [f"{s:09d}" for s in (0, 10, 20, 30)]
    assert (tmp_path / "whole" / "particles.xdmf").read_text() == (tmp_path / "killed" / "particles.xdmf").read_text()
    assert (tmp_path / "whole" / "walls.pvd").read_text() == (tmp_path / "killed" / "walls.pvd").read_text()

"""The side-view movie of a DEM stage: pictures spread evenly over a run of unknown length, the
same set after a stop and a resume, joined into a GIF. The VTK frames of real runs are tested in
test_compaction.py and test_checkpoint.py."""
import types

import numpy as np
import pytest

from taichi_dem.analysis.frames import SideMovie

EVERY = 10  # steps between the frames offered


def fake_frame(step, run=0, n=30):
    """What SideMovie reads of a Frame: the positions (nm) and radii of a few particles falling
    by 0.01 nm a step, the plate above them, step, run, phase, time."""
    rng = np.random.default_rng(0)
    pos = rng.random((n, 3)) * [100.0, 100.0, 50.0] + [0, 0, 60.0 - 0.01 * step]
    state = types.SimpleNamespace(n=n, positions=lambda: pos,
                                  radius=types.SimpleNamespace(to_numpy=lambda: np.full(n, 4.0)))
    return types.SimpleNamespace(sim=types.SimpleNamespace(state=state), step=step, run=run, phase="load",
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

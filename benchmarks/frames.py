"""The cost of frames (docs/viewing.md): the 20,000-particle bonded film of benchmarks/dem.py
stepped with sinter bridges for --steps steps, without frames and with --frames frames spread
over them: VTK frames (particles, bonds, walls and their .pvd series), the side-view movie's
pictures, and both (what `[export] frames_every` with the compaction movie does). Prints the
milliseconds per frame and the fraction of the run they cost; target: 100 frames under 5 % of
the run. The benchmark's run is short (a frame every 50 steps); a compaction runs far longer
(compaction_small's protocol: 49,966 steps, set by the plate's travel and the time step, not by
the particle count), so the table also gives the fraction of a --compaction-steps run.
Then the series formats (`[export] series_format`): the write time and size of a frame as .vtp
files and as XDMF + HDF5 for the film and for it tiled --tiles x --tiles times (6: 720,000
particles, the size of the thesis film). Writes benchmarks/results/frames.json.

usage: python benchmarks/frames.py [--arch cpu] [--precision f64] [--steps 5000] [--frames 100]
                                   [--compaction-steps 50000] [--tiles 6] [--peers DIR]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_worker, write_results  # noqa: E402
from dem import ROOT, film_snapshot, make_film  # noqa: E402

KINDS = ("none", "vtk", "movie", "vtk+movie")


def worker(arch: str, precision: str, film_path: str, steps: int, frames: int, compaction: int) -> list[dict]:
    from taichi_dem.analysis.frames import SideMovie, StageFrames
    from taichi_dem.analysis.projection import particle_colours
    from taichi_dem.backend import init_backend
    from taichi_dem.config import ContactSection, DemSection, SinterBridgeSection
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.model import ContactModel
    from taichi_dem.physics.sinter_bridge import BridgeModel
    from taichi_dem.scenes.frames import Frame, advance
    from taichi_dem.state import BondTable
    from taichi_dem.time_step import bond_geometry, time_step_for

    backend = init_backend(arch, precision)
    snap = film_snapshot(film_path)
    radii = snap.radius * 1e9
    material = BridgeModel.from_config(SinterBridgeSection())
    model = ContactModel.from_config(ContactSection(), radii)
    step = time_step_for(model, radii, DemSection(), material, bond_geometry(snap))
    top = float((snap.pos[:, 2] + snap.radius).max())
    every = max(steps // frames, 1)
    rows = []
    for kind in KINDS:
        sim = Simulation(dem_state(snap, model), model, step.dt, mode="bridges", bonds=BondTable.from_snapshot(snap),
                         bridges=material)
        with tempfile.TemporaryDirectory() as folder:
            movie = SideMovie(Path(folder) / "movie", frames, float(snap.box[0]), 1.05 * top,
                              particle_colours(snap.component, snap.aggregate)) if "movie" in kind else None
            sink = StageFrames(Path(folder) / "vtk" if "vtk" in kind else None, None, every, 1, movie, every)
            sink.every(step.dt * 1e-12)
            written = [0]

            def frame() -> None:
                if kind != "none":
                    sink(Frame(sim, "benchmark", "load"))
                    written[0] += 1
            sim.run(10)  # compiles what a step uses
            frame()  # and what a frame uses
            t0 = time.perf_counter()
            advance(sim, steps, (every,), frame)
            wall = time.perf_counter() - t0
            size = sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file())
        rows.append({"arch": backend.arch, "precision": precision, "threads": backend.threads, "frames_kind": kind,
                     "particles": snap.n, "bridges": sim.bonds.n, "steps": steps, "every_steps": every,
                     "frames": written[0] - (kind != "none"), "wall_s": wall, "bytes_on_disk": size,
                     "machine": machine()})
    base = rows[0]["wall_s"]
    for row in rows:
        row["ms_per_frame"] = 1e3 * (row["wall_s"] - base) / row["frames"] if row["frames"] else 0.0
        row["fraction_of_run"] = (row["wall_s"] - base) / base
        row["compaction_steps"] = compaction
        row["fraction_of_compaction"] = (row["wall_s"] - base) / (base / steps * compaction)
    return rows


def tiled_xy(snap, copies_x: int, copies_y: int):
    """`snap` repeated copies_x x copies_y times side by side in x and y (its bonds with it): a
    larger periodic film for the writers and the projection (no DEM runs on it)."""
    import dataclasses

    shifts = [(a * snap.box[0], b * snap.box[1]) for a in range(copies_x) for b in range(copies_y)]
    pos = np.concatenate([snap.pos + [dx, dy, 0.0] for dx, dy in shifts])
    bonds = np.concatenate([snap.bonds + k * snap.n for k in range(len(shifts))])
    box = np.array([copies_x * snap.box[0], copies_y * snap.box[1], snap.box[2]])
    return dataclasses.replace(snap, pos=pos, radius=np.tile(snap.radius, len(shifts)), box=box, vel=None, omega=None,
                               component=None, aggregate=None, cluster=None, bonds=bonds,
                               bond_intact=np.ones(len(bonds), bool), bond_r=np.tile(snap.bond_r, len(shifts)),
                               bond_length0=None)


def formats(film_path: str, copies: int, frames: int) -> list[dict]:
    """Write cost and size per frame of the .vtp and XDMF + HDF5 series (`[export]
    series_format`) for the 20k film tiled copies x copies times (no DEM: the frames' values
    are the state's and random stresses)."""
    import types

    from taichi_dem.analysis.frames import VtkFrames, XdmfFrames

    rng = np.random.default_rng(0)
    rows = []
    for k in sorted({1, copies}):
        snap = tiled_xy(film_snapshot(film_path), k, k)
        frame = types.SimpleNamespace(snapshot=snap, force_N=rng.normal(size=(snap.n, 3)) * 1e-9,
                                      coordination=rng.integers(0, 8, snap.n).astype(np.int32),
                                      bond_stresses={key: rng.random(snap.n_bonds) for key in (
                                          "axial_stress_Pa", "bending_stress_Pa", "shear_stress_Pa", "tensile_ratio",
                                          "shear_ratio", "broken_time_s")}, plate_z_m=float(snap.box[2]), run=0)
        for name, writer in (("vtp", VtkFrames), ("xdmf", XdmfFrames)):
            with tempfile.TemporaryDirectory() as folder:
                sink, times = writer(Path(folder)), []
                for step in range(frames):
                    frame.step, frame.time_s = step, step * 1e-12
                    t0 = time.perf_counter()
                    sink(frame)
                    times.append(time.perf_counter() - t0)
                size = sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file())
            rows.append({"series_format": name, "particles": snap.n, "bridges": snap.n_bonds, "frames": frames,
                         "ms_per_frame": 1e3 * float(np.median(times)), "mb_per_frame": size / frames / 1e6,
                         "machine": machine()})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--compaction-steps", type=int, default=50_000)
    parser.add_argument("--tiles", type=int, default=6, help="the series-format rows: the film tiled N x N times")
    parser.add_argument("--peers", type=Path, default=ROOT.parent / "shared" / "peers")
    parser.add_argument("--worker", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        arch, precision, film, steps, frames, compaction = args.worker
        print(json.dumps(worker(arch, precision, film, int(steps), int(frames), int(compaction))))
        return
    film = make_film(args.peers)
    rows = run_worker(__file__, [args.arch, args.precision, str(film), str(args.steps), str(args.frames),
                                 str(args.compaction_steps)], f"{args.arch} {args.precision}")
    print(f"# {rows[0]['particles']} particles, {rows[0]['bridges']} bridges, {args.steps} steps, "
          f"{rows[0]['machine']}, {rows[0]['arch']} {rows[0]['precision']}")
    print(f"{'frames':<10} {'count':>6} {'wall s':>8} {'ms/frame':>9} {'of run':>8} "
          f"{'of ' + str(args.compaction_steps // 1000) + 'k steps':>14} {'MB':>7}")
    for r in rows:
        print(f"{r['frames_kind']:<10} {r['frames']:>6} {r['wall_s']:>8.2f} {r['ms_per_frame']:>9.1f} "
              f"{100 * r['fraction_of_run']:>7.1f}% {100 * r['fraction_of_compaction']:>13.1f}% "
              f"{r['bytes_on_disk'] / 1e6:>7.1f}")
    series = formats(str(film), args.tiles, 5)
    print(f"\n# series formats: one frame written (median of 5), film tiled {args.tiles} x {args.tiles}")
    print(f"{'format':<8} {'particles':>10} {'bridges':>10} {'ms/frame':>9} {'MB/frame':>9}")
    for r in series:
        print(f"{r['series_format']:<8} {r['particles']:>10} {r['bridges']:>10} {r['ms_per_frame']:>9.1f} "
              f"{r['mb_per_frame']:>9.1f}")
    write_results("frames", rows + series)


if __name__ == "__main__":
    main()

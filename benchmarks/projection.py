"""Projection speed (docs/mixing.md, "2D"): the top view of the 20,000-particle film of
benchmarks/dem.py tiled to about 600,000 particles (the thesis film's size) at 0.5 nm pixels,
periodic in x and y: the z-buffered projection (four passes over the particles' discs), the
visible fractions and the 2D contacts and clusters of the accessible particles, in particles per
second; then the whole small mixing study (configs/studies/mixing_small.toml: 15 points through
the sweep, 2 workers) and its calibration, wall time. Prints a table and writes
benchmarks/results/projection.json.

usage: python benchmarks/projection.py [--arch cpu] [--tiles 6 5] [--pixel 0.5e-9] [--no-study]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_worker, write_results  # noqa: E402
from dem import ROOT, film_snapshot, make_film  # noqa: E402
from frames import tiled_xy  # noqa: E402


def worker(arch: str, film_path: str, tiles_x: int, tiles_y: int, pixel: float) -> list[dict]:
    import numpy as np

    from taichi_dem.analysis.projection import accessible, measure_2d, project
    from taichi_dem.backend import init_backend

    backend = init_backend(arch, "f64")
    snap = tiled_xy(film_snapshot(film_path), tiles_x, tiles_y)
    period = (float(snap.box[0]), float(snap.box[1]))
    comp = np.random.default_rng(0).integers(0, 2, snap.n)
    project(snap.pos[:1000], snap.radius[:1000], (0, 0, -1), pixel=pixel)  # compiles the kernel
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        proj = project(snap.pos, snap.radius, (0.0, 0.0, -1.0), pixel=pixel, bounds=(0, period[0], 0, period[1]),
                       period=period)
        t1 = time.perf_counter()
        keep = accessible(proj, 0.5)
        measured = measure_2d(proj.centres[keep], snap.radius[keep], comp[keep], period)
        times.append((t1 - t0, time.perf_counter() - t1))
    project_s, measure_s = (min(t[k] for t in times) for k in range(2))
    return [{"arch": backend.arch, "particles": snap.n, "pixels": int(proj.label.size), "pixel_m": proj.pixel,
             "project_s": project_s, "measure_s": measure_s,
             "particles_per_s": snap.n / (project_s + measure_s), "accessible": int(keep.sum()),
             "contacts_2d": measured["contacts"], "machine": machine()}]


def study() -> dict:
    """configs/studies/mixing_small.toml through `taichi-dem sweep` (2 workers), then calibrated."""
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "study"
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "taichi_dem", "sweep", str(ROOT / "configs" / "studies" /
                                                                           "mixing_small.toml"),
                        "--out", str(out), "--workers", "2"], check=True, capture_output=True)
        sweep_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "taichi_dem", "mixing", "calibrate", str(out), "--seeds", "1", "2"],
                       check=True, capture_output=True)
        calibration = json.loads((out / "mixing_calibration.json").read_text())
        points = len(json.loads((out / "sweep.json").read_text())["points"])
    return {"study": "mixing_small", "points": points, "sweep_s": sweep_s, "calibrate_s": time.perf_counter() - t0,
            "projections": calibration["projections"], "fit": calibration["c_het_3d"]["coefficients"],
            "residual_rms": calibration["c_het_3d"]["residual_rms"], "machine": machine()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--tiles", type=int, nargs=2, default=[6, 5])
    parser.add_argument("--pixel", type=float, default=0.5e-9)
    parser.add_argument("--no-study", action="store_true")
    parser.add_argument("--peers", type=Path, default=ROOT.parent / "shared" / "peers")
    parser.add_argument("--worker", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        arch, film, tx, ty, pixel = args.worker
        print(json.dumps(worker(arch, film, int(tx), int(ty), float(pixel))))
        return
    film = make_film(args.peers)
    rows = run_worker(__file__, [args.arch, str(film), *map(str, args.tiles), str(args.pixel)], args.arch)
    for r in rows:
        print(f"# top view of {r['particles']} particles, {r['pixels'] / 1e6:.1f} Mpixel at {r['pixel_m'] * 1e9:g} nm, "
              f"{r['machine']}, {r['arch']}")
        print(f"project {r['project_s']:.2f} s, visibility + 2D contacts {r['measure_s']:.2f} s: "
              f"{r['particles_per_s']:.3g} particles/s ({r['accessible']} accessible, {r['contacts_2d']} 2D contacts)")
    if not args.no_study:
        row = study()
        print(f"# mixing_small study: {row['points']} points in {row['sweep_s']:.0f} s (2 workers), calibration "
              f"{row['calibrate_s']:.1f} s, {row['projections']} projections on 2 seeds, residual {row['residual_rms']:.3f}")
        rows.append(row)
    write_results("projection", rows)


if __name__ == "__main__":
    main()

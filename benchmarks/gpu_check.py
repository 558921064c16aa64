"""GPU readiness check (issue 23, part 4): the DEM step on bonded films of the thesis sizes at
several sizes (default 20k, 200k and 1M particles, grown and deposited by the project itself, box
widened with the size), on every arch asked for (CPU and GPU) and precision (f64, f32):
particle-steps per second, set-up time, peak host memory, and each arch's difference to the
first arch's final positions after the same steps from the same film (max |dx| / mean radius);
optionally the small compaction (configs/compaction_small.toml) end to end on each arch with its
porosity. Prints a table and writes benchmarks/results/gpu.json (or --name).

Run it whenever a GPU machine is at hand:

    python benchmarks/gpu_check.py --archs cpu gpu

usage: python benchmarks/gpu_check.py [--archs cpu gpu] [--precisions f64 f32]
                                      [--sizes 20000 200000 1000000] [--steps 200] [--compaction]
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_worker, thesis_film, write_results  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
def worker(arch: str, precision: str, sizes: list[int], steps: int, out_dir: str) -> list[dict]:
    from taichi_dem.backend import init_backend
    from taichi_dem.config import ContactSection, DemSection, SinterBridgeSection
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.model import ContactModel
    from taichi_dem.physics.sinter_bridge import BridgeModel
    from taichi_dem.state import BondTable
    from taichi_dem.time_step import bond_geometry, time_step_for

    backend = init_backend(arch, precision)
    material = BridgeModel.from_config(SinterBridgeSection())
    rows = []
    for size in sizes:
        snap = thesis_film(size)
        radii = snap.radius * 1e9
        model = ContactModel.from_config(ContactSection(), radii)
        step = time_step_for(model, radii, DemSection(), material, bond_geometry(snap))
        t0 = time.perf_counter()
        sim = Simulation(dem_state(snap, model), model, step.dt, mode="bridges", bonds=BondTable.from_snapshot(snap),
                         bridges=material)
        sim.run(10)
        setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        sim.run(steps)
        wall = time.perf_counter() - t0
        path = Path(out_dir) / f"{backend.arch}_{precision}_{size}.npy"
        np.save(path, sim.state.pos.to_numpy()[: snap.n].astype(np.float64))
        rows.append({"arch": backend.arch, "precision": precision, "threads": backend.threads, "requested": size,
                     "particles": snap.n, "bridges": sim.bonds.n, "steps": steps + 10, "dt_s": step.dt * 1e-12,
                     "setup_s": setup,
                     "wall_s": wall, "particle_steps_per_s": snap.n * steps / wall,
                     "peak_host_memory_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                     "mean_radius_nm": float(radii.mean()), "positions": str(path), "machine": machine()})
    return rows


def compaction(arch: str, out_dir: str) -> dict:
    """configs/compaction_small.toml end to end on `arch`: its wall time and porosity."""
    folder = Path(out_dir) / f"compaction_{arch}"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "taichi_dem", "run", str(ROOT / "configs" / "compaction_small.toml"),
                           "--arch", arch, "--out", str(folder)], capture_output=True, text=True)
    row = {"arch": arch, "scene": "compaction_small", "wall_s": time.perf_counter() - t0, "rc": proc.returncode}
    if proc.returncode == 0:
        results = json.loads((folder / "results.json").read_text())
        stages = results.get("stages", results)
        row["porosity"] = stages.get("analysis", {}).get("porosity", {}).get("porosity")
    else:
        row["error"] = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return row


def differences(rows: list[dict]) -> None:
    """Each row's max |dx| to the first arch's positions of the same precision and size, in mean radii."""
    for r in rows:
        first = next(x for x in rows if x["precision"] == r["precision"] and x["requested"] == r["requested"])
        a, b = np.load(first["positions"]), np.load(r["positions"])
        r["vs_arch"] = first["arch"]
        r["max_dx_radii"] = float(np.abs(a - b).max() / r["mean_radius_nm"]) if a.shape == b.shape else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archs", nargs="+", default=["cpu", "gpu"])
    parser.add_argument("--precisions", nargs="+", default=["f64", "f32"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[20_000, 200_000, 1_000_000])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--compaction", action="store_true", help="also run compaction_small on each arch")
    parser.add_argument("--name", default="gpu", help="results file benchmarks/results/NAME.json")
    parser.add_argument("--worker", nargs=5, metavar=("ARCH", "PRECISION", "SIZES", "STEPS", "DIR"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        arch, precision, sizes, steps, out_dir = args.worker
        print(json.dumps(worker(arch, precision, [int(s) for s in sizes.split(",")], int(steps), out_dir)))
        return
    with tempfile.TemporaryDirectory() as out_dir:
        rows = []
        for arch in args.archs:
            for precision in args.precisions:
                rows += run_worker(__file__, [arch, precision, ",".join(map(str, args.sizes)), str(args.steps),
                                              out_dir], f"{arch} {precision}")
        differences(rows)
        scenes = [compaction(arch, out_dir) for arch in args.archs] if args.compaction else []
    print(f"# DEM on bonded films of the thesis sizes, {args.steps} steps after 10 of set-up; {machine()}")
    print(f"{'arch':>7} {'precision':>9} {'particles':>9} {'particle-steps/s':>16} {'setup s':>8} {'host MiB':>9} "
          f"{'max |dx| / R vs':>18}")
    for r in rows:
        print(f"{r['arch']:>7} {r['precision']:>9} {r['particles']:>9} {r['particle_steps_per_s']:>16.3e} "
              f"{r['setup_s']:>8.1f} {r['peak_host_memory_MiB']:>9.0f} {r['max_dx_radii']:>11.2e} {r['vs_arch']:>6}")
    for s in scenes:
        print(f"# {s['scene']} on {s['arch']}: {s['wall_s']:.0f} s, porosity {s.get('porosity')}"
              + (f", failed: {s['error']}" if s["rc"] else ""))
    write_results(args.name, [{k: v for k, v in r.items() if k != "positions"} for r in rows] + scenes)


if __name__ == "__main__":
    main()

"""Analysis speed and memory: the pore size distribution (local thickness) of a 256^3 image against
PoreSpy's local_thickness on the same image; grid porosity and pore sizes (streamed along z above
analysis.max_pore_grid_points) of the thesis film (about 600,000 particles, 2000 nm box) at h = 1 nm,
its porosity alone at 0.5 nm (its pore sizes would take some 13 hours on 2 cores); the
resistance of the film's particle network by pyamg against scipy's direct solver.
Targets on 2 CPU cores: PSD of 256^3 <= 1 s (>= 5x PoreSpy), porosity + PSD of the thesis film at
h = 1 nm within 8 GB, resistance of the 600k-particle network <= 10 s. Each measurement runs in its
own process (peak memory = its maximum resident set). Prints a table and writes
benchmarks/results/analysis.json.

usage: python benchmarks/analysis.py [--count 14500] [--spacings 1.0] [--porosity-spacings 0.5] [--skip-porespy]
       [--tasks ...]
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

# this script's folder must not be on the path: the script's name would shadow the `analysis`
# package; `common` is loaded from its file instead
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]
_spec = importlib.util.spec_from_file_location("bench_common", _HERE / "common.py")
_common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_common)
RESULTS_DIR, machine, run_worker, write_results = (_common.RESULTS_DIR, _common.machine, _common.run_worker,
                                                   _common.write_results)

ROOT = Path(__file__).resolve().parent.parent


def _peak_gb() -> float:
    """This process's peak resident memory (VmHWM: reset by exec, unlike ru_maxrss, which a
    worker would inherit from the script that built the film)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1e6  # kB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # kB on Linux


def _film(count: int) -> Path:
    """The thesis film state (grown and deposited once, cached next to the results)."""
    path = RESULTS_DIR / f"film_tio2_{count}.npz"
    if not path.exists():
        from taichi_dem.backend import init_backend
        from taichi_dem.config import load_config
        from taichi_dem.pipeline import RunContext
        from taichi_dem.snapshot import save_snapshot
        from taichi_dem.stages import aggregates_stage, film_stage
        from rich.progress import Progress

        init_backend("cpu", "f64")
        cfg = load_config(ROOT / "configs" / "film_tio2.toml", [f"aggregates.count={count}"])
        folder = RESULTS_DIR / "film_tio2_run.tmp"
        with Progress(disable=True) as progress:
            ctx = RunContext(cfg, folder, progress)
            snap, _ = aggregates_stage(ctx, None)
            snap, _ = film_stage(ctx, snap)
        save_snapshot(snap, path)
    return path


def worker(task: str, arg: str) -> list[dict]:
    from taichi_dem.backend import init_backend

    backend = init_backend("cpu", "f64")
    row = {"task": task, "arch": backend.arch, "precision": "f64", "threads": backend.threads, "machine": machine()}
    if task == "psd256":
        row.update(_our_pore_sizes(_image256()))
    elif task in ("porespy256", "scipy_edt256"):
        image = _image256()
        t0 = time.perf_counter()
        if task == "scipy_edt256":
            from scipy import ndimage

            ndimage.distance_transform_edt(image)
        else:
            import porespy as ps

            radius = ps.filters.local_thickness(image)
            row["mean_diameter"] = float(2 * radius[image].mean())
        row.update({"points": int(image.size), "wall_s": time.perf_counter() - t0})
    elif task.startswith(("film_h=", "porosity_h=")):
        from taichi_dem.analysis import analyze, settings
        from taichi_dem.snapshot import load_snapshot

        h = float(task.split("=")[1])
        snap = load_snapshot(arg)
        cfg = settings(grid_spacing=h * 1e-9, vtk=False, pore_sizes=task.startswith("film_h="), resistance=None)
        t0 = time.perf_counter()
        out = analyze(snap, RESULTS_DIR / "analysis_run.tmp", cfg)
        row.update({"particles": snap.n, "grid_spacing_nm": h, "points": int(np.prod(out["porosity"]["grid_points"])),
                    "porosity": out["porosity"]["porosity"], "pore_sizes": "skipped" not in out["pore_sizes"],
                    "wall_s": time.perf_counter() - t0})
        pores = out["pore_sizes"]
        row.update({k: pores[k] for k in ("diameter_mode_m", "diameter_median_m", "chunks", "skipped") if k in pores})
    elif task in ("resistance_amg", "resistance_direct"):
        from taichi_dem.analysis.network import Electrical, film_resistance
        from taichi_dem.snapshot import load_snapshot

        snap = load_snapshot(arg)
        t0 = time.perf_counter()
        out = film_resistance(snap, Electrical(), "through_plane", method=task.split("_")[1])  # amg or direct
        row.update({"particles": snap.n, "wall_s": time.perf_counter() - t0, "resistance_ohm": out["resistance_ohm"],
                    "relative_residual": out["relative_residual"], "current_balance": out["current_balance"],
                    "fraction_connected": out["fraction_connected"]})
    row["peak_memory_GB"] = _peak_gb()
    return [row]


def _our_pore_sizes(image: np.ndarray) -> dict:
    """Our local thickness of the image three times after compiling on a corner: the row's wall
    time is the first run's (it pays for fresh memory, as a user's one run does), with the best."""
    from taichi_dem.analysis.distance import squared_distance
    from taichi_dem.analysis.pores import cover, local_thickness

    local_thickness(image[:64, :64, :64], periodic_xy=False, solid_below=False)  # compiles
    runs = []
    for _ in range(3):
        t0 = time.perf_counter()
        d2 = squared_distance(image, periodic_xy=False, solid_below=False)
        t1 = time.perf_counter()
        thickness = cover(d2, periodic_xy=False, overwrite=True)
        runs.append((t1 - t0, time.perf_counter() - t1))
    radius = np.sqrt(thickness, dtype=np.float32)
    return {"points": int(image.size), "wall_s": sum(runs[0]), "distance_transform_s": runs[0][0],
            "covering_s": runs[0][1], "best_of_3_s": min(a + b for a, b in runs),
            "mean_diameter": float(2 * radius[image].mean())}


def _image256() -> np.ndarray:
    """A 256^3 pore image: a ballistic-like random packing of spheres (radius 4-8 points)."""
    rng = np.random.default_rng(0)
    from taichi_dem.analysis.voxels import Grid, solid_grid

    n = 2600
    pos = rng.uniform(0, 256, (n, 3))
    radius = rng.uniform(4, 8, n)
    return solid_grid(pos, radius, (256.0, 256.0), Grid.over((256.0, 256.0), (0.0, 256.0), 1.0)) == 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=14500, help="aggregates of the thesis film")
    parser.add_argument("--spacings", type=float, nargs="+", default=[1.0], help="film porosity and pore sizes (nm)")
    parser.add_argument("--porosity-spacings", type=float, nargs="+", default=[0.5], help="film porosity alone (nm)")
    parser.add_argument("--skip-porespy", action="store_true")
    parser.add_argument("--tasks", nargs="+", metavar="TASK",
                        help="only these rows (psd256 scipy_edt256 porespy256 film_h=H porosity_h=H resistance_amg "
                             "resistance_direct)")
    parser.add_argument("--worker", nargs=2, metavar=("TASK", "ARG"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(*args.worker)))
        return
    tasks = ["psd256", "scipy_edt256"] + ([] if args.skip_porespy else ["porespy256"]) + \
        [f"film_h={h}" for h in args.spacings] + [f"porosity_h={h}" for h in args.porosity_spacings] + \
        ["resistance_amg", "resistance_direct"]
    tasks = args.tasks or tasks
    film = str(_film(args.count)) if any(not t.endswith("256") for t in tasks) else ""
    rows = []
    for task in tasks:
        rows += run_worker(__file__, [task, film], task)
    print(f"# analysis; {machine()}")
    print(f"{'task':>18} {'points or particles':>20} {'wall s':>8} {'peak GB':>8}  notes")
    for r in rows:
        size = r.get("points") or r.get("particles")
        note = {k: (float(f"{r[k]:.4g}") if isinstance(r[k], float) else r[k]) for k in
                ("distance_transform_s", "covering_s", "best_of_3_s", "mean_diameter", "porosity", "pore_sizes", "diameter_mode_m",
                 "chunks", "resistance_ohm", "relative_residual") if k in r}
        print(f"{r['task']:>18} {size:>20} {r['wall_s']:>8.2f} {r['peak_memory_GB']:>8.2f}  {note}")
    psd = {r["task"]: r["wall_s"] for r in rows if r["task"] in ("psd256", "porespy256")}
    if len(psd) == 2:
        print(f"# PSD 256^3: {psd['porespy256'] / psd['psd256']:.1f}x PoreSpy")
    done = {r["task"] for r in rows}
    old = RESULTS_DIR / "analysis.json"
    kept = [r for r in json.loads(old.read_text()) if r["task"] not in done] if old.exists() else []
    write_results("analysis", kept + rows)  # rows not rerun (--tasks) stay as they were


if __name__ == "__main__":
    main()

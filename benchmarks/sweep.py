"""Cost of the sweep machinery (docs/sweeps.md): the same points run one after another by hand
(`taichi-dem run CONFIG --set ... --out DIR`, one process each, as a user would script them) and
as `taichi-dem sweep` on a LocalCluster of 1 and of 2 workers.

Per mode: the wall time of the whole, the points' own stage time (the manifests' wall_s summed)
and the rest, the overhead, per point and as a share of the whole; the throughput in points per
minute. The sweep's overhead is its Dask cluster and the worker processes' Taichi start; by hand
every point pays a process and a Taichi start, while a sweep worker keeps its runtime and
compiled kernels from one point to the next. "wall vs hand": the wall time against by hand's;
goal: a 1-worker sweep within 2 % of by hand (or faster) on 2 cores, for points of tens of
seconds. Prints a table, writes benchmarks/results/sweep.json.

usage: python benchmarks/sweep.py [--points 4] [--count 12]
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
from common import machine, write_results  # noqa: E402

BASE = """
[run]
name = "bench_sweep"
stages = ["aggregates", "film", "analysis"]
[backend]
threads = 1
[aggregates]
count = {count}
[film]
width = ["250 nm", "250 nm"]
porosity_samples = 20000
[analysis]
grid_spacing = "1 nm"
"""


def stage_seconds(folder: Path) -> float:
    """The stages' own wall time of a run folder (its manifest)."""
    return sum(s["wall_s"] for s in json.loads((folder / "manifest.json").read_text())["stages"])


def by_hand(work: Path, seeds: list[int]) -> tuple[float, list[Path]]:
    """The points as one `taichi-dem run` process each, one after another."""
    folders = [work / "hand" / f"seed={s}" for s in seeds]
    t0 = time.perf_counter()
    for seed, folder in zip(seeds, folders):
        subprocess.run([sys.executable, "-m", "taichi_dem", "run", str(work / "base.toml"), "--seed", str(seed),
                        "--out", str(folder)], check=True, capture_output=True)
    return time.perf_counter() - t0, folders


def swept(work: Path, seeds: list[int], workers: int) -> tuple[float, list[Path]]:
    """The points as one `taichi-dem sweep` with `workers` LocalCluster workers."""
    sweep = work / f"sweep{workers}.toml"
    sweep.write_text(f'base = "base.toml"\nseeds = {seeds}\n')  # an ensemble: seeds, no axis
    out = work / f"sweep{workers}"
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "taichi_dem", "sweep", str(sweep), "--out", str(out), "--workers",
                    str(workers)], check=True, capture_output=True)
    wall = time.perf_counter() - t0
    return wall, sorted((out / "points").iterdir())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=4, help="points (seeds) per mode")
    parser.add_argument("--count", type=int, default=12, help="aggregates per point (sets the point's length)")
    args = parser.parse_args()
    seeds = list(range(1, args.points + 1))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "base.toml").write_text(BASE.format(count=args.count))
        for mode, fn in (("by hand", lambda: by_hand(work, seeds)), ("sweep, 1 worker", lambda: swept(work, seeds, 1)),
                         ("sweep, 2 workers", lambda: swept(work, seeds, 2))):
            wall, folders = fn()
            own = sum(stage_seconds(f) for f in folders)
            workers = 2 if mode.endswith("2 workers") else 1
            rest = wall - own / workers  # the points' stage time is shared among the workers
            rows.append({"mode": mode, "points": len(folders), "workers": workers, "wall_s": round(wall, 2),
                         "stages_s": round(own, 2), "overhead_s_per_point": round(rest / len(folders), 2),
                         "overhead_fraction": round(rest / wall, 4),
                         "points_per_min": round(60 * len(folders) / wall, 3),
                         "wall_vs_by_hand": round(wall / rows[0]["wall_s"], 4) if rows else 1.0,
                         "machine": machine(), "backend": "cpu", "precision": "f64", "threads_per_point": 1})
    print(f"# {rows[0]['machine']}; points of {args.count} aggregates (aggregates, film, analysis), f64, "
          "1 thread per point")
    print(f"{'mode':18s} {'points':>6s} {'wall s':>8s} {'stages s':>9s} {'overhead s/pt':>14s} {'overhead':>9s} "
          f"{'points/min':>11s} {'wall vs hand':>13s}")
    for r in rows:
        print(f"{r['mode']:18s} {r['points']:6d} {r['wall_s']:8.1f} {r['stages_s']:9.1f} "
              f"{r['overhead_s_per_point']:14.2f} {100 * r['overhead_fraction']:8.1f}% {r['points_per_min']:11.2f} "
              f"{r['wall_vs_by_hand']:13.3f}")
    write_results("sweep", rows)


if __name__ == "__main__":
    main()

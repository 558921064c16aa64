"""Film deposition speed: the thesis film (about 600,000 primary particles, 14,500 aggregates of
the thesis sizes, 2000 nm x 2000 nm box), ballistic deposition alone (aggregates grown first),
aggregates per second, and the cost per aggregate as the film grows (per block of aggregates).
Target: <= 30 s on 2 CPU cores for the deposition. Prints a table and writes
benchmarks/results/film.json.

usage: python benchmarks/film.py [--archs cpu gpu] [--count 14500] [--blocks 5]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_worker, write_results  # noqa: E402


def worker(arch: str, count: int, blocks: int) -> list[dict]:
    import taichi as ti

    from taichi_dem.measure import unwrapped_positions
    from taichi_dem.backend import init_backend
    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import make_aggregates
    from taichi_dem.measure import film_height
    from taichi_dem.generation.deposition import Depositor

    backend = init_backend(arch, "f64")
    cfg = validate_config({"aggregates": {"count": count}}).aggregates
    snap, _ = make_aggregates(cfg, 1)
    pos, radius = unwrapped_positions(snap) * 1e9, snap.radius * 1e9
    bounds = np.flatnonzero(np.diff(snap.aggregate)) + 1
    pieces = [(p - p.mean(axis=0), r) for p, r in zip(np.split(pos, bounds), np.split(radius, bounds))]
    dep = Depositor(len(radius), 2000.0, 2000.0, float(radius.max()), cfg.placement_factor, seed=1)
    dep.reset()
    t0 = time.perf_counter()
    dep.deposit(*pieces[0], 0)  # compiles the kernels
    ti.sync()
    compile_s = time.perf_counter() - t0
    rows, per_block = [], int(np.ceil((len(pieces) - 1) / blocks))
    total = 0.0
    for b in range(blocks):
        chunk = range(1 + b * per_block, min(len(pieces), 1 + (b + 1) * per_block))
        t0 = time.perf_counter()
        for k in chunk:
            dep.deposit(*pieces[k], k)
        ti.sync()
        wall = time.perf_counter() - t0
        total += wall
        rows.append({"block": b + 1, "aggregates": len(chunk), "film_particles_after": dep.n,
                     "film_height_nm_after": film_height(dep.positions(), radius[: dep.n]),
                     "ms_per_aggregate": 1e3 * wall / max(len(chunk), 1)})
    return [{"arch": backend.arch, "precision": "f64", "threads": backend.threads, "aggregates": len(pieces),
             "particles": dep.n, "deposition_s": total, "aggregates_per_s": (len(pieces) - 1) / total,
             "compile_s": compile_s, "grid_reallocations": dep.reallocations, "blocks": rows, "machine": machine()}]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archs", nargs="+", default=["cpu", "gpu"])
    parser.add_argument("--count", type=int, default=14500)
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--worker", metavar="ARCH", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.count, args.blocks)))
        return
    rows = []
    for arch in args.archs:
        rows += run_worker(__file__, [arch, "--count", str(args.count), "--blocks", str(args.blocks)], arch)
    print(f"# ballistic deposition, 2000 nm x 2000 nm box, thesis sizes; {machine()}")
    for r in rows:
        print(f"{r['arch']}: {r['aggregates']} aggregates, {r['particles']} particles, deposition {r['deposition_s']:.2f} s "
              f"({r['aggregates_per_s']:.0f} aggregates/s), compile {r['compile_s']:.2f} s, "
              f"grid re-allocations {r['grid_reallocations']}")
        print(f"{'block':>6} {'aggregates':>10} {'particles after':>15} {'height after nm':>15} {'ms/aggregate':>12}")
        for b in r["blocks"]:
            print(f"{b['block']:>6} {b['aggregates']:>10} {b['film_particles_after']:>15} "
                  f"{b['film_height_nm_after']:>15.0f} {b['ms_per_aggregate']:>12.3f}")
    write_results("film", rows)


if __name__ == "__main__":
    main()

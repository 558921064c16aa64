"""The cost of an aggregate's mobility (docs/mobility.md): for tunable aggregates (Df 1.8, kf
1.3, thesis radii) of 32, 128 and 512 particles, the random-walker hydrodynamic radius against
the number of walkers (time per aggregate and its standard error, relative), and the
projected-area radius against the number of orientations. Prints a table and writes
benchmarks/results/mobility.json.

usage: python benchmarks/mobility.py [--arch cpu] [--sizes 32 128 512] [--walkers 1000 10000 100000]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_worker, write_results  # noqa: E402


def worker(arch: str, sizes: list[int], walkers: list[int]) -> list[dict]:
    import numpy as np

    from taichi_dem.analysis.mixing import random_directions
    from taichi_dem.analysis.mobility import capacitance_radius, projected_area
    from taichi_dem.backend import init_backend
    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import make_aggregates

    backend = init_backend(arch, "f64")
    capacitance_radius(np.zeros((1, 3)), np.ones(1), 100)  # compiles
    rows = []
    for n in sizes:
        cfg = validate_config({"aggregates": {"count": 1, "fractal_dimension": 1.8, "prefactor": 1.3, "cluster_size": 8,
                                              "size": {"kind": "monodisperse", "value": n}}})
        snap, _ = make_aggregates(cfg.aggregates, 1)
        for count in walkers:
            t0 = time.perf_counter()
            r_h, error = capacitance_radius(snap.pos, snap.radius, count, seed=1)
            rows.append({"arch": backend.arch, "particles": n, "what": "r_h", "walkers": count,
                         "seconds": time.perf_counter() - t0, "relative_error": error / r_h, "machine": machine()})
        for orientations in (4, 16, 64):
            t0 = time.perf_counter()
            area, error = projected_area(snap.pos, snap.radius, random_directions(orientations, 1),
                                         float(snap.radius.mean()) / 20)
            rows.append({"arch": backend.arch, "particles": n, "what": "r_pa", "orientations": orientations,
                         "seconds": time.perf_counter() - t0, "relative_error": 0.5 * error / area, "machine": machine()})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--sizes", type=int, nargs="+", default=[32, 128, 512])
    parser.add_argument("--walkers", type=int, nargs="+", default=[1000, 10000, 100000])
    parser.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        arch, sizes, walkers = args.worker
        print(json.dumps(worker(arch, json.loads(sizes), json.loads(walkers))))
        return
    rows = run_worker(__file__, [args.arch, json.dumps(args.sizes), json.dumps(args.walkers)], args.arch)
    print(f"# {rows[0]['machine']}, {rows[0]['arch']}")
    print(f"{'N':>5} {'radius':>7} {'walkers / orientations':>23} {'s per aggregate':>16} {'rel. error':>11}")
    for r in rows:
        print(f"{r['particles']:>5} {r['what']:>7} {r.get('walkers', r.get('orientations')):>23} {r['seconds']:>16.3f} "
              f"{r['relative_error']:>11.2e}")
    write_results("mobility", rows)


if __name__ == "__main__":
    main()

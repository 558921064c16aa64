"""Langevin deposition speed (docs/deposition.md): the thesis film (about 600,000 primary particles,
14,500 aggregates of the thesis sizes, 2000 nm x 2000 nm box) deposited by Langevin transport at
one Peclet number (goal: under 10 minutes on 2 CPU cores), and the cost per aggregate against Pe
on a smaller film in the same box, next to ballistic deposition of the same aggregates in the
same run. Prints a table and writes benchmarks/results/<name>.json (default langevin.json).

usage: python benchmarks/langevin.py [--archs cpu gpu] [--count 14500] [--peclet 10]
                                     [--sweep-count 1000] [--sweep 0.01 1 100 10000] [--name langevin]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_worker, write_results  # noqa: E402

WIDTH = 2000.0  # nm


def _film(arch: str, count: int, peclets: list[float]) -> list[dict]:
    """One film of `count` aggregates: ballistic, then Langevin at each Pe (a fresh depositor each)."""
    import taichi as ti

    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import make_aggregates
    from taichi_dem.generation.deposition import aggregate_pieces, deposit_film
    from taichi_dem.generation.langevin import deposit_langevin
    from taichi_dem.measure import film_height
    from taichi_dem.stages import langevin_transport

    cfg = validate_config({"aggregates": {"count": count}, "film": {"transport": "langevin",
                                                                   "langevin": {"peclet": 1.0}}})
    snap, _ = make_aggregates(cfg.aggregates, 1)
    _, pieces = aggregate_pieces(snap)
    t0 = time.perf_counter()
    pos, radius, _ = deposit_film(pieces, WIDTH, WIDTH, cfg.aggregates.placement_factor, 1)
    ti.sync()
    rows = [{"transport": "ballistic", "peclet": float("inf"), "aggregates": len(pieces), "particles": len(radius),
             "wall_s": time.perf_counter() - t0, "film_height_nm": film_height(pos, radius)}]
    for pe in peclets:
        point = cfg.model_copy(update={"film": cfg.film.model_copy(update={
            "langevin": cfg.film.langevin.model_copy(update={"peclet": pe})})})
        transport, description = langevin_transport(point, snap)
        t0 = time.perf_counter()
        pos, radius, arrivals = deposit_langevin(pieces, transport, WIDTH, WIDTH, cfg.aggregates.placement_factor, 1)
        ti.sync()
        rows.append({"transport": "langevin", "peclet": pe, "aggregates": len(pieces), "particles": len(radius),
                     "wall_s": time.perf_counter() - t0, "film_height_nm": film_height(pos, radius),
                     "steps": int(arrivals.steps.sum()), "relaunches": int(arrivals.relaunches.sum()),
                     "batch": arrivals.batch, "long_steps_taken_again": arrivals.fallbacks,
                     "drift_velocity_m_s": description["drift_velocity_m_s"], "peclet_range": description["peclet"]})
    ballistic = rows[0]["wall_s"]
    for r in rows:
        r.update({"arch": arch, "precision": "f64", "ms_per_aggregate": 1e3 * r["wall_s"] / r["aggregates"],
                  "vs_ballistic": r["wall_s"] / ballistic, "machine": machine()})
    return rows


def worker(arch: str, count: int, peclet: float, sweep_count: int, sweep: list[float]) -> list[dict]:
    from taichi_dem.backend import init_backend

    backend = init_backend(arch, "f64")
    rows = [dict(r, scene="sweep") for r in _film(backend.arch, sweep_count, sweep)] if sweep else []
    if count:
        rows += [dict(r, scene="thesis film") for r in _film(backend.arch, count, [peclet])]
    for r in rows:
        r["threads"] = backend.threads
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archs", nargs="+", default=["cpu", "gpu"])
    parser.add_argument("--count", type=int, default=14500, help="aggregates of the thesis film (0: skip it)")
    parser.add_argument("--peclet", type=float, default=10.0, help="Pe of the thesis film")
    parser.add_argument("--sweep-count", type=int, default=1000, help="aggregates of the Pe sweep's film")
    parser.add_argument("--sweep", type=float, nargs="*", default=[0.01, 1.0, 100.0, 10000.0])
    parser.add_argument("--name", default="langevin", help="results file benchmarks/results/NAME.json")
    parser.add_argument("--worker", metavar="ARCH", help=argparse.SUPPRESS)
    args = parser.parse_args()
    forwarded = ["--count", str(args.count), "--peclet", str(args.peclet), "--sweep-count", str(args.sweep_count),
                 "--sweep", *map(str, args.sweep)]
    if args.worker:
        print(json.dumps(worker(args.worker, args.count, args.peclet, args.sweep_count, args.sweep)))
        return
    rows = []
    for arch in args.archs:
        rows += run_worker(__file__, [arch, *forwarded], arch)
    print(f"# Langevin deposition, {WIDTH:.0f} nm x {WIDTH:.0f} nm box, thesis sizes, f64; {machine()}")
    print(f"{'arch':>5} {'scene':>12} {'transport':>10} {'Pe':>8} {'aggregates':>10} {'particles':>9} {'wall s':>8} "
          f"{'ms/agg':>8} {'x ballistic':>11} {'steps/agg':>9} {'batch':>5} {'relaunch':>8} {'height nm':>9}")
    for r in rows:
        steps = r.get("steps", 0) / r["aggregates"]
        print(f"{r['arch']:>5} {r['scene']:>12} {r['transport']:>10} {r['peclet']:>8.3g} {r['aggregates']:>10} "
              f"{r['particles']:>9} {r['wall_s']:>8.1f} {r['ms_per_aggregate']:>8.2f} {r['vs_ballistic']:>11.1f} "
              f"{steps:>9.0f} {r.get('batch', 1):>5} {r.get('relaunches', 0):>8} {r['film_height_nm']:>9.0f}")
    write_results(args.name, rows)


if __name__ == "__main__":
    main()

"""Compaction of R films at once, as replicas of one simulation (`scenes.compaction.compact_replicas`,
docs/dem.md "Replicas"), against the same R films compacted one after the other in the same process
(kernels compiled before either is timed): wall time, the share of set-up, and whether every film's
result (records, breaks, final state) is the one it gets alone. The films: `--aggregates`
aggregates of 2.5 nm particles (one radius: one model and time step for all), seeds 1..R, in a
300 nm box, pressed to 0.3 MPa with the test suite's protocol. Prints a table and writes
benchmarks/results/compaction_replicas.json.

usage: python benchmarks/compaction_replicas.py [--replicas 1 4 16] [--aggregates 2] [--arch cpu]
                                                [--precision f64]
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
from common import machine, replica_rows, write_results  # noqa: E402

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]  # benchmarks/analysis.py hides `analysis`

CONFIG = {
    "dem": {"time_step_safety": 0.08},
    "compaction": {"pressures": ["0.3 MPa"], "plate_speed": "20 m/s", "hold_time": "0.5 ns", "record_every": 500,
                   "relax": {"background_damping": "200 1/ns", "max_time": "1 ns", "record_every": 500}}}


def films(count: int, aggregates: int) -> list:
    """Films of seeds 1..count, `aggregates` aggregates of 2.5 nm particles each."""
    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import make_aggregates
    from taichi_dem.generation.deposition import film_of_aggregates

    cfg = validate_config({"aggregates": {"count": aggregates, "radius": {"kind": "monodisperse",
                                                                          "value": "2.5 nm"}}}).aggregates
    return [film_of_aggregates(make_aggregates(cfg, seed)[0], (300.0, 300.0), cfg.placement_factor, seed, 0.99)[0]
            for seed in range(1, count + 1)]


def _same(a, b) -> bool:
    """Two compactions of a film: the same records, breaks and final state."""
    import numpy as np

    tables = all(np.array_equal(np.asarray(x[k]), np.asarray(y[k])) for x, y in ((a.records, b.records),
                                                                                 (a.breaks, b.breaks)) for k in x)
    return tables and all(np.array_equal(getattr(a.snapshot, k), getattr(b.snapshot, k)) for k in ("pos", "vel"))


def worker(arch: str, precision: str, count: int, aggregates: int) -> list[dict]:
    from taichi_dem.backend import init_backend
    from taichi_dem.config import validate_config
    from taichi_dem.scenes.compaction import compact, compact_replicas

    backend = init_backend(arch, precision)
    cfg = validate_config(CONFIG)
    snaps = films(count, aggregates)
    compact_replicas(films(2, aggregates), cfg)  # compiles what both paths use (cached between processes)
    t0 = time.perf_counter()
    alone = [compact(s, cfg)[0] for s in snaps]
    t1 = time.perf_counter()
    together = [runs[0] for runs in compact_replicas(snaps, cfg)]
    t2 = time.perf_counter()
    return [{"arch": backend.arch, "precision": precision, "replicas": count, "aggregates": aggregates,
             "particles": sum(s.n for s in snaps), "steps_max": max(r.results["steps"] for r in alone),
             "steps_total": sum(r.results["steps"] for r in alone),
             "alone_s": t1 - t0, "alone_setup_s": sum(r.results["setup_s"] for r in alone),
             "together_s": t2 - t1, "together_setup_s": together[0].results["setup_s"],
             "steps_per_launch_together": together[0].results["steps_per_launch"],
             "speedup": (t1 - t0) / (t2 - t1), "same_as_alone": all(map(_same, together, alone)),
             "machine": machine()}]


def main() -> None:
    ran = replica_rows(__file__, __doc__, worker, [1, 4, 16], 2)
    if ran is None:
        return
    args, rows = ran
    print(f"# compaction of R films together (replicas) and one after the other; {args.arch} {args.precision}; "
          f"{machine()}")
    print(f"{'R':>4} {'particles':>9} {'steps max':>9} {'alone s':>8} {'set-up':>7} {'together s':>10} "
          f"{'set-up':>7} {'speed-up':>8} {'same':>5}")
    for r in rows:
        print(f"{r['replicas']:>4} {r['particles']:>9} {r['steps_max']:>9} {r['alone_s']:>8.1f} "
              f"{r['alone_setup_s']:>7.1f} {r['together_s']:>10.1f} {r['together_setup_s']:>7.1f} "
              f"{r['speedup']:>8.2f} {str(r['same_as_alone']):>5}")
    write_results("compaction_replicas", rows)


if __name__ == "__main__":
    main()

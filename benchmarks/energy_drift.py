"""Energy error and drift per step of velocity Verlet, without damping, against the time step, for
f64, mixed and f32: a free cluster of 20 particles of 1.5, 4.5 and 11.5 nm released off
equilibrium (`taichi_dem.verify.released_cluster_energy`), kinetic + pair potential energy over
200 ps, dry (no menisci: a smooth model, where the integrator's order shows) and at RH 0.5 (the
menisci's rupture is a jump of the force). Error: the largest |E(t) - E(0)|; drift: the slope of a
straight line through E(t), per step; both as fractions of the cluster's binding energy. Each
precision runs in its own process. Prints a table and writes benchmarks/results/energy_drift.json;
docs/time_step.md quotes it.

usage: python benchmarks/energy_drift.py [--safeties 0.1 0.05 0.025 0.0125] [--precisions f64 mixed f32]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
from common import machine, run_worker, write_results  # noqa: E402

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

TIME_PS = 200.0
MODELS = {"dry": {"capillary": False, "relative_humidity": 0.0}, "RH 0.5": {"relative_humidity": 0.5}}


def worker(precision: str, safeties: list[float]) -> list[dict]:
    from taichi_dem.backend import init_backend
    from taichi_dem.verify import released_cluster_energy

    backend = init_backend("cpu", precision, 1)
    rows = []
    for name, contact in MODELS.items():
        for safety in safeties:
            t0 = time.perf_counter()
            run = released_cluster_energy(safety, TIME_PS, **contact)
            e = run["energy"] / run["binding"]
            slope = np.polyfit(run["time"], e, 1)[0] * run["dt"]  # per step
            rows.append({"machine": machine(), "backend": backend.arch, "precision": backend.precision,
                         "model": name, "safety": safety, "dt_omega": 2 * np.pi * safety, "steps": run["steps"],
                         "energy_error": float(np.abs(e).max()), "drift_per_step": float(slope),
                         "binding_energy_J": run["binding"] * 1e-21, "wall_s": time.perf_counter() - t0})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--safeties", type=float, nargs="+", default=[0.1, 0.05, 0.025, 0.0125])
    parser.add_argument("--precisions", nargs="+", default=["f64", "mixed", "f32"])
    parser.add_argument("--worker", nargs=2, metavar=("PRECISION", "SAFETIES"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker[0], json.loads(args.worker[1]))))
        return
    rows = []
    for precision in args.precisions:
        rows += run_worker(__file__, [precision, json.dumps(args.safeties)], precision)
    print(f"# {machine()}, cpu, 1 thread; free 20-particle cluster, {TIME_PS:g} ps; fractions of its binding energy")
    print(f"{'model':>7} {'precision':>9} {'safety':>7} {'dt*omega':>9} {'steps':>7} {'max |dE|':>10} "
          f"{'order':>6} {'drift/step':>11}")
    for k, r in enumerate(rows):
        prev = rows[k - 1] if k and rows[k - 1]["model"] == r["model"] and rows[k - 1]["precision"] == r["precision"] \
            else None
        order = np.log2(prev["energy_error"] / r["energy_error"]) / np.log2(prev["safety"] / r["safety"]) if prev \
            else float("nan")
        print(f"{r['model']:>7} {r['precision']:>9} {r['safety']:7.4f} {r['dt_omega']:9.3f} {r['steps']:7d} "
              f"{r['energy_error']:10.3e} {order:6.2f} {r['drift_per_step']:11.2e}")
    write_results("energy_drift", rows)


if __name__ == "__main__":
    main()

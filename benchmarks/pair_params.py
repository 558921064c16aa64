"""Cost of per-component-pair parameters (docs/models/pair_parameters.md): CPU milliseconds per step
of the force kernels (pair forces and gather with the substrate, the full TiO2 model, f64, one
thread: CPU time is less disturbed by the other tenants of a shared host than wall time) on the
20,000-particle film of `benchmarks/dem.py`, for

- "uniform": one component, the kernels read pairs[0, 0] and no components (today's models);
- "table, all A": B's shear strength differs, so the kernels read each pair's component pair, but
  every particle is A (the cost of the table read alone, the same forces);
- "two components": the same model with alternate particles B.

With --baseline DIR (a checkout of the commit before the pair tables, e.g. `git worktree add
/tmp/base 03155fe`) the uniform case also runs on that tree: the ratio is the speed change of a
one-component model. The trees run alternately in separate processes, best of several rounds
each (this host is shared and noisy). Prints a table and writes benchmarks/results/pair_params.json.

usage: python benchmarks/pair_params.py [--baseline DIR] [--rounds 5] [--peers DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, write_results  # noqa: E402
from dem import SCALE_NM, _timed, make_film  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = {"uniform": ({}, False), "table, all A": ({"B": {"shear_strength": 0.5e9}}, False),
            "two components": ({"B": {"shear_strength": 0.5e9}}, True)}


def worker(film_path: str, variant: str) -> dict:
    """ms per step of the force kernels of one variant, in the tree this process imports."""
    from taichi_dem.backend import init_backend
    from taichi_dem.config import validate_config
    from taichi_dem.dem import simulation_for
    from taichi_dem.snapshot import Snapshot

    init_backend("cpu", "f64", threads=1)
    film = np.load(film_path)
    radius = film["radius"] * SCALE_NM * 1e-9
    contact, mixed = VARIANTS[variant]
    component = (np.arange(len(radius)) % 2).astype(np.int8) if mixed else None
    snap = Snapshot(pos=film["pos"] * SCALE_NM * 1e-9, radius=radius, box=film["box"] * SCALE_NM * 1e-9,
                    component=component)
    sim, step = simulation_for(snap, validate_config({"contact": contact, "dem": {"mode": "single"}}))
    sim.run(10)
    cpu_ms = lambda fn: 1e3 * _timed(fn, 20, clock=time.process_time)  # noqa: E731
    return {"variant": variant, "pair_ms": cpu_ms(sim.pair_kernel),
            "gather_ms": cpu_ms(lambda: sim.gather_kernel(kick=False)), "pairs": sim.nlist.n_pairs,
            "particles": snap.n}


def _run(tree: Path, film: Path, variant: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, __file__, "--worker", str(film), variant], cwd=tree, env=env,
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{tree} {variant}: {out.stderr.strip().splitlines()[-1]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="a checkout of the commit before the pair tables")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--peers", type=Path, default=ROOT.parent / "shared" / "peers")
    parser.add_argument("--worker", nargs=2, metavar=("FILM", "VARIANT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(*args.worker)))
        return
    film = make_film(args.peers)
    runs = [("this tree", ROOT, v) for v in VARIANTS]
    if args.baseline:
        runs.insert(0, ("baseline", args.baseline.resolve(), "uniform"))
    best: dict[tuple[str, str], dict] = {}
    for _ in range(args.rounds):
        for tree_name, tree, variant in runs:
            row = _run(tree, film, variant)
            key = (tree_name, variant)
            old = best.get(key, {"pair_ms": float("inf"), "gather_ms": float("inf")})
            best[key] = {**row, "tree": tree_name, "pair_ms": min(row["pair_ms"], old["pair_ms"]),
                         "gather_ms": min(row["gather_ms"], old["gather_ms"])}
    base = best.get(("baseline", "uniform"), best[("this tree", "uniform")])
    print(f"# force kernels, 20,000-particle film, cpu f64, 1 thread, CPU ms per launch, best of {args.rounds} "
          f"alternating processes; {machine()}")
    print(f"{'tree':>10} {'variant':>15} {'pairs ms':>9} {'x base':>7} {'gather ms':>9} {'x base':>7}")
    rows = []
    for (tree_name, variant), row in best.items():
        ratios = {"pair_ratio": row["pair_ms"] / base["pair_ms"], "gather_ratio": row["gather_ms"] / base["gather_ms"]}
        print(f"{tree_name:>10} {variant:>15} {row['pair_ms']:>9.3f} {ratios['pair_ratio']:>7.3f} "
              f"{row['gather_ms']:>9.3f} {ratios['gather_ratio']:>7.3f}")
        rows.append({**row, **ratios, "arch": "cpu", "precision": "f64", "threads": 1, "rounds": args.rounds,
                     "machine": machine()})
    write_results("pair_params", rows)


if __name__ == "__main__":
    main()

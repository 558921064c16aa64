"""What one speed lever of the DEM step buys (issue 23, part 3): milliseconds per whole step
(`Simulation.run`, neighbour rebuilds included) of the 20,000-particle bonded film of
`benchmarks/dem.py` with its sinter bridges ("bridges") and of the full non-bonded model on the
same film ("full"), on this tree and on `--baseline DIR` (a checkout of the commit before the
lever, e.g. `git worktree add /tmp/base HEAD~1`).

This host is shared: its speed drifts by tens of per cent within a minute, so even the best of
several alternating processes cannot resolve a 5 % lever (the "full" model, which a bridge
lever does not touch, came out 27 % "faster"; the best turn of a tree against a copy of itself
in one process, 22 %). Both trees therefore run in one process (the second tree's
modules imported under the same names after the first's are set aside, on the one Taichi
runtime), their simulations stepped in turns of a few steps, many turns: the gain is the median
of the per-turn time ratios, with its quartiles; `--control` adds the baseline against a copy of
itself, the noise floor (median 0.997, quartiles 0.89-1.11 with 80 turns of 15 steps). After the
turns both simulations have made the same steps: the largest position difference between them
says whether the lever changes results (0: bit for bit). The row
of the lever (`--lever NAME`) is added to benchmarks/results/dem_levers.json, which keeps the
rows of earlier levers.

usage: python benchmarks/dem_levers.py --baseline DIR --lever NAME [--turns 80] [--steps 15]
                                       [--threads 1] [--precisions f64 f32] [--control] [--peers DIR]
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine, run_worker, write_results  # noqa: E402
from dem import film_snapshot, make_film  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
VARIANTS = ("bridges", "full")


def _simulation(tree: str, film_path: str, precision: str, threads: int, variant: str):
    """The variant's simulation made by the taichi_dem of `tree` (imported afresh: the modules of
    a tree loaded before are set aside, their objects live on), ten steps run (compiled)."""
    for name in [m for m in sys.modules if m == "taichi_dem" or m.startswith("taichi_dem.")]:
        del sys.modules[name]
    sys.path.insert(0, tree)
    try:
        from taichi_dem import backend
        from taichi_dem.config import ContactSection, DemSection, SinterBridgeSection
        from taichi_dem.dem import Simulation, dem_state
        from taichi_dem.model import ContactModel
        from taichi_dem.physics.sinter_bridge import BridgeModel
        from taichi_dem.state import BondTable
        from taichi_dem.time_step import bond_geometry, time_step_for
    finally:
        sys.path.remove(tree)
    if not backend.__file__.startswith(tree):
        raise RuntimeError(f"{tree}: imported {backend.__file__} instead")
    if _simulation.started:  # Taichi runs: this tree's backend module is told so
        backend._active = backend.wanted_backend("cpu", precision, threads)
    else:
        backend.init_backend("cpu", precision, threads)
        _simulation.started = True
    snap = film_snapshot(film_path)
    radii = snap.radius * 1e9
    material = BridgeModel.from_config(SinterBridgeSection())
    model = ContactModel.from_config(ContactSection(), radii)
    bridged = variant == "bridges"
    dt = time_step_for(model, radii, DemSection(), material if bridged else None,
                       bond_geometry(snap) if bridged else None).dt
    sim = Simulation(dem_state(snap, model), model, dt, mode="bridges" if bridged else "single",
                     bonds=BondTable.from_snapshot(snap) if bridged else None, bridges=material)
    sim.run(10)
    return sim


_simulation.started = False


def worker(baseline: str, lever: str, film_path: str, precision: str, threads: int, variant: str, turns: int,
           steps: int) -> dict:
    """ms per step of both trees' simulations of the variant, stepped in turns in this process."""
    sims = [_simulation(tree, film_path, precision, threads, variant) for tree in (baseline, lever)]
    times: list[list[float]] = [[], []]
    for _ in range(turns):
        for sim, out in zip(sims, times):
            t0 = time.perf_counter()
            sim.run(steps)
            out.append(1e3 * (time.perf_counter() - t0) / steps)
    ratios = sorted(b / a for b, a in zip(*times))
    moved = float(np.abs(sims[1].positions() - sims[0].positions()).max())
    return {"baseline_ms": statistics.median(times[0]), "lever_ms": statistics.median(times[1]),
            "gain": statistics.median(ratios), "gain_quartiles": [ratios[turns // 4], ratios[(3 * turns) // 4]],
            "steps_run": sims[0].steps, "max_position_difference_nm": moved}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="a checkout of the commit before the lever")
    parser.add_argument("--lever", help="the lever's name in the results")
    parser.add_argument("--turns", type=int, default=80)
    parser.add_argument("--steps", type=int, default=15)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--precisions", nargs="+", default=["f64", "f32"])
    parser.add_argument("--control", action="store_true", help="also the baseline against a copy of itself")
    parser.add_argument("--peers", type=Path, default=ROOT.parent / "shared" / "peers")
    parser.add_argument("--worker", nargs=8, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        b, lv, film, precision, threads, variant, turns, steps = args.worker
        print(json.dumps(worker(b, lv, film, precision, int(threads), variant, int(turns), int(steps))))
        return
    if args.baseline is None or args.lever is None:
        parser.error("--baseline DIR and --lever NAME are required")
    film = make_film(args.peers)
    baseline = str(args.baseline.resolve())
    pairs = [(args.lever, ROOT)]
    if args.control:
        copy = Path(tempfile.mkdtemp()) / "baseline"
        shutil.copytree(baseline, copy, ignore=shutil.ignore_patterns(".git", "outputs"))
        pairs.append(("control: baseline against a copy", copy))
    print(f"# ms per step, 20,000-particle film, cpu, {args.threads} thread(s), {args.turns} turns of {args.steps} "
          f"steps per tree in one process; gain = median of the per-turn ratios; {machine()}")
    print(f"{'lever':>34} {'precision':>9} {'variant':>8} {'baseline':>9} {'lever':>9} {'gain':>6} {'quartiles':>12} "
          f"{'max |dx| nm':>10}")
    rows = []
    for name, tree in pairs:
        for precision in args.precisions:
            for variant in VARIANTS:
                row = run_worker(__file__, [baseline, str(tree), str(film), precision, str(args.threads), variant,
                                            str(args.turns), str(args.steps)], f"{name} {precision} {variant}")
                if not row:  # reported and skipped
                    continue
                q = row["gain_quartiles"]
                print(f"{name:>34} {precision:>9} {variant:>8} {row['baseline_ms']:>9.3f} {row['lever_ms']:>9.3f} "
                      f"{row['gain']:>6.3f} {q[0]:>5.3f}-{q[1]:.3f} {row['max_position_difference_nm']:>10.2e}")
                rows.append({"lever": name, "precision": precision, "variant": variant, **row, "arch": "cpu",
                             "threads": args.threads, "turns": args.turns, "steps": args.steps, "machine": machine()})
    path = RESULTS_DIR / "dem_levers.json"
    names = {r["lever"] for r in rows}
    kept = [r for r in json.loads(path.read_text()) if r["lever"] not in names] if path.exists() else []
    write_results("dem_levers", kept + rows)


if __name__ == "__main__":
    main()

"""Compaction accuracy against speed: the final porosity, film height and broken-bridge count of
a small bonded compaction (the film of FILM_CONFIG, about 300 particles in a 300 nm box, 0.3 MPa,
sinter bridges), with the wall time of each run: for each plate speed at the default time-step
fraction (errors relative to the slowest speed), and for each time-step fraction at
--step-speed (errors relative to the smallest step). It answers "how fast may I press, how large
a step may I take". Prints a table and writes benchmarks/results/compaction.json.

usage: python benchmarks/compaction.py [--speeds 5 2 1] [--safeties 0.08 0.05 0.025]
                                       [--step-speed 5] [--precision f64] [--arch cpu] [--reuse]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
from common import RESULTS_DIR, machine, run_worker, write_results  # noqa: E402

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]  # benchmarks/analysis.py hides `analysis`

FILM_CONFIG = {
    "run": {"name": "bench_film", "seed": 5, "stages": ["aggregates", "film"]},
    "aggregates": {"count": 12, "cluster_size": 4, "size": {"kind": "monodisperse", "value": 40}},
    "film": {"width": ["300 nm", "300 nm"], "max_height": "150 nm", "porosity_samples": 20000},
}
PRESSURE = "0.3 MPa"
DEFAULT_SAFETY = 0.05


def film_state(precision: str) -> Path:
    """The benchmark film (grown once, cached next to the results)."""
    from taichi_dem.backend import init_backend
    from taichi_dem.config import validate_config
    from taichi_dem.pipeline import run_pipeline
    from taichi_dem.stages import STAGES

    path = RESULTS_DIR / "compaction_film" / "state_film.npz"
    if not path.exists():
        cfg = validate_config(FILM_CONFIG)
        run_pipeline(cfg, path.parent, STAGES, lambda: (init_backend("cpu", precision), {})[1], overwrite=True)
    return path


def worker(arch: str, precision: str, speed: float, safety: float) -> list[dict]:
    from taichi_dem.analysis.porosity import film_porosity
    from taichi_dem.backend import init_backend
    from taichi_dem.config import validate_config
    from taichi_dem.scenes.compaction import compact
    from taichi_dem.snapshot import load_snapshot

    backend = init_backend(arch, precision)
    snap = load_snapshot(RESULTS_DIR / "compaction_film" / "state_film.npz")
    cfg = validate_config({"dem": {"time_step_safety": safety}, "compaction": {
        "pressures": [PRESSURE], "plate_speed": f"{speed} m/s", "hold_time": "0.5 ns", "record_every": 10_000,
        "max_time": "2 us",
        "relax": {"background_damping": "200 1/ns", "max_time": "3 ns", "record_every": 1000}}})
    t0 = time.perf_counter()
    run = compact(snap, cfg)[0]
    wall = time.perf_counter() - t0
    r = run.results
    porosity = film_porosity(run.snapshot, h=1.0).porosity
    return [{"arch": backend.arch, "precision": precision, "plate_speed_m_per_s": speed, "safety": safety,
             "dt_s": r["time_step"]["dt_s"], "particles": snap.n, "bridges": r["bridges"], "steps": r["steps"],
             "wall_s": wall, "porosity": porosity, "film_height_m": r["film_height_m"],
             "broken_bridges": r["broken_bridges"], "hold_stress_relative_error": r["hold_stress_relative_error"],
             "relaxed": r["relaxed"], "machine": machine()}]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speeds", nargs="+", type=float, default=[5.0, 2.0, 1.0])
    parser.add_argument("--safeties", nargs="+", type=float, default=[0.08, 0.05, 0.025])
    parser.add_argument("--step-speed", type=float, default=5.0, help="plate speed of the time-step runs (m/s)")
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--reuse", action="store_true", help="keep the runs of the last results file with the "
                        "same speed, safety, arch and precision instead of running them again")
    parser.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        arch, precision, speed, safety = args.worker
        print(json.dumps(worker(arch, precision, float(speed), float(safety))))
        return
    film_state(args.precision)
    runs = sorted({(s, DEFAULT_SAFETY) for s in args.speeds} | {(args.step_speed, f) for f in args.safeties},
                  key=lambda r: (-r[0], -r[1]))
    done = _previous(args) if args.reuse else {}
    rows = []
    for speed, safety in runs:
        rows += [done[speed, safety]] if (speed, safety) in done else \
            run_worker(__file__, [args.arch, args.precision, str(speed), str(safety)], f"{speed} m/s {safety}")
    series = {"plate_speed": [r for r in rows if r["safety"] == DEFAULT_SAFETY],
              "time_step": [r for r in rows if r["plate_speed_m_per_s"] == args.step_speed]}
    out = []
    for name, group in series.items():
        reference = min(group, key=lambda r: (r["plate_speed_m_per_s"], r["safety"]))
        for r in group:
            out.append({**r, "series": name, "reference": r is reference,
                        "porosity_error": r["porosity"] - reference["porosity"],
                        "broken_bridges_relative_error": (r["broken_bridges"] - reference["broken_bridges"]) /
                        max(reference["broken_bridges"], 1)})
    _print(out)
    write_results("compaction", out)


def _previous(args) -> dict[tuple[float, float], dict]:
    """Runs of the last results file for this arch and precision, by (speed, safety)."""
    path = RESULTS_DIR / "compaction.json"
    rows = json.loads(path.read_text()) if path.exists() else []
    keep = ("arch", "precision", "plate_speed_m_per_s", "safety", "dt_s", "particles", "bridges", "steps", "wall_s",
            "porosity", "film_height_m", "broken_bridges", "hold_stress_relative_error", "relaxed", "machine")
    return {(r["plate_speed_m_per_s"], r["safety"]): {k: r[k] for k in keep} for r in rows
            if r["arch"] == args.arch and r["precision"] == args.precision}


def _print(rows: list[dict]) -> None:
    r0 = rows[0]
    print(f"# compaction accuracy: {r0['particles']} particles, {r0['bridges']} bridges, {PRESSURE}, "
          f"{r0['arch']} {r0['precision']}; {machine()}")
    print("# errors relative to the slowest plate (plate_speed series) or the smallest step (time_step series)")
    print(f"{'series':>11} {'m/s':>5} {'safety':>6} {'steps':>8} {'wall s':>7} {'porosity':>8} {'d porosity':>10} "
          f"{'broken':>6} {'d broken':>8} {'hold err':>8}")
    for r in rows:
        print(f"{r['series']:>11} {r['plate_speed_m_per_s']:>5g} {r['safety']:>6g} {r['steps']:>8} "
              f"{r['wall_s']:>7.1f} {r['porosity']:>8.4f} {r['porosity_error']:>+10.4f} {r['broken_bridges']:>6} "
              f"{r['broken_bridges_relative_error']:>+8.1%} {r['hold_stress_relative_error']:>8.2%}")


if __name__ == "__main__":
    main()

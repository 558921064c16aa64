"""Time-step accuracy: the energy error of the lightest adhesive pair against the time-step
safety (dt / the automatic period, dt omega = 2 pi safety). Two free 1.5 nm particles (the
smallest of the size table), undamped, released at rest at nominal gaps s0 across the adhesive
well at several humidities (`taichi_dem.verify.released_pair_energy_error`); the row's error is
the worst over the release gaps, as a fraction of the well depth. The largest safety whose error
stays below 1 % is dem.max_safety's default. Prints a table and writes
benchmarks/results/time_step.json.

usage: python benchmarks/time_step.py [--safeties 0.2 0.1 0.08 0.05 0.025] [--rh 0.05 0.5 0.9 0.95]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
from common import machine, write_results  # noqa: E402

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

RADIUS = 1.5  # nm
GAPS = (-0.2, 0.1, 0.3, 0.45, 0.6, 0.75, 0.85)  # nm: release gaps (those beyond the rupture do not move)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--safeties", type=float, nargs="+", default=[0.2, 0.1, 0.08, 0.05, 0.025])
    parser.add_argument("--rh", type=float, nargs="+", default=[0.05, 0.5, 0.9, 0.95])
    parser.add_argument("--precision", default="f64")
    args = parser.parse_args()
    from taichi_dem.backend import init_backend
    from taichi_dem.verify import released_pair_energy_error

    backend = init_backend("cpu", args.precision)
    rows = []
    print(f"# {machine()}, cpu, {args.precision}; 1.5/1.5 nm pair, worst over release gaps {GAPS} nm")
    print(f"{'RH':>5} {'safety':>7} {'dt*omega':>9} {'max |dE|/depth':>15} {'at s0 nm':>9} {'s':>6}")
    for rh in args.rh:
        for safety in args.safeties:
            start = time.perf_counter()
            results = [(released_pair_energy_error(RADIUS, s0, safety, relative_humidity=rh), s0) for s0 in GAPS]
            worst, s0 = max(results, key=lambda r: r[0]["error"])
            rows.append({"machine": machine(), "backend": backend.arch, "precision": backend.precision,
                         "relative_humidity": rh, "safety": safety, "dt_omega": worst["dt_omega"],
                         "energy_error": worst["error"], "release_gap_nm": s0,
                         "wall_s": time.perf_counter() - start})
            print(f"{rh:5.2f} {safety:7.3f} {worst['dt_omega']:9.3f} {worst['error']:15.3e} {s0:9.2f} "
                  f"{rows[-1]['wall_s']:6.1f}")
    write_results("time_step", rows)


if __name__ == "__main__":
    main()

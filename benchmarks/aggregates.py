"""Aggregate generation speed: tunable PCA + CCA for the thesis size distribution (the thesis
film: ~16,000 aggregates, ~600,000 primary particles) and for fixed sizes N = 128 and 512
(thesis radius table), on the CPU (and the GPU when present).

Kernels are compiled on a small warm-up ensemble in the same grower first, so the times are
growth times; the compile time is reported apart. Target: the thesis film's aggregates in
<= 30 s on 2 CPU cores. Prints a table and writes benchmarks/results/aggregates.json.
The diffusive DLCA row (5000 monomers at volume fraction 0.02 down to 50 clusters; its time
includes compiling, Df fitted over clusters of >= 20) is a different job, listed for scale;
pyfracval is timed when it is installed.

usage: python benchmarks/aggregates.py [--archs cpu gpu] [--thesis-count 16000]
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, run_worker, write_results  # noqa: E402


def cases(thesis_count: int) -> list[tuple[str, dict]]:
    return [("thesis sizes", {"count": thesis_count}),
            ("N = 128", {"count": 1000, "size": {"kind": "monodisperse", "value": 128}}),
            ("N = 512", {"count": 200, "size": {"kind": "monodisperse", "value": 512}})]


def worker(arch: str, thesis_count: int) -> list[dict]:
    from taichi_dem.analysis.aggregates import aggregate_table, fit_fractal
    from taichi_dem.backend import init_backend
    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import make_aggregates, plan
    from taichi_dem.generation.tunable import GrowthParams, grower_for, split_clusters

    backend = init_backend(arch, "f64")
    rows = []
    for name, agg in cases(thesis_count):
        cfg = validate_config({"aggregates": agg}).aggregates
        sizes, clusters, radius, _ = plan(cfg, 1)
        # the pooled grower the ensemble will get (grower_for chooses the same one again below)
        grower = grower_for(len(radius), sum(len(c) for c in clusters), len(sizes))
        warm = validate_config({"aggregates": {**agg, "count": 8}}).aggregates
        w_sizes, _, w_radius, _ = plan(warm, 2)
        t0 = time.perf_counter()
        grower.load(w_radius, [split_clusters(int(n), warm.cluster_size) for n in w_sizes], GrowthParams(seed=2))
        grower.grow()
        grower.touching_pairs(warm.contact_factor)
        compile_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        snap, growth = make_aggregates(cfg, 1)
        wall = time.perf_counter() - t0
        table = aggregate_table(snap)
        rg_a = table["rg"] / table["a"]
        varied = len(np.unique(table["n"])) > 1  # a fit needs more than one size
        df, kf, _ = fit_fractal(table["n"], rg_a) if varied else (float("nan"),) * 3
        law_error = float(np.abs(table["n"] / (cfg.prefactor * rg_a**cfg.fractal_dimension) - 1).max())
        rows.append({"case": name, "method": "tunable", "arch": backend.arch, "precision": "f64",
                     "threads": backend.threads, "aggregates": int(cfg.count), "particles": snap.n,
                     "seconds": wall, "aggregates_per_s": cfg.count / wall, "particles_per_s": snap.n / wall,
                     "compile_s": compile_s, "restarts": int(growth["restarts"].sum()), "df": df, "kf": kf,
                     "law_error_max": law_error,
                     "machine": machine()})
    cfg = validate_config({"aggregates": {"method": "diffusive", "count": 50,
                                          "diffusive": {"particles": 5000, "volume_fraction": 0.02}}}).aggregates
    t0 = time.perf_counter()
    snap, growth = make_aggregates(cfg, 1)
    wall = time.perf_counter() - t0  # includes compiling (one DLCA run per process)
    table = aggregate_table(snap)
    big = table["n"] >= 20
    df, kf, _ = fit_fractal(table["n"][big], table["rg"][big] / table["a"][big]) if big.sum() > 2 else (np.nan,) * 3
    rows.append({"case": "5000 monomers", "method": "diffusive", "arch": backend.arch, "precision": "f64",
                 "threads": backend.threads, "aggregates": int(table["n"].size), "particles": snap.n,
                 "seconds": wall, "aggregates_per_s": table["n"].size / wall, "particles_per_s": snap.n / wall,
                 "compile_s": float("nan"), "restarts": 0, "df": df, "kf": kf, "law_error_max": float("nan"),
                 "sweeps": growth["sweeps"], "machine": machine()})
    return rows


def pyfracval_rows(tries: int = 4) -> list[dict]:
    """pyfracval (FracVAL in Python/numba, one aggregate per call) on N = 128 and 512, lognormal
    radii r_g = 4.47 nm with sigma_g 1.0 and 1.45; the time per successful aggregate."""
    import contextlib
    import io
    import logging
    import tempfile

    from pyfracval.main_runner import run_simulation

    logging.disable(logging.CRITICAL)
    out = tempfile.mkdtemp()
    rows = []
    for n in (128, 512):
        for sigma in (1.0, 1.45):
            t0 = time.perf_counter()
            ok = 0
            for k in range(tries):
                with contextlib.redirect_stdout(io.StringIO()):
                    ok += bool(run_simulation(k, dict(N=n, Df=1.8, kf=1.3, rp_g=4.47, rp_gstd=sigma, tol_ov=1e-4,
                                                      n_subcl_percentage=0.1, ext_case=0), out, seed=k + 10)[0])
            wall = time.perf_counter() - t0
            rows.append({"case": f"N = {n}", "method": "pyfracval", "arch": "cpu", "precision": "f64", "threads": 1,
                         "aggregates": ok, "particles": ok * n, "seconds": wall,
                         "aggregates_per_s": ok / wall, "tries": tries, "successes": ok, "sigma_g": sigma,
                         "machine": machine()})
    logging.disable(logging.NOTSET)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archs", nargs="+", default=["cpu", "gpu"])
    parser.add_argument("--thesis-count", type=int, default=16000)
    parser.add_argument("--worker", metavar="ARCH", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.thesis_count)))
        return
    rows = []
    for arch in args.archs:
        rows += run_worker(__file__, [arch, "--thesis-count", str(args.thesis_count)], arch)
    print(f"# aggregate generation, seed 1; {machine()}")
    print(f"{'case':>13} {'method':>9} {'arch':>5} {'aggregates':>10} {'particles':>9} {'s':>7} {'agg/s':>8} "
          f"{'particles/s':>11} {'compile s':>9} {'restarts':>8} {'Df':>6} {'kf':>6} {'law err':>8}")
    for r in rows:
        print(f"{r['case']:>13} {r['method']:>9} {r['arch']:>5} {r['aggregates']:>10} {r['particles']:>9} "
              f"{r['seconds']:>7.2f} {r['aggregates_per_s']:>8.0f} {r['particles_per_s']:>11.0f} "
              f"{r['compile_s']:>9.2f} {r['restarts']:>8} {r['df']:>6.3f} {r['kf']:>6.3f} {r['law_error_max']:>8.1e}")
    if importlib.util.find_spec("pyfracval") is None:
        print(f"{'(all)':>13} {'pyfracval':>9}   n/a  (not installed)")
    else:
        for row in pyfracval_rows():
            rows.append(row)
            print(f"{row['case']:>13} {'pyfracval':>9} {'cpu':>5} {row['aggregates']:>10} {row['particles']:>9} "
                  f"{row['seconds']:>7.2f} {row['aggregates_per_s']:>8.2f}   (1 thread; {row['successes']}/"
                  f"{row['tries']} tries succeeded, lognormal sigma_g {row['sigma_g']})")
    write_results("aggregates", rows)


if __name__ == "__main__":
    main()

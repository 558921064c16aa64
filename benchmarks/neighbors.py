"""Neighbour-list rebuild time: N = 1e4, 1e5, 1e6 random polydisperse particles at the packing of
a compacted film, f64 and f32, on the CPU (and the GPU when one is present).

Particles: radii lognormal (r_g = 4.47 nm, sigma_g = 1.45, clipped to 1.5-11.5 nm, the thesis
sizes), centres uniform in a box 2000 nm wide (scaled with N) at solid fraction 0.35 (overlaps
allowed); reach 1.1 nm, skin 0.5 nm. A rebuild is the whole `NeighborList.build` (binning, sort,
pair search, canonical ordering); the first build, which compiles or loads the kernels, is
reported apart. cKDTree (scipy, one thread, fixed radius 2 r_max + margin then filtered) on the
same set (float64) is the reference: the table gives the time and the difference in pair count
(f32 loses or gains the few pairs whose distance is within rounding of the cutoff). Target: a 1e6-particle rebuild in <= 0.3 s on 2 CPU cores.

Each (arch, precision) runs in its own process (Taichi starts once per process). Prints a table
and writes benchmarks/results/neighbors.json.

usage: python benchmarks/neighbors.py [--sizes 1e4 1e5 1e6] [--repeats 5] [--archs cpu gpu]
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

SOLID_FRACTION = 0.35
REACH, SKIN = 1.1, 0.5


def particle_set(n: int, seed: int = 1):
    """Positions and radii (nm) and the box of a random set at the compacted-film packing."""
    rng = np.random.default_rng(seed)
    radius = np.clip(4.47 * np.exp(np.log(1.45) * rng.standard_normal(n)), 1.5, 11.5)
    volume = (4.0 / 3.0 * np.pi * radius**3).sum() / SOLID_FRACTION
    width = 2000.0 * np.sqrt(n / 1e6)
    box = np.array([width, width, volume / width**2])
    return rng.uniform(0.0, 1.0, (n, 3)) * box, radius, box


def worker(arch: str, precision: str, sizes: list[int], repeats: int) -> list[dict]:
    from taichi_dem.backend import init_backend
    from taichi_dem.neighbors import NeighborList
    from taichi_dem.snapshot import Snapshot
    from taichi_dem.state import ParticleState

    backend = init_backend(arch, precision)
    import taichi as ti

    rows = []
    for n in sizes:
        pos, radius, box = particle_set(n)
        state = ParticleState.from_snapshot(Snapshot(pos=pos * 1e-9, radius=radius * 1e-9, box=box * 1e-9))
        nlist = NeighborList.for_state(state, REACH, SKIN, pairs_per_particle=4.0)
        t0 = time.perf_counter()
        nlist.build(state)
        ti.sync()
        first = time.perf_counter() - t0
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            pairs = nlist.build(state)
            ti.sync()
            times.append(time.perf_counter() - t0)
        rows.append({"n": n, "arch": backend.arch, "precision": precision, "threads": backend.threads,
                     "pairs": pairs, "rebuild_s": float(np.median(times)), "rebuild_min_s": float(min(times)),
                     "first_build_s": first, "machine": machine()})
    return rows


def ckdtree_seconds(n: int) -> tuple[float, int]:
    from scipy.spatial import cKDTree

    pos, radius, box = particle_set(n)
    t0 = time.perf_counter()
    cut = 2 * radius.max() + REACH + SKIN
    z = pos[:, 2] - pos[:, 2].min()
    tree = cKDTree(np.column_stack([pos[:, :2], z]), boxsize=[box[0], box[1], z.max() + 3 * cut])
    pairs = tree.query_pairs(cut, output_type="ndarray")
    d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
    d[:, :2] -= box[:2] * np.round(d[:, :2] / box[:2])
    keep = np.einsum("ij,ij->i", d, d) < (radius[pairs[:, 0]] + radius[pairs[:, 1]] + REACH + SKIN) ** 2
    return time.perf_counter() - t0, int(keep.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", type=float, default=[1e4, 1e5, 1e6])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--archs", nargs="+", default=["cpu", "gpu"])
    parser.add_argument("--precisions", nargs="+", default=["f64", "f32"])
    parser.add_argument("--worker", nargs=2, metavar=("ARCH", "PRECISION"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes]
    if args.worker:
        print(json.dumps(worker(args.worker[0], args.worker[1], sizes, args.repeats)))
        return
    rows = []
    for arch in args.archs:
        for precision in args.precisions:
            rows += run_worker(__file__, [arch, precision, "--repeats", str(args.repeats), "--sizes",
                                          *map(str, sizes)], f"{arch} {precision}")
    reference = {n: ckdtree_seconds(n) for n in sizes}
    for row in rows:
        row["ckdtree_s"], ckd_pairs = reference[row["n"]]
        row["pairs_minus_ckdtree"] = row["pairs"] - ckd_pairs  # f32: pairs at the cutoff round either way
    header = f"{'N':>9} {'arch':>6} {'prec':>4} {'pairs':>10} {'rebuild s':>10} {'min s':>8} {'first s':>8} " \
             f"{'cKDTree s':>10} {'vs f64 ref':>10}"
    print(f"# neighbour rebuild, solid fraction {SOLID_FRACTION}, reach {REACH} nm, skin {SKIN} nm; {machine()}")
    print(header)
    for r in rows:
        print(f"{r['n']:>9} {r['arch']:>6} {r['precision']:>4} {r['pairs']:>10} {r['rebuild_s']:>10.4f} "
              f"{r['rebuild_min_s']:>8.4f} {r['first_build_s']:>8.3f} {r['ckdtree_s']:>10.3f} "
              f"{r['pairs_minus_ckdtree']:>+10d}")
    write_results("neighbors", rows)


if __name__ == "__main__":
    main()

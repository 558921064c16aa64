"""A replica run end to end (`taichi-dem run` with run.replicas = R; README, "Replicas") against
the R runs of its replicas' configs one after the other, in one process with the kernels compiled
before either is timed: the wall time of the whole run and of its DEM stages (relax and compaction,
stepped together in the replica run), and whether every replica's folder holds what its run alone
writes. The config: films of `--aggregates` aggregates of 2.5 nm particles (one radius: one model
and time step for all) in a 300 nm box, relaxed, pressed to 0.3 MPa, analysed. Prints a table and
writes benchmarks/results/run_replicas.json.

usage: python benchmarks/run_replicas.py [--replicas 2 4 8] [--aggregates 4] [--arch cpu] [--precision f64]
"""
from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE))
from common import machine, replica_rows, write_results  # noqa: E402

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]  # benchmarks/analysis.py hides `analysis`

CONFIG = {
    "run": {"name": "replicas", "seed": 1, "stages": ["aggregates", "film", "relax", "compaction", "analysis"]},
    "film": {"width": ["300 nm", "300 nm"], "porosity_samples": 2000},
    "dem": {"time_step_safety": 0.08, "perturbation": 1e-4},
    "relax": {"background_damping": "200 1/ns", "kinetic_energy": "1e-23 J", "max_time": "1 ns", "record_every": 250},
    "compaction": {"pressures": ["0.3 MPa"], "plate_speed": "20 m/s", "hold_time": "0.5 ns", "record_every": 500,
                   "relax": {"background_damping": "200 1/ns", "max_time": "1 ns", "record_every": 500}},
    "analysis": {"grid_spacing": "1 nm", "pore_sizes": False},
}
DEM = ("relax", "compaction")
COMPARED = ("state_relax.npz", "state_compaction.npz", "relax.csv", "compaction.csv", "broken_bridges.csv")


def _stage_walls(folder: Path) -> dict[str, float]:
    """A run folder's stage wall times (s; a joint stage's share in a replica's folder)."""
    return {s["name"]: s["wall_s"] for s in json.loads((folder / "manifest.json").read_text())["stages"]}


def _same(a: Path, b: Path) -> bool:
    """Two run folders: the same DEM states (positions, velocities) and CSVs."""
    import numpy as np

    from taichi_dem.snapshot import load_snapshot

    for name in COMPARED:
        if name.endswith(".npz"):
            x, y = load_snapshot(a / name), load_snapshot(b / name)
            if not (np.array_equal(x.pos, y.pos) and np.array_equal(x.vel, y.vel)):
                return False
        elif (a / name).read_bytes() != (b / name).read_bytes():
            return False
    return True


def config(replicas: int, aggregates: int, arch: str, precision: str):
    """The benchmark's config of `replicas` replicas."""
    from taichi_dem.config import validate_config

    return validate_config({**CONFIG, "run": {**CONFIG["run"], "replicas": replicas},
                            "aggregates": {"count": aggregates, "radius": {"kind": "monodisperse", "value": "2.5 nm"}},
                            "backend": {"arch": arch, "precision": precision}})


def worker(arch: str, precision: str, count: int, aggregates: int) -> list[dict]:
    from taichi_dem.config import replica_configs
    from taichi_dem.snapshot import load_snapshot
    from taichi_dem.stages import run

    cfg = config(count, aggregates, arch, precision)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        run(config(2, aggregates, arch, precision), out / "warm")  # compiles what both ways use
        t0 = time.perf_counter()
        alone = [run(c, out / f"alone_{r}") for r, c in enumerate(replica_configs(cfg))]
        t1 = time.perf_counter()
        together = run(cfg, out / "together")
        t2 = time.perf_counter()
        walls, joint = [_stage_walls(f) for f in alone], _stage_walls(together)
        particles = sum(load_snapshot(f / "state_film.npz").n for f in alone)
        same = all(_same(together / f"replica_{r}", f) for r, f in enumerate(alone))
    return [{"arch": arch, "precision": precision, "replicas": count, "aggregates": aggregates, "particles": particles,
             "alone_s": t1 - t0, "together_s": t2 - t1, "speedup": (t1 - t0) / (t2 - t1),
             **{f"{s}_alone_s": sum(w[s] for w in walls) for s in DEM}, **{f"{s}_together_s": joint[s] for s in DEM},
             "same_as_alone": same, "machine": machine()}]


def main() -> None:
    ran = replica_rows(__file__, __doc__, worker, [2, 4, 8], 4)
    if ran is None:
        return
    args, rows = ran
    print(f"# taichi-dem run with run.replicas = R against its R replicas run one after the other; {args.arch} "
          f"{args.precision}; {machine()}")
    print(f"{'R':>3} {'particles':>9} {'alone s':>8} {'together s':>10} {'speed-up':>8} {'relax s':>13} "
          f"{'compaction s':>13} {'same':>5}")
    for r in rows:
        print(f"{r['replicas']:>3} {r['particles']:>9} {r['alone_s']:>8.1f} {r['together_s']:>10.1f} "
              f"{r['speedup']:>8.2f} {r['relax_alone_s']:>6.1f}/{r['relax_together_s']:<6.1f} "
              f"{r['compaction_alone_s']:>6.1f}/{r['compaction_together_s']:<6.1f} {str(r['same_as_alone']):>5}")
    print("(relax s, compaction s: the stage's wall time, the R runs alone / the replica run)")
    write_results("run_replicas", rows)


if __name__ == "__main__":
    main()

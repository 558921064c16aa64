"""DEM throughput: particle-steps per second on a 20,000-particle bonded film
(`../shared/peers/make_film.py 400 50 60`, radii scaled to a 4.5 nm mean), for f64, f32 and
mixed: the full model with the film's sinter bridges ("bridges", the production mode), the full
non-bonded model without them ("full") and with each term switched off in turn (the cost of
each term), with a profile of the bridges and full models (force kernels, integration, neighbour
rebuilds, Python between launches). LAMMPS (`lammps_bpm_bench.py`: bpm/rotational bonds +
granular pair + walls, one core) runs on the same film in the same script as the reference.
Target: >= 3x LAMMPS on 2 CPU cores with bridges.

Small scenes (`--parts small`): the LIGGGHTS-NANO example aggregate (configs/liggghts_nano_aggregate.toml,
31 particles, the plate coming down at 0.5 m/s) and bonded films of 100-3,000 particles, each with
every step asked for in one launch (`taichi_dem.fused`) and with one step per launch: us per step,
particle-steps/s, and the set-up of the aggregate's scene in a fresh process with a warm kernel
cache (the second of two processes). LIGGGHTS-NANO's own time per step on one core (481,000 steps
in about 6 s, 11.4 us per step as measured by the issue's author: it is not installed here) is the
reference; the crossover sets `fused.MAX_PARTICLES`.

Replicas (`--parts replicas`): R copies of the aggregate's scene (positions perturbed by 1e-9 of
the radii, a seed each) stepped together in one simulation (`dem.Simulation`'s `replicas`),
all steps in one launch and one step per launch, against the scene alone: us per replica-step
(with `--archs cpu gpu` on a GPU machine: where replicas fill a GPU).

Prints tables and writes benchmarks/results/dem.json (the film), dem_small.json (small scenes) and
dem_replicas.json (replicas).
Accuracy against plate speed and time step: benchmarks/compaction.py.

usage: python benchmarks/dem.py [--parts film small replicas] [--archs cpu gpu] [--precisions f64 f32 mixed]
                                [--steps 400] [--peers DIR] [--lammps-python PYTHON]
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS_DIR, machine, run_worker, thesis_film, write_results  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SCALE_NM = 4.5  # make_film radii have mean 1
LIGGGHTS_NANO_US_PER_STEP = 11.4  # the example on one core: 481,000 steps in about 6 s (issue 23)
SMALL_FILMS = [100, 300, 1000, 3000]
REPLICAS = [1, 4, 16, 64, 256, 1024]
VARIANTS = ["bridges", "full", "-capillary", "-solvation", "-damping", "-tangential", "-rolling", "+van_der_waals"]


def make_film(peers: Path) -> Path:
    """The reference film (cached next to the results)."""
    path = RESULTS_DIR / "film20k.npz"
    if not path.exists():
        RESULTS_DIR.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, str(peers / "make_film.py"), "400", "50", "60", str(path)], check=True)
    return path


def film_snapshot(path: str | Path):
    """The reference film as a state: radii scaled to SCALE_NM, bridges of the usual radius."""
    from taichi_dem.physics.sinter_bridge import bridge_radius
    from taichi_dem.snapshot import Snapshot

    film = np.load(path)
    radius = film["radius"] * SCALE_NM * 1e-9
    bonds = np.sort(film["bonds"], axis=1)
    return Snapshot(pos=film["pos"] * SCALE_NM * 1e-9, radius=radius, box=film["box"] * SCALE_NM * 1e-9,
                    bonds=bonds, bond_r=bridge_radius(radius[bonds[:, 0]], radius[bonds[:, 1]]))


def lammps(python: str, peers: Path, film: Path, steps: int) -> dict | None:
    """atom-steps/s of the LAMMPS reference, or None (with the reason printed) when it cannot run."""
    try:
        proc = subprocess.run([python, str(peers / "lammps_bpm_bench.py"), str(film), str(steps)],
                              capture_output=True, text=True)
    except OSError as exc:
        print(f"# LAMMPS: not run ({exc}); install it with `pip install lammps mpich` and pass --lammps-python")
        return None
    found = re.search(r"atom_steps_per_s=([0-9.e+]+)", proc.stdout)
    if proc.returncode != 0 or not found:
        print(f"# LAMMPS: not run ({(proc.stderr.strip().splitlines() or ['no output'])[-1]}); "
              "install it with `pip install lammps mpich` and pass --lammps-python")
        return None
    return {"code": "LAMMPS " + proc.stdout.split()[1], "model": "bpm/rotational + granular hertz/material, walls",
            "threads": 1, "steps": steps, "particle_steps_per_s": float(found.group(1)), "machine": machine()}


def _timed(fn, repeat: int, rounds: int = 7, clock=time.perf_counter) -> float:
    """Seconds per call of fn: the best of `rounds` rounds of `repeat` calls (these shared machines
    are noisy; the minimum is the reproducible figure); `clock` time.process_time for CPU time."""
    import taichi as ti

    fn()
    ti.sync()
    best = float("inf")
    for _ in range(rounds):
        t0 = clock()
        for _ in range(repeat):
            fn()
        ti.sync()
        best = min(best, (clock() - t0) / repeat)
    return best


def worker(arch: str, precision: str, film_path: str, steps: int) -> list[dict]:
    from taichi_dem.backend import init_backend
    from taichi_dem.config import ContactSection, DemSection, SinterBridgeSection
    from taichi_dem.dem import Simulation, dem_state
    from taichi_dem.model import ContactModel
    from taichi_dem.physics.sinter_bridge import BridgeModel
    from taichi_dem.state import BondTable
    from taichi_dem.time_step import bond_geometry, time_step_for

    backend = init_backend(arch, precision)
    snap = film_snapshot(film_path)
    radii = snap.radius * 1e9
    material = BridgeModel.from_config(SinterBridgeSection())
    rows = []
    for variant in VARIANTS:
        switch = {} if variant in ("full", "bridges") else {variant[1:]: variant[0] == "+"}
        model = ContactModel.from_config(ContactSection(**switch), radii)
        bridged = variant == "bridges"
        step = time_step_for(model, radii, DemSection(), material if bridged else None,
                             bond_geometry(snap) if bridged else None)
        t0 = time.perf_counter()
        sim = Simulation(dem_state(snap, model), model, step.dt, mode="bridges" if bridged else "single",
                         bonds=BondTable.from_snapshot(snap) if bridged else None, bridges=material)
        sim.run(10)  # compiles everything a step uses
        setup = time.perf_counter() - t0
        t0 = time.perf_counter()
        sim.run(steps)
        wall = time.perf_counter() - t0
        row = {"arch": backend.arch, "precision": precision, "threads": backend.threads, "variant": variant,
               "terms": model.enabled(), "particles": snap.n, "steps": steps, "pairs": sim.nlist.n_pairs,
               "rebuilds": sim.rebuilds, "dt_s": step.dt * 1e-12, "setup_s": setup, "wall_s": wall,
               "bridges": sim.bonds.n, "broken_bridges": sim.broken_bridges(),
               "particle_steps_per_s": snap.n * steps / wall, "machine": machine()}
        if variant in ("full", "bridges"):
            row["profile_ms_per_step"] = _profile(sim, wall / steps)
        if variant == "bridges":
            row["force_kernels_ms"] = 1e3 * _timed(lambda: (sim.pair_kernel(), sim.gather_kernel(kick=False)), 10)
        if variant == "full":
            full_sim = sim
        rows.append(row)
    for row, ms in zip(rows[1:], _force_kernel_ms(full_sim)):
        row["force_kernels_ms"] = ms
    return rows


def small_worker(arch: str, precision: str) -> list[dict]:
    """Rows of the small scenes: the aggregate's set-up (this process's), then us per step of the
    aggregate and of each small film with all steps in one launch ("fused") and one per launch."""
    t0 = time.perf_counter()
    from taichi_dem import fused
    from taichi_dem.backend import init_backend
    from taichi_dem.config import ContactSection, DemSection, SinterBridgeSection, load_config
    from taichi_dem.dem import Simulation, dem_state, simulation_for
    from taichi_dem.inputs import load_input
    from taichi_dem.model import ContactModel
    from taichi_dem.physics.sinter_bridge import BridgeModel
    from taichi_dem.physics.walls import Plate
    from taichi_dem.state import BondTable
    from taichi_dem.time_step import bond_geometry, time_step_for
    from taichi_dem.units import Dim, to_kernel

    backend = init_backend(arch, precision)
    startup = time.perf_counter() - t0
    cfg = load_config(ROOT / "configs" / "liggghts_nano_aggregate.toml")
    snap = load_input(cfg)
    plate = (to_kernel(cfg.compaction.plate_start, Dim.LENGTH), -to_kernel(cfg.compaction.plate_speed, Dim.VELOCITY))

    def aggregate(k):
        sim = simulation_for(snap, cfg.model_copy(update={"dem": cfg.dem.model_copy(update={"steps_per_launch": k})}),
                             plate=Plate(*plate))[0]
        sim.run(10)
        return sim

    def film(snap):
        radii = snap.radius * 1e9
        material = BridgeModel.from_config(SinterBridgeSection())
        model = ContactModel.from_config(ContactSection(), radii)
        dt = time_step_for(model, radii, DemSection(), material, bond_geometry(snap)).dt
        return lambda k: Simulation(dem_state(snap, model), model, dt, mode="bridges", bonds=BondTable.from_snapshot(snap),
                                    bridges=material, steps_per_launch=k)

    t0 = time.perf_counter()
    aggregate("auto")
    setup = time.perf_counter() - t0
    rows = []
    for scene, make, n in [("liggghts_nano_aggregate", aggregate, snap.n)] + \
            [(f"film {size}", film(s), s.n) for size in SMALL_FILMS for s in [thesis_film(size)]]:
        for label, k in (("fused", max(2, fused.PARTICLE_STEPS // n)), ("one per launch", 1)):
            sim = make(k)
            sim.run(10)
            steps = max(200, min(20_000, 2_000_000 // n)) // (1 if k > 1 else 4)
            wall = _timed(lambda: sim.run(steps), 1, 3) / steps
            rows.append({"arch": backend.arch, "precision": precision, "threads": backend.threads, "scene": scene,
                         "particles": n, "steps_per_launch": k, "path": label, "us_per_step": 1e6 * wall,
                         "particle_steps_per_s": n / wall, "machine": machine()})
    rows[0].update(setup_s=setup, startup_s=startup, liggghts_nano_us_per_step=LIGGGHTS_NANO_US_PER_STEP)
    return rows


def replicas_worker(arch: str, precision: str) -> list[dict]:
    """Rows of the replicas: us per replica-step of R perturbed copies of the aggregate's scene,
    each plate coming down at 0.5 m/s, all steps in one launch where the rule fuses them
    ("auto") and one per launch."""
    from taichi_dem.backend import init_backend
    from taichi_dem.config import load_config
    from taichi_dem.dem import perturbed, simulation_for
    from taichi_dem.inputs import load_input
    from taichi_dem.physics.walls import Plate
    from taichi_dem.units import Dim, to_kernel

    backend = init_backend(arch, precision)
    cfg = load_config(ROOT / "configs" / "liggghts_nano_aggregate.toml")
    snap = load_input(cfg)
    plate = (to_kernel(cfg.compaction.plate_start, Dim.LENGTH), -to_kernel(cfg.compaction.plate_speed, Dim.VELOCITY))
    rows = []
    for r in REPLICAS:
        snaps = [perturbed(snap, 1e-9, seed) for seed in range(1, r + 1)]
        for k in ("auto", 1):
            config = cfg.model_copy(update={"dem": cfg.dem.model_copy(update={"steps_per_launch": k})})
            t0 = time.perf_counter()
            sim = simulation_for(snaps if r > 1 else snaps[0], config, plate=[Plate(*plate) for _ in range(r)])[0]
            sim.run(10)
            setup = time.perf_counter() - t0
            steps = max(100, min(20_000, 1_000_000 // (r * snap.n))) // (1 if sim.steps_per_launch > 1 else 4)
            wall = _timed(lambda: sim.run(steps), 1, 3) / steps
            rows.append({"arch": backend.arch, "precision": precision, "threads": backend.threads, "replicas": r,
                         "particles": r * snap.n, "asked": k, "steps_per_launch": sim.steps_per_launch,
                         "setup_s": setup,
                         "us_per_step": 1e6 * wall, "us_per_replica_step": 1e6 * wall / r,
                         "particle_steps_per_s": r * snap.n / wall, "machine": machine()})
    return rows


def _force_kernel_ms(sim) -> list[float]:
    """ms per step of the force kernels (pairs, gather with walls) of each variant's terms on one
    configuration, timed round-robin (best of several rounds): the work of each term, whatever
    the dynamics of the variants did."""
    from taichi_dem.model import TERM_NAMES

    terms = sim.model.terms
    masks = []
    for variant in VARIANTS[1:]:
        bit = TERM_NAMES.get(variant[1:], 0)
        masks.append(terms if variant == "full" else (terms & ~bit if variant[0] == "-" else terms | bit))

    def launch(mask):
        sim.pair_kernel(mask)
        sim.gather_kernel(kick=False, terms=mask)

    best = [float("inf")] * len(masks)
    for _ in range(7):
        for k, mask in enumerate(masks):
            best[k] = min(best[k], _timed(lambda: launch(mask), 10, 1))
    return [1e3 * b for b in best]


def _kernel_timings(sim) -> dict:
    """Seconds of each part of the step's launch (`Simulation.launch_step`) on the current
    configuration, evaluated with dt = 0 (nothing moves), each part launched alone, less the
    time of an empty launch (which the step pays once)."""
    n = sim.state.n

    def part(pairs: int, gather: int, drift: int) -> float:
        return _timed(lambda: sim.launch_step(pairs, gather, drift, 0.0), 20)
    empty = part(0, 0, 0)
    return {"pair_forces": part(sim.nlist.n_pairs, 0, 0) - empty, "gather_and_kick": part(0, n, 0) - empty,
            "kick_drift": part(0, 0, n) - empty}


def _profile(sim, step_s: float) -> dict:
    """Milliseconds per step in each part of the full-model step, measured kernel by kernel."""
    steps_before, rebuilds_before = sim.steps, sim.rebuilds
    parts = {k: 1e3 * v for k, v in _kernel_timings(sim).items()}
    rebuild = _timed(sim.rebuild, 5, 3)
    per_step_rebuilds = (rebuilds_before - 1) / max(steps_before, 1)
    parts["neighbor_rebuild"] = 1e3 * rebuild * per_step_rebuilds
    parts["python_and_launch_overhead"] = 1e3 * step_s - sum(parts.values())
    parts["rebuild_ms_each"] = 1e3 * rebuild
    parts["steps_per_rebuild"] = 1.0 / max(per_step_rebuilds, 1e-12)
    return parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--archs", nargs="+", default=["cpu", "gpu"])
    parser.add_argument("--precisions", nargs="+", default=["f64", "f32", "mixed"])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--peers", type=Path, default=ROOT.parent / "shared" / "peers")
    parser.add_argument("--lammps-python", default=sys.executable)
    parser.add_argument("--parts", nargs="+", default=["film", "small"], choices=["film", "small", "replicas"])
    parser.add_argument("--worker", nargs=4, metavar=("ARCH", "PRECISION", "FILM", "STEPS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        arch, precision, film, steps = args.worker
        rows = small_worker(arch, precision) if film == "small" else replicas_worker(arch, precision) \
            if film == "replicas" else worker(arch, precision, film, int(steps))
        print(json.dumps(rows))
        return
    if "small" in args.parts:
        small(args.archs, args.precisions)
    if "replicas" in args.parts:
        replicas(args.archs, args.precisions)
    if "film" in args.parts:
        film_part(args)


def warm_rows(part: str, archs: list[str], precisions: list[str]) -> list[dict]:
    """The rows of a part's worker per arch and precision, each from a second process (a warm
    kernel cache)."""
    rows = []
    for arch in archs:
        for precision in precisions:
            run_worker(__file__, [arch, precision, part, "0"], f"{arch} {precision} (warming the cache)")
            rows += run_worker(__file__, [arch, precision, part, "0"], f"{arch} {precision}")
    return rows


def small(archs: list[str], precisions: list[str]) -> None:
    """The small scenes per arch and precision (`warm_rows`)."""
    rows = warm_rows("small", archs, precisions)
    print(f"# small scenes: us per step, every step asked for in one launch (fused) or one per launch; {machine()}")
    print(f"# LIGGGHTS-NANO, the aggregate on one core: {LIGGGHTS_NANO_US_PER_STEP:.1f} us per step (issue 23)")
    print(f"{'arch':>6} {'precision':>9} {'scene':>24} {'particles':>9} {'fused us':>9} {'1/launch us':>11} "
          f"{'gain':>6} {'fused p-steps/s':>15}")
    for fast, slow in zip(rows[::2], rows[1::2]):
        print(f"{fast['arch']:>6} {fast['precision']:>9} {fast['scene']:>24} {fast['particles']:>9} "
              f"{fast['us_per_step']:>9.1f} {slow['us_per_step']:>11.1f} {slow['us_per_step'] / fast['us_per_step']:>6.1f} "
              f"{fast['particle_steps_per_s']:>15.3e}")
    for r in rows:
        if "setup_s" in r:
            print(f"# {r['arch']} {r['precision']}: the aggregate's set-up {r['setup_s']:.2f} s with a warm cache (after "
                  f"{r['startup_s']:.1f} s of imports and Taichi start); fused "
                  f"{r['us_per_step'] / r['liggghts_nano_us_per_step']:.2f}x LIGGGHTS-NANO's time per step")
    write_results("dem_small", rows)


def replicas(archs: list[str], precisions: list[str]) -> None:
    """The replicas per arch and precision (`warm_rows`); the set-up column is the simulation's,
    after the process's first (which parses the kernels)."""
    rows = warm_rows("replicas", archs, precisions)
    print(f"# replicas of the LIGGGHTS-NANO aggregate (31 particles) in one simulation; {machine()}")
    print(f"{'arch':>6} {'precision':>9} {'replicas':>8} {'particles':>9} {'steps/launch':>14} {'us/step':>9} "
          f"{'us/replica-step':>15} {'x alone':>7} {'p-steps/s':>10} {'setup s':>7}")
    for r in rows:
        alone = next(x for x in rows if x["arch"] == r["arch"] and x["precision"] == r["precision"]
                     and x["replicas"] == 1 and x["steps_per_launch"] > 1)
        launch = f"{r['asked']}: {r['steps_per_launch']}"
        print(f"{r['arch']:>6} {r['precision']:>9} {r['replicas']:>8} {r['particles']:>9} {launch:>14} "
              f"{r['us_per_step']:>9.1f} {r['us_per_replica_step']:>15.2f} "
              f"{alone['us_per_replica_step'] / r['us_per_replica_step']:>7.2f} {r['particle_steps_per_s']:>10.3e} "
              f"{r['setup_s']:>7.1f}")
    write_results("dem_replicas", rows)


def film_part(args) -> None:
    """The 20,000-particle film per arch and precision, with LAMMPS beside it."""
    film = make_film(args.peers)
    before = lammps(args.lammps_python, args.peers, film, args.steps)
    rows = []
    for arch in args.archs:
        for precision in args.precisions:
            rows += run_worker(__file__, [arch, precision, str(film), str(args.steps)], f"{arch} {precision}")
    # the host is shared: LAMMPS before and after the workers, its faster run the reference
    after = lammps(args.lammps_python, args.peers, film, args.steps) if before else None
    reference = max([r for r in (before, after) if r], key=lambda r: r["particle_steps_per_s"], default=None)
    if reference:
        reference["runs_particle_steps_per_s"] = [r["particle_steps_per_s"] for r in (before, after) if r]
    _print(rows, reference)
    write_results("dem", rows + ([reference] if reference else []))


def _print(rows: list[dict], reference: dict | None) -> None:
    lam = reference["particle_steps_per_s"] if reference else float("nan")
    print(f"# DEM, 20,000-particle bonded film (make_film 400 50 60, mean radius {SCALE_NM} nm); {machine()}")
    if reference:
        print(f"# reference: {reference['code']} ({reference['model']}), 1 core: {lam:.3e} particle-steps/s (the "
              f"faster of {', '.join(f'{v:.3e}' for v in reference['runs_particle_steps_per_s'])}, before and after)")
    print(f"{'arch':>6} {'precision':>9} {'variant':>15} {'particle-steps/s':>16} {'x LAMMPS':>9} "
          f"{'force ms':>8} {'cost of term':>12} {'rebuilds':>8} {'setup s':>8}")
    for r in rows:
        full = next(x for x in rows if x["arch"] == r["arch"] and x["precision"] == r["precision"]
                    and x["variant"] == "full")
        if r["variant"] == "bridges":
            full = r
        # share of the full model's step time a term's force work costs (switched off) or adds
        # (switched on), from the force kernels on one configuration (the dynamics differ per variant)
        step_ms = 1e3 * full["wall_s"] / full["steps"]
        cost = "" if r["variant"] in ("full", "bridges") else \
            f"{(full['force_kernels_ms'] - r['force_kernels_ms']) / step_ms * (1 if r['variant'][0] == '-' else -1):+.1%}"
        print(f"{r['arch']:>6} {r['precision']:>9} {r['variant']:>15} {r['particle_steps_per_s']:>16.3e} "
              f"{r['particle_steps_per_s'] / lam:>9.2f} {r['force_kernels_ms']:>8.3f} {cost:>12} {r['rebuilds']:>8} "
              f"{r['setup_s']:>8.1f}")
    for r in rows:
        if "profile_ms_per_step" in r:
            p = r["profile_ms_per_step"]
            print(f"# profile {r['arch']} {r['precision']} (ms/step): " + ", ".join(
                f"{k} {v:.3f}" for k, v in p.items() if k not in ("rebuild_ms_each", "steps_per_rebuild")) +
                f"; a rebuild takes {p['rebuild_ms_each']:.2f} ms, every {p['steps_per_rebuild']:.0f} steps")


if __name__ == "__main__":
    main()

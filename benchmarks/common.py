"""Shared benchmark helpers: the machine line, per-backend worker processes, the JSON file."""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

RESULTS_DIR = Path(__file__).resolve().parent / "results"
PARTICLES_PER_AGGREGATE = 41.5  # the thesis sizes' mean
WIDTH_600K = 2000.0  # nm: the thesis film's box


def machine() -> str:
    """CPU model and core count (each benchmark row carries it)."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def run_worker(script: str, args: list[str], label: str) -> list[dict]:
    """Run `script --worker ARGS` in its own process (Taichi starts once per process) and return
    the JSON rows it prints last; a backend that cannot start is reported and skipped."""
    proc = subprocess.run([sys.executable, script, "--worker", *args], capture_output=True, text=True)
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines() or ["no output"]
        print(f"# {label}: skipped ({lines[-1]})")
        return []
    return json.loads(proc.stdout.strip().splitlines()[-1])


def replica_rows(script: str, doc: str, worker, replicas: list[int], aggregates: int
                 ) -> tuple[argparse.Namespace, list[dict]] | None:
    """The command line of a benchmark of R films as replicas (`--replicas R ...`, `--aggregates`,
    `--precision`, `--arch`): in its worker process (`--worker`) print `worker(arch, precision, R,
    aggregates)`'s rows and return None; else run one worker process per R (`run_worker`) and
    return the arguments and all rows."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--replicas", nargs="+", type=int, default=replicas)
    parser.add_argument("--aggregates", type=int, default=aggregates)
    parser.add_argument("--precision", default="f64")
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        arch, precision, count, films = args.worker
        print(json.dumps(worker(arch, precision, int(count), int(films))))
        return None
    rows = []
    for count in args.replicas:
        rows += run_worker(script, [args.arch, args.precision, str(count), str(args.aggregates)], f"R = {count}")
    return args, rows


def write_results(name: str, rows: list[dict]) -> Path:
    """benchmarks/results/<name>.json"""
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    path.write_text(json.dumps(rows, indent=2) + "\n")
    print(f"# written {path}")
    return path


def thesis_film(particles: int, seed: int = 1):
    """A bonded film of about `particles` thesis-size particles, ballistically deposited into a box
    whose area scales with the count (the thesis film's 2000 nm for 600,000), as a Snapshot."""
    import numpy as np

    from taichi_dem.config import validate_config
    from taichi_dem.generation.aggregates import make_aggregates
    from taichi_dem.generation.deposition import film_of_aggregates

    count = max(2, int(round(particles / PARTICLES_PER_AGGREGATE)))
    cfg = validate_config({"aggregates": {"count": count}}).aggregates
    snap, _ = make_aggregates(cfg, seed)
    width = max(WIDTH_600K * np.sqrt(particles / 600_000), 300.0)  # wider than the largest aggregate
    return film_of_aggregates(snap, (width, width), cfg.placement_factor, seed, 0.99)[0]

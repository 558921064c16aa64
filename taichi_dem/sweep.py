"""Studies as sweeps over config keys and seeds, run on Dask (docs/sweeps.md; `taichi-dem sweep`).

A sweep file names a base config, fixed overrides (`[set]`), the axes (`[axes]`: a config key and
its list of values) combined as a product or zipped, and the seeds. `load_sweep` expands it into
points and validates each point's config before any work: an unknown key refuses the whole sweep;
a value the config refuses fails only its point. `run_sweep` submits every point not finished yet
as a Dask task (a `LocalCluster` of single-point worker processes by default, or an existing
scheduler); each point is an ordinary run folder `DIR/points/<key>/` with its own manifest, run by
`taichi_dem.stages.run` in the worker process (one Taichi runtime per worker process; a point that
needs another backend than the worker already runs goes to a fresh `taichi-dem run` process).
A failed point is recorded with its error and the others go on; `resume` skips finished points
and continues interrupted ones from their checkpoints. The table and plots: `taichi_dem.analysis.
sweep_report`.
"""
from __future__ import annotations

import contextlib
import copy
import functools
import hashlib
import itertools
import json
import logging
import os
import re
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, StrictBool, ValidationError

from taichi_dem.config import (Config, ConfigError, config_to_dict, config_to_toml, embedded_config_path, error_lines,
                               load_config, merged, preset_table, set_key, unknown_key, validate_config)
from taichi_dem.files import write_json, write_text
from taichi_dem.quantity import Section

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

log = logging.getLogger("taichi_dem")
MAX_KEY_CHARS = 120  # longer point names are shortened to their index and a hash


class SweepError(RuntimeError):
    """The sweep folder cannot be used as asked."""


class SweepFile(Section):
    """A sweep file: `base` (a config path relative to the sweep file, or the name of a shipped
    config), `[set]` overrides for every point, `[axes]` (config key -> list of values, combined
    as `combine` = "product" or "zip"; none: the seeds alone, an ensemble; or "one_at_a_time":
    the reference, base and `[set]` alone, and each axis value alone on it, a knob study) and
    `seeds` (each point once per seed; empty: the base config's run.seed). Only with
    one_at_a_time: `knob_seeds`, the seeds of the knob points (empty: `seeds`), so that the
    reference can have the larger ensemble that measures the seed-to-seed spread, and `[cross]`
    (config key -> values), scenes crossed with the whole knob study (a reference and every
    knob at each pressure, say). `replicas` = true: each point's seeds (consecutive, s to s + R - 1)
    run as one point of run.replicas = R, its films compacted together (README, "Replicas"), a
    row per replica in the table."""

    base: str
    seeds: tuple[int, ...] = ()
    knob_seeds: tuple[int, ...] = ()
    combine: Literal["product", "zip", "one_at_a_time"] = "product"
    cross: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}
    axes: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}
    set: dict[str, Any] = {}
    replicas: StrictBool = False


@dataclass(frozen=True)
class Point:
    """One point: its folder name under points/, the axis values (as the sweep file gives them),
    the seed (the first of its replicas'), the resolved config (None when it is invalid), the
    config error and the number of replicas (seeds seed to seed + replicas - 1)."""

    key: str
    values: dict[str, Any]
    seed: int
    config: dict[str, Any] | None
    error: str | None = None
    replicas: int = 1


@dataclass(frozen=True)
class Plan:
    """The expanded sweep: where it came from, its axes and points."""

    source: str
    base: str
    axes: tuple[str, ...]
    combine: str
    points: tuple[Point, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "base": self.base, "axes": list(self.axes), "combine": self.combine,
                "points": [asdict(p) for p in self.points], "plan_hash": self.hash}

    @functools.cached_property
    def hash(self) -> str:
        """Hash of the points and their configs: a resumed sweep must be the one it started as."""
        data = [(p.key, p.config, p.error) for p in self.points]
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def load_sweep(path: str | Path) -> Plan:
    """Read and expand a sweep file; raises ConfigError naming the file and key for an unknown
    key, a bad base config or axes of unequal length under combine = "zip"."""
    path = Path(path)
    source = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(source, [f"cannot read the file: {exc.strerror}"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, [f"not valid TOML: {exc}"]) from None
    try:
        sweep = SweepFile.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(source, error_lines(exc.errors())) from None
    problems = [p for key in [*sweep.axes, *sweep.cross, *sweep.set] if (p := unknown_key(key))]
    if sweep.seeds and "run.seed" in sweep.axes:
        problems.append("'run.seed' is an axis and seeds are given: give the seeds once, as seeds = [...]")
    lengths = {len(v) for v in sweep.axes.values()}
    if sweep.combine == "zip" and len(lengths) > 1:
        lengths_by_axis = {k: len(v) for k, v in sweep.axes.items()}
        problems.append(f"combine = 'zip' needs axes of one length; got {lengths_by_axis}")
    for name, given in (("knob_seeds", sweep.knob_seeds), ("[cross]", sweep.cross)):
        if given and sweep.combine != "one_at_a_time":
            problems.append(f"{name}: only with combine = 'one_at_a_time'")
    problems += [f"{key!r} is in [cross] and [axes]: a key is a knob or a crossed scene" for key in sweep.cross
                 if key in sweep.axes]
    if sweep.replicas:
        problems += [f"{name} {list(given)}: with replicas = true a point's seeds are its replicas' seeds, s to "
                     f"s + R - 1; give consecutive seeds, e.g. {list(range(given[0], given[0] + len(given)))}"
                     for name, given in (("seeds", sweep.seeds), ("knob_seeds", sweep.knob_seeds))
                     if given and list(given) != list(range(given[0], given[0] + len(given)))]
    if problems:
        raise ConfigError(source, problems)
    base_path = _base_path(sweep.base, path.parent)
    base = config_to_dict(load_config(base_path))
    seeds = sweep.seeds or (base["run"]["seed"],)
    names = _axis_names((*sweep.cross, *sweep.axes))
    label = "reference" if sweep.combine == "one_at_a_time" else None  # the name of the point without a knob
    groups = [(values, [(s, 1) for s in point_seeds] if not sweep.replicas else [(point_seeds[0], len(point_seeds))])
              for values, point_seeds in _combinations(sweep, seeds)]
    points = [_point(base, sweep.set, values, seed, names, source, label, len(sweep.cross), replicas)
              for values, point_seeds in groups for seed, replicas in point_seeds]
    keys = [p.key for p in points]
    twins = sorted({k for k in keys if keys.count(k) > 1})
    if twins:
        raise ConfigError(source, [f"points {twins} appear twice: an axis lists one value twice"])
    return Plan(source, str(base_path), (*sweep.cross, *sweep.axes), sweep.combine, tuple(points))


def _combinations(sweep: SweepFile, seeds: tuple[int, ...]) -> list[tuple[dict[str, Any], tuple[int, ...]]]:
    """(axis values, seeds) of each point group: every combination of the axes (product or
    zip) with every seed; or one_at_a_time, for each combination of `[cross]`: the reference
    (the cross values alone) with `seeds`, then each axis value alone with `knob_seeds` (or
    `seeds`)."""
    axes = sweep.axes
    if sweep.combine == "one_at_a_time":
        knob_seeds = sweep.knob_seeds or seeds
        groups = []
        for scene in itertools.product(*sweep.cross.values()):
            at = dict(zip(sweep.cross, scene))
            groups += [(at, seeds)] + [({**at, key: value}, knob_seeds) for key, values in axes.items()
                                       for value in values]
        return groups
    combos = itertools.product(*axes.values()) if sweep.combine == "product" or not axes else zip(*axes.values())
    return [(dict(zip(axes, values)), seeds) for values in combos]


def _base_path(base: str, folder: Path) -> Path:
    """The base config: a path relative to the sweep file's folder, else a shipped config name."""
    candidate = folder / base
    if candidate.exists() or "/" in base or base.endswith(".toml"):
        return candidate
    return embedded_config_path(base)


def _axis_names(axes: tuple[str, ...]) -> dict[str, str]:
    """The name of each axis in point keys: the last part of its key, the whole key where two
    axes share a last part."""
    leaves = [a.rsplit(".", 1)[-1] for a in axes]
    return {a: (leaf if leaves.count(leaf) == 1 else a) for a, leaf in zip(axes, leaves)}


def _point(base: dict[str, Any], fixed: dict[str, Any], values: dict[str, Any], seed: int, names: dict[str, str],
           source: str, label: str | None = None, crossed: int = 0, replicas: int = 1) -> Point:
    """One point: the base config with the fixed overrides, the axis values and the seed set
    (with `replicas` > 1, run.replicas too: seeds seed to seed + replicas - 1), validated (an
    invalid one keeps its error and no config). `label`: the name part of a point without a
    knob value (the reference of a knob study), after its `crossed` first values (the [cross]
    scene)."""
    parts = [f"{names[k]}={_slug(v)}" for k, v in values.items()]
    if label and len(values) == crossed:
        parts.append(label)
    parts.append(f"seed={seed}" if replicas == 1 else f"seeds={seed}-{seed + replicas - 1}")
    key = "_".join(parts)
    if len(key) > MAX_KEY_CHARS:
        key = "point-" + hashlib.sha256(key.encode()).hexdigest()[:12]
    raw = copy.deepcopy(base)
    sets = [*fixed.items(), *values.items(), ("run.seed", seed)] + ([("run.replicas", replicas)] if replicas > 1 else [])
    for k, v in sets:
        set_key(raw, k, v, source, k)
    preset = values.get("run.preset", fixed.get("run.preset"))
    try:
        if preset is not None:  # the preset is the point's setting: over the base, not under it
            raw = merged(raw, preset_table(preset, f"{source} point {key}"))
        return Point(key, values, seed, config_to_dict(validate_config(raw, f"{source} point {key}")),
                     replicas=replicas)
    except ConfigError as exc:
        return Point(key, values, seed, None, str(exc), replicas)


def _slug(value: Any) -> str:
    """A value as a folder-name part: "1 MPa" -> 1MPa, ["0.1 MPa", "1 MPa"] -> 0.1MPa+1MPa."""
    text = json.dumps(value).strip("[]").replace(", ", "+").replace('"', "").replace(" ", "")
    return re.sub(r"[^A-Za-z0-9.+\-]", "-", text) or "none"


# ----------------------------------------------------------------------------- running

def point_folder(out: Path, point: Point) -> Path:
    return out / "points" / point.key


def finished(folder: Path) -> bool:
    """A point folder whose run finished: its manifest says so and its results exist."""
    manifest = folder / "manifest.json"
    return manifest.exists() and (folder / "results.json").exists() and \
        "finished_utc" in json.loads(manifest.read_text(encoding="utf-8"))


def run_point(config: dict[str, Any], folder: str, source: str, log_file: str) -> dict[str, Any]:
    """Run one point into `folder` (a Dask task, in the worker process): resumed where the folder
    holds an unfinished run. Returns its status ("done" or "failed"), error and wall time (s);
    the run's console goes to `log_file`."""
    from taichi_dem.backend import running_backend, wanted_backend
    from taichi_dem.stages import run

    t0 = time.perf_counter()
    target = Path(folder)
    resume = (target / "manifest.json").exists()
    cfg = validate_config(copy.deepcopy(config), source)
    b = cfg.backend
    Path(log_file).parent.mkdir(parents=True, exist_ok=True)
    try:
        with open(log_file, "a", encoding="utf-8") as console, contextlib.redirect_stderr(console), \
                contextlib.redirect_stdout(console):
            active = running_backend()
            if active is None or active == wanted_backend(b.arch, b.precision, b.threads, b.offline_cache, b.cache_dir):
                run(cfg, target, resume=resume, source=source, argv=["taichi-dem sweep", source])
            else:  # another backend than this worker's: a process of its own
                _run_process(cfg, target, resume, console)
        return {"status": "done", "error": None, "wall_s": time.perf_counter() - t0}
    except Exception as exc:  # noqa: BLE001 - a point's failure is recorded; the sweep goes on
        return {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - t0}


def _run_process(cfg: Config, target: Path, resume: bool, console: Any) -> None:
    """`taichi-dem run` of the point's config in a process of its own."""
    config_file = target.parent / f".{target.name}.toml"  # beside the folder: `run` wants it empty or a run's
    write_text(config_file, config_to_toml(cfg))
    argv = [sys.executable, "-m", "taichi_dem", "run", str(config_file), "--out", str(target)]
    try:
        done = subprocess.run(argv + (["--resume"] if resume else []), stdout=console, stderr=console, check=False)
    finally:
        config_file.unlink()
    if done.returncode != 0:
        raise RuntimeError(f"taichi-dem run exited with {done.returncode}; see {console.name}")


def default_workers(plan: Plan) -> tuple[int, int]:
    """(workers, threads per worker) for a LocalCluster: the points' backend.threads (0: one)
    per worker, as many workers as fit the cores, no more than points."""
    threads = max([p.config["backend"]["threads"] for p in plan.points if p.config] or [1]) or 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores // threads, len(plan.points))), threads


def prepare_sweep_folder(out: Path, plan: Plan, resume: bool) -> None:
    """A new sweep needs an empty or missing folder; a resumed one its sweep.json of this plan."""
    record = out / "sweep.json"
    if resume:
        if not record.exists():
            raise SweepError(f"--resume: {out} holds no sweep.json; nothing to resume")
        if json.loads(record.read_text(encoding="utf-8")).get("plan_hash") != plan.hash:
            raise SweepError(f"--resume: {out} was started from another sweep (points or configs differ); "
                             "start a new --out instead")
    elif out.exists() and any(out.iterdir()):
        raise SweepError(f"sweep folder {out} exists and is not empty; pass --resume to continue it or choose "
                         "another --out")
    out.mkdir(parents=True, exist_ok=True)


JOBQUEUES = {"slurm": "SLURMCluster", "pbs": "PBSCluster"}  # dask-jobqueue classes of --cluster


def make_cluster(kind: str, workers: int, threads: int) -> Any:
    """A Dask cluster of single-point workers, each one process of one Dask thread (a point runs
    its own `threads` Taichi threads): "local" (a LocalCluster of `workers` processes) or a
    dask-jobqueue batch cluster ("slurm", "pbs") of `workers` jobs of `threads` cores each; queue,
    memory, walltime and account come from the dask-jobqueue config (~/.config/dask/jobqueue.yaml)."""
    if kind == "local":
        from distributed import LocalCluster

        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                            silence_logs=logging.ERROR)
    cluster = jobqueue_cluster(kind, threads)
    cluster.scale(jobs=workers)
    return cluster


def jobqueue_cluster(kind: str, threads: int) -> Any:
    """A dask-jobqueue cluster (no jobs yet) whose jobs book `threads` cores and run one worker
    process of one Dask thread."""
    if kind not in JOBQUEUES:
        raise ValueError(f"--cluster {kind!r}: allowed are local, {', '.join(JOBQUEUES)}")
    import dask_jobqueue

    cores = {"job_cpu": threads} if kind == "slurm" else {"resource_spec": f"select=1:ncpus={threads}"}
    try:
        return getattr(dask_jobqueue, JOBQUEUES[kind])(cores=1, processes=1, **cores)
    except ValueError as exc:  # dask-jobqueue: no memory configured, and the like
        raise ValueError(f"--cluster {kind}: {exc}; set it under jobqueue.{kind} in "
                         "~/.config/dask/jobqueue.yaml (dask-jobqueue's configuration)") from None


def run_sweep(plan: Plan, out: str | Path, *, scheduler: str | None = None, cluster: str = "local",
              workers: int | None = None, resume: bool = False,
              show_progress: bool = True) -> dict[str, dict[str, Any]]:
    """Run the plan's points into `out` on Dask and write the table and plots
    (`sweep_report.write_report`). scheduler: the address of an existing Dask scheduler; else a
    `make_cluster(cluster, workers)` (workers default: `default_workers`). Returns each point's
    status, error and wall time by key; sweep.json holds them as the sweep goes."""
    from distributed import Client

    from taichi_dem.analysis.sweep_report import write_report

    out = Path(out).resolve()  # the workers may run elsewhere: they get absolute paths
    prepare_sweep_folder(out, plan, resume)
    status: dict[str, dict[str, Any]] = {}
    for p in plan.points:
        if p.error is not None:
            status[p.key] = {"status": "failed", "error": p.error, "wall_s": 0.0}
        elif finished(point_folder(out, p)):
            status[p.key] = {"status": "done", "error": None, "wall_s": 0.0, "skipped": True}
    todo = [p for p in plan.points if p.key not in status]
    _record(out, plan, status)
    logging.getLogger("distributed").setLevel(logging.WARNING)  # the cluster's start and stop are not news
    n_workers, threads = default_workers(plan)
    where = contextlib.nullcontext(scheduler) if scheduler else make_cluster(cluster, workers or n_workers, threads)
    log.info("sweep %s: %d points, %d to run, %d failed before running, into %s", plan.source, len(plan.points),
             len(todo), sum(s["status"] == "failed" for s in status.values()), out)
    with where as address, Client(address) as client:
        futures = {client.submit(run_point, _with_threads(p.config, threads), str(point_folder(out, p)),
                                 f"{plan.source} point {p.key}", str(out / "logs" / f"{p.key}.txt"),
                                 key=f"point-{p.key}-{plan.hash}", pure=False): p for p in todo}
        _follow(client, futures, status, out, plan, show_progress)
    write_report(out)
    return status


def _with_threads(config: dict[str, Any], threads: int) -> dict[str, Any]:
    """A point's config whose backend.threads = 0 (all cores) becomes the worker's share."""
    if config["backend"]["threads"]:
        return config
    return {**config, "backend": {**config["backend"], "threads": threads}}


def _follow(client: Any, futures: dict[Any, Point], status: dict[str, dict[str, Any]], out: Path, plan: Plan,
            show_progress: bool) -> None:
    """Collect the points as they finish: status and sweep.json after each, progress with
    points done, running and failed and an ETA."""
    from distributed import wait
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
        TimeRemainingColumn

    from taichi_dem.pipeline import console

    pending = set(futures)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("points"),
                  TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=console,
                  disable=not show_progress, refresh_per_second=1) as progress:
        task = progress.add_task("sweep", total=len(futures))
        while pending:
            try:
                done, pending = wait(pending, timeout=2.0, return_when="FIRST_COMPLETED")
            except TimeoutError:  # nothing finished in the last 2 s: refresh the counts
                done = set()
            for fut in done:
                p = futures[fut]
                try:
                    status[p.key] = fut.result()
                except Exception as exc:  # noqa: BLE001 - the worker died (KilledWorker) or the task was lost
                    status[p.key] = {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "wall_s": None}
                s = status[p.key]
                log.info("point %s: %s in %.1f s%s", p.key, s["status"], s["wall_s"] or 0.0,
                         f" ({s['error']})" if s["error"] else "")
                progress.advance(task)
            if done:
                _record(out, plan, status)
            running = sum(len(keys) for keys in client.processing().values())
            failed = sum(s["status"] == "failed" for s in status.values())
            progress.update(task, description=f"sweep: {running} running, {failed} failed")


def _record(out: Path, plan: Plan, status: dict[str, dict[str, Any]]) -> None:
    write_json(out / "sweep.json", {**plan.to_dict(), "status": status})

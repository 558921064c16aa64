"""Run folders: the config's stages in order, each writing `state_<stage>.npz`, plus
`manifest.json`, `results.json` and `log.txt` (README).

Every file is written to a temporary name and renamed when complete. An existing non-empty
folder is refused unless `overwrite` (only a folder that holds a run manifest is cleared) or
`resume` (completed stages are skipped; the config must be the one the run started with).
"""
from __future__ import annotations

import hashlib
import json
import logging
import platform
import shutil
import signal
import subprocess
import sys
import time
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator

try:
    import resource
except ImportError:  # Windows: no getrusage
    resource = None
from rich.console import Console
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from taichi_dem import __version__
from taichi_dem.checkpoint import Checkpoints
from taichi_dem.config import Config, config_to_dict
from taichi_dem.files import remove_stale_temporaries, write_json
from taichi_dem.snapshot import Snapshot, load_snapshot, save_snapshot

log = logging.getLogger("taichi_dem")
console = Console(stderr=True)


class RunFolderError(RuntimeError):
    """The run folder cannot be used as asked."""


@dataclass
class RunContext:
    """What a stage gets: the frozen config, the run folder and a progress display."""

    config: Config
    folder: Path
    progress: Progress
    backend: dict[str, Any] = field(default_factory=dict)

    def checkpoints(self, stage: str) -> Checkpoints:
        """The checkpoint file of a long stage (`taichi_dem.checkpoint`), every run.checkpoint_every."""
        return Checkpoints(checkpoint_file(self.folder, stage), self.config.run.checkpoint_every,
                           config_hash(self.config))


def checkpoint_file(folder: Path, stage: str) -> Path:
    """A long stage's checkpoint file in a run folder (removed once the stage completes)."""
    return folder / f"checkpoint_{stage}.npz"


StageFn = Callable[[RunContext, "Snapshot | None"], tuple[Snapshot, dict[str, Any]]]


def config_hash(cfg: Config) -> str:
    """Hash of the resolved config without what may change on resume: the backend section and
    the checkpoint interval."""
    data = {k: v for k, v in config_to_dict(cfg).items() if k != "backend"}
    data["run"] = {k: v for k, v in data["run"].items() if k != "checkpoint_every"}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def git_revision() -> str | None:
    """Git revision of the source tree this package runs from, '+dirty' when modified."""
    src = Path(__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(src), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "")


def default_run_folder(cfg: Config, root: Path = Path("outputs")) -> Path:
    """outputs/<config name>_<UTC time>/"""
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return root / f"{cfg.run.name}_{stamp}"


def prepare_folder(folder: Path, cfg: Config, overwrite: bool, resume: bool,
                   input_info: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """Make the run folder usable; returns the previous manifest when resuming (refused when the
    input state, `input_info`'s SHA-256, changed since the run started)."""
    if overwrite and resume:
        raise RunFolderError("--overwrite and --resume exclude each other")
    manifest_path = folder / "manifest.json"
    if folder.exists() and not folder.is_dir():
        raise RunFolderError(f"{folder} exists and is not a folder")
    if not folder.exists() or not any(folder.iterdir()):
        if resume:
            raise RunFolderError(f"--resume: {folder} holds no run to resume")
        folder.mkdir(parents=True, exist_ok=True)
        return None
    if not (overwrite or resume):
        raise RunFolderError(f"run folder {folder} exists and is not empty; pass --resume to continue "
                             "it, --overwrite to replace it, or choose another --out")
    if not manifest_path.exists():
        raise RunFolderError(f"{folder} is not a taichi-dem run folder (no manifest.json); refusing to "
                             f"{'overwrite' if overwrite else 'resume'} it")
    if overwrite:
        shutil.rmtree(folder)
        folder.mkdir(parents=True)
        return None
    previous = json.loads(manifest_path.read_text(encoding="utf-8"))
    if previous.get("config_hash") != config_hash(cfg):
        raise RunFolderError(f"--resume: the config differs from the one {folder} was started with "
                             "(see its manifest.json); start a new run folder instead")
    before = (previous.get("input") or {}).get("sha256")
    if input_info is not None and before != input_info["sha256"]:
        raise RunFolderError(f"--resume: the input state {input_info['path']} changed since {folder} was started "
                             f"(SHA-256 {str(before)[:12]}... then, {input_info['sha256'][:12]}... now); start a new "
                             "run folder instead")
    return previous


def peak_rss_mb() -> float | None:
    """The process's peak resident memory so far (MB; host memory: a GPU's own is not counted;
    None on Windows). In a sweep worker it spans the points the process ran before."""
    if resource is None:
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux, bytes on macOS
    return round(peak / 1024.0**2 if sys.platform == "darwin" else peak / 1024.0, 1)


class RunFolder:
    """A run folder's bookkeeping (`run_pipeline`; one per replica in `run_replicas`): its
    manifest (config, attempts, completed stages), results.json, log.txt, and each stage's state
    file once it completes."""

    def __init__(self, cfg: Config, folder: Path, argv: list[str] | None = None,
                 input_info: dict[str, Any] | None = None, extra: dict[str, Any] | None = None) -> None:
        self.config, self.folder, self.input_info = cfg, folder, input_info
        self.argv = argv or sys.argv
        self.extra = extra or {}  # more manifest fields (a replica's ensemble)

    def open(self, overwrite: bool, resume: bool) -> None:
        """Check and claim the folder (`prepare_folder`) and write its manifest: from here on the
        folder can be resumed or overwritten."""
        previous = prepare_folder(self.folder, self.config, overwrite, resume, self.input_info)
        if previous is not None:
            for stale in remove_stale_temporaries(self.folder):
                log.info("removed %s, a temporary file of the interrupted run", stale)
        now = datetime.now(timezone.utc).isoformat(timespec="seconds")
        self.done = {s["name"]: s for s in (previous or {}).get("stages", []) if s.get("completed")}
        self.manifest = {
            "taichi_dem_version": __version__, "git_revision": git_revision(), "config": config_to_dict(self.config),
            "config_hash": config_hash(self.config), "seed": self.config.run.seed, **self.extra, "backend": None,
            "input": self.input_info, "python": sys.version.split()[0], "platform": platform.platform(),
            "argv": self.argv, "started_utc": (previous or {}).get("started_utc", now),
            "attempts": [*(previous or {}).get("attempts", []), {"started_utc": now, "argv": self.argv}],
            "stages": list(self.done.values()),  # completed before, until this attempt redoes one
        }
        self.write_manifest()
        results = self.folder / "results.json"
        self.results: dict[str, Any] = json.loads(results.read_text()) if previous and results.exists() else {}
        if self.input_info is not None:
            self.results["input"] = self.input_info

    def write_manifest(self) -> None:
        write_json(self.folder / "manifest.json", self.manifest)

    def started(self, backend: dict[str, Any]) -> None:
        """The backend is up: into the manifest."""
        self.manifest["backend"] = backend
        self.write_manifest()

    @contextmanager
    def logging(self) -> Iterator[None]:
        """The log into the folder's log.txt while inside."""
        handler = logging.FileHandler(self.folder / "log.txt", encoding="utf-8")
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
        try:
            yield
        finally:
            log.removeHandler(handler)
            handler.close()

    def context(self, progress: Progress) -> RunContext:
        return RunContext(self.config, self.folder, progress, self.manifest["backend"])

    def completed(self, name: str) -> Snapshot | None:
        """The state of stage `name` when an earlier attempt completed it (marked resumed), else None."""
        state_file = self.folder / f"state_{name}.npz"
        if name not in self.done or not state_file.exists():
            return None
        self.done[name]["resumed"] = True
        return load_snapshot(state_file)

    def record(self, name: str, snapshot: Snapshot | None, stage_results: dict[str, Any], wall: float,
               shared: int = 1) -> Snapshot | None:
        """Stage `name` is complete: its state file (which supersedes its checkpoint; an
        ensemble's stage has none, its replicas have theirs), results and manifest entry. Returns
        the state as saved (with its stage and config hash). `shared`: the replicas the stage ran
        for at once in `wall` s: the entry's wall_s is this one's share, ensemble_wall_s the whole."""
        self.manifest["stages"] = [s for s in self.manifest["stages"] if s["name"] != name]
        entry = {"name": name, "completed": True, "wall_s": round(wall / shared, 3), "peak_rss_mb": peak_rss_mb()}
        if shared > 1:
            entry["ensemble_wall_s"] = round(wall, 3)
        if snapshot is not None:
            snapshot = snapshot.with_meta(stage=name, config_hash=self.manifest["config_hash"])
            entry["state"] = f"state_{name}.npz"
            save_snapshot(snapshot, self.folder / entry["state"])
        checkpoint_file(self.folder, name).unlink(missing_ok=True)
        self.results[name] = stage_results
        write_json(self.folder / "results.json", self.results)
        self.manifest["stages"].append(entry)
        self.write_manifest()
        log.info("stage %s: done in %.2f s%s", name, wall, self._where())
        return snapshot

    @contextmanager
    def attempt(self) -> Iterator[None]:
        """The stages of this attempt: the manifest says when they all finished, or how the
        attempt ended (the error goes on up)."""
        try:
            yield
        except BaseException as exc:
            signum = getattr(exc, "signum", signal.SIGINT if isinstance(exc, KeyboardInterrupt) else None)
            ended = f"interrupted by {signal.Signals(signum).name}" if signum else f"{type(exc).__name__}: {exc}"
            self.manifest["attempts"][-1]["ended"] = ended.splitlines()[0][:500]
            self.write_manifest()
            raise
        self.manifest["finished_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        self.write_manifest()

    def _where(self) -> str:
        replica = self.extra.get("ensemble", {}).get("replica")
        return "" if replica is None else f" (replica {replica})"


def progress_display() -> Progress:
    """The run's progress bars (stderr): what, bar, fraction, elapsed, ETA."""
    return Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(), TimeElapsedColumn(),
                    TextColumn("ETA"), TimeRemainingColumn(), console=console, transient=False)


def run_pipeline(cfg: Config, folder: Path, stages: dict[str, StageFn], start_backend: Callable[[], dict[str, Any]],
                 overwrite: bool = False, resume: bool = False, argv: list[str] | None = None,
                 initial: Callable[[], Snapshot] | None = None, input_info: dict[str, Any] | None = None) -> Path:
    """Run the config's stages into `folder`; returns the folder. `start_backend` initialises
    Taichi (after the folder checks, so a refused folder costs no start-up) and describes it.
    `initial` reads the state the first stage starts from (None: the stages generate one);
    `input_info` describes it for the manifest and results.json (`inputs.describe_input`)."""
    run = RunFolder(cfg, folder, argv, input_info)
    run.open(overwrite, resume)
    run.started(start_backend())
    with run.logging(), run.attempt():
        snapshot: Snapshot | None = initial() if initial is not None else None
        log.info("run %s into %s (config %s, seed %d)", cfg.run.name, folder, run.manifest["config_hash"], cfg.run.seed)
        with progress_display() as progress:
            overall = progress.add_task("stages", total=len(cfg.run.stages))
            ctx = run.context(progress)
            for name in cfg.run.stages:
                before = run.completed(name)
                if before is not None:
                    snapshot = before
                    log.info("stage %s: already complete, skipped", name)
                else:
                    progress.update(overall, description=f"stage {name}")
                    t0 = time.perf_counter()
                    snapshot, stage_results = stages[name](ctx, snapshot)
                    snapshot = run.record(name, snapshot, stage_results, time.perf_counter() - t0)
                progress.advance(overall)
    return folder


JointStageFn = Callable[[RunContext, list[RunContext], list["Snapshot | None"]], list[tuple[Snapshot, dict[str, Any]]]]


def replica_folder(folder: Path, r: int) -> Path:
    """Replica r's run folder in an ensemble's folder."""
    return folder / f"replica_{r}"


def run_replicas(cfg: Config, configs: list[Config], folder: Path, stages: dict[str, StageFn],
                 joint: dict[str, JointStageFn], start_backend: Callable[[], dict[str, Any]], overwrite: bool = False,
                 resume: bool = False, argv: list[str] | None = None, initial: Callable[[], Snapshot] | None = None,
                 input_info: dict[str, Any] | None = None) -> Path:
    """`run_pipeline` of the replicas `configs` of `cfg` (run.replicas) into `folder`: replica r's
    run folder is replica_<r>/ (`replica_folder`), complete as `run_pipeline` of configs[r] writes
    it. The stages run replica after replica, except those of `joint`, which get every replica's
    context and state at once (with the ensemble's context, whose folder holds their checkpoint)
    and run for all whenever one is not complete (each replica's results are those it has alone:
    a rerun writes the same). The ensemble's folder holds manifest.json (the config, the replicas,
    the stages done), results.json (the replicas' folders and seeds) and log.txt."""
    names = [replica_folder(Path("."), r).as_posix() for r in range(len(configs))]
    described = [{"replica": r, "folder": name, "seed": c.run.seed, "perturbation_seed": c.dem.perturbation_seed}
                 for r, (name, c) in enumerate(zip(names, configs))]
    ensemble = RunFolder(cfg, folder, argv, input_info, extra={"replicas": described})
    ensemble.open(overwrite, resume)  # overwrite clears the replicas' folders with it
    runs = [RunFolder(c, replica_folder(folder, r), argv, input_info,
                      extra={"ensemble": {"folder": "..", "replica": r, "replicas": len(configs)}})
            for r, c in enumerate(configs)]
    for run in runs:
        run.open(False, resume and (run.folder / "manifest.json").exists())
    ensemble.results["replicas"] = described
    write_json(folder / "results.json", ensemble.results)
    backend = start_backend()
    for run in [ensemble, *runs]:
        run.started(backend)
    with ensemble.logging(), ExitStack() as attempts:
        for run in [ensemble, *runs]:
            attempts.enter_context(run.attempt())
        start = initial() if initial is not None else None
        snapshots: list[Snapshot | None] = [start] * len(runs)
        log.info("run %s into %s: %d replicas (config %s, seeds %d to %d)", cfg.run.name, folder, len(runs),
                 ensemble.manifest["config_hash"], configs[0].run.seed, configs[-1].run.seed)
        with progress_display() as progress:
            overall = progress.add_task("stages", total=len(cfg.run.stages) * len(runs))
            for name in cfg.run.stages:
                progress.update(overall, description=f"stage {name}")
                t0 = time.perf_counter()
                done = [run.completed(name) for run in runs]
                if name in joint and any(d is None for d in done):
                    outs = joint[name](ensemble.context(progress), [run.context(progress) for run in runs], snapshots)
                    wall = time.perf_counter() - t0
                    done = [run.record(name, *out, wall, len(runs)) for run, out in zip(runs, outs)]
                    progress.advance(overall, len(runs))
                else:
                    for r, run in enumerate(runs):
                        if done[r] is None:
                            with run.logging():
                                t1 = time.perf_counter()
                                done[r] = run.record(name, *stages[name](run.context(progress), snapshots[r]),
                                                     time.perf_counter() - t1)
                        progress.advance(overall)
                snapshots = done
                ensemble.record(name, None, {"states": [f"{n}/state_{name}.npz" for n in names]},
                                time.perf_counter() - t0)
    return folder


def latest_state(path: str | Path) -> Path:
    """A state file, or the state of the last completed stage of a run folder."""
    path = Path(path)
    if path.is_file():
        return path
    manifest = path / "manifest.json"
    if manifest.exists():
        described = json.loads(manifest.read_text())
        if described.get("replicas"):
            raise RunFolderError(f"{path}: the folder of {len(described['replicas'])} replicas (run.replicas); name "
                                 f"one of their run folders, e.g. {replica_folder(path, 0)}")
        stages = [s for s in described.get("stages", []) if s.get("completed")]
        if stages:
            return path / stages[-1]["state"]
    raise RunFolderError(f"{path}: neither a state file nor a run folder with a completed stage")


def load_state(path: str | Path) -> Snapshot:
    """The Snapshot of a state file, or of the last completed stage of a run folder."""
    return load_snapshot(latest_state(path))

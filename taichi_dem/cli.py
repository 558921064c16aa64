"""`taichi-dem` command line: a thin layer over package functions (README).

Exit codes: 0 success, 1 runtime failure, 2 invalid config or usage.
"""
from __future__ import annotations

import argparse
import json
import logging
import runpy
import shlex
import signal
import sys
from pathlib import Path

from taichi_dem import __version__, interrupts, preflight

EXIT_FAILURE = 1
EXIT_USAGE = 2


def _add_config_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config value (repeatable), e.g. --set neighbors.skin='0.4 nm'")


def _add_preset_option(p: argparse.ArgumentParser) -> None:
    from taichi_dem.config import PRESETS

    p.add_argument("--preset", choices=PRESETS,
                   help="speed-accuracy settings under the config's own (docs/speed_accuracy.md); overrides run.preset")


def _add_backend_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arch", choices=["cpu", "gpu", "cuda", "vulkan", "metal"],
                   help="Taichi backend (gpu: best available); overrides backend.arch")
    p.add_argument("--precision", choices=["f64", "f32", "mixed"], help="overrides backend.precision")
    p.add_argument("--threads", type=int, help="CPU threads (0: all cores); overrides backend.threads")


def _add_import_options(p: argparse.ArgumentParser, bonds: bool) -> None:
    """How a LAMMPS/LIGGGHTS data file is read ([run.import], docs/input_states.md)."""
    p.add_argument("--type-map", metavar="TYPES:C,...", help="atom types to components, e.g. 1-13:A,14:B "
                   "(default: every type A)")
    p.add_argument("--radius", choices=["nominal", "contact"],
                   help="the file's diameters: nominal, or contact = 2 (R + contact_shell) as LIGGGHTS-NANO writes")
    p.add_argument("--substrate-z", metavar="HEIGHT", help="the substrate's height in the file, e.g. '16.944 nm' "
                   "(it becomes z = 0; default: the box's zlo)")
    if bonds:
        p.add_argument("--bonds", choices=["file", "molecules", "none"],
                       help="bonds from the Bonds section, from same-molecule pairs closer than --bond-distance x "
                       "the radius sum, or none (default file)")
        p.add_argument("--bond-distance", type=float, help="factor of the radius sum for --bonds molecules (1.01)")


def _import_overrides(args: argparse.Namespace) -> list[str]:
    """--set lines of the import options given on the command line."""
    from taichi_dem.config import ConfigError
    from taichi_dem.lammps_data import LammpsDataError, type_table

    out = []
    if args.type_map is not None:
        try:
            table = type_table(args.type_map)
        except LammpsDataError as exc:
            raise ConfigError("--type-map", [str(exc)]) from None
        out.append("run.import.types={" + ", ".join(f'"{k}" = "{v}"' for k, v in table.items()) + "}")
    for key in ("radius", "bonds", "bond_distance", "units", "atom_style", "substrate_z"):
        value = getattr(args, key, None)
        if value is not None:
            out.append(f"run.import.{key}={json.dumps(value)}")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="taichi-dem", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"taichi-dem {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a config's stages into a run folder")
    run.add_argument("config", nargs="?", help="TOML config (default: the embedded configs/quickstart.toml)")
    run.add_argument("--out", type=Path, help="run folder (default: outputs/<name>_<UTC time>)")
    run.add_argument("--seed", type=int, help="overrides run.seed")
    run.add_argument("--replicas", type=int, metavar="R", help="overrides run.replicas: R runs of seeds seed..seed+R-1, "
                     "their DEM stages stepped together (README, \"Replicas\")")
    run.add_argument("--input", type=Path, metavar="FILE", help="start from a state .npz or a LAMMPS/LIGGGHTS "
                     "data file (overrides run.input; list no generating stage)")
    _add_import_options(run, bonds=False)
    _add_backend_options(run)
    _add_config_options(run)
    _add_preset_option(run)
    mode = run.add_mutually_exclusive_group()
    mode.add_argument("--resume", action="store_true", help="continue a run folder from its last completed stage")
    mode.add_argument("--overwrite", action="store_true", help="replace an existing run folder")

    val = sub.add_parser("validate", help="check a config and print it resolved, with units")
    val.add_argument("config", help="TOML config")
    val.add_argument("--explain", action="store_true",
                     help="print the model the config implies (what is compiled and why) and its time step")
    _add_config_options(val)
    _add_preset_option(val)

    ana = sub.add_parser("analyze", help="porosity and coordination of a state (or a run's last state)")
    ana.add_argument("state", help="state .npz or run folder")
    ana.add_argument("--out", type=Path, help="folder for the results (default: RUN/analysis or STATE_analysis)")
    ana.add_argument("--overwrite", action="store_true", help="replace an existing results folder")
    _add_backend_options(ana)
    _add_config_options(ana)

    exp = sub.add_parser("export", help="write a state (or a run's last state) as VTK or LAMMPS data")
    exp.add_argument("state", help="state .npz or run folder")
    exp.add_argument("--vtk", type=Path, metavar="DIR", help="folder for .vtp/.pvd files")
    exp.add_argument("--lammps", type=Path, metavar="FILE.data", help="LAMMPS data file to write")
    exp.add_argument("--atom-style", default="bpm/sphere", help="LAMMPS atom style (default bpm/sphere)")
    exp.add_argument("--units", default="si", help="LAMMPS unit style: si, cgs, micro, nano (default si)")
    exp.add_argument("--density", type=float, default=4230.0, help="particle density for LAMMPS, kg/m^3")
    exp.add_argument("--radius", choices=["nominal", "contact"], default="nominal",
                     help="write nominal diameters, or contact ones 2 (R + contact_shell) as LIGGGHTS-NANO reads")

    prj = sub.add_parser("project", help="what a microscope sees of a state (or a run's last state): 2D images, "
                         "visible particles, 2D contacts and mixing")
    prj.add_argument("state", help="state .npz or run folder")
    prj.add_argument("--direction", default="0,0,-1", help="view direction x,y,z (default 0,0,-1: the top view)")
    prj.add_argument("--pixel", default="0.5 nm", help="pixel size (default 0.5 nm)")
    prj.add_argument("--psi", type=float, default=0.5,
                     help="visible fraction a particle needs to be measured (default 0.5)")
    prj.add_argument("--out", type=Path, help="folder (default: RUN/projection or STATE_projection)")
    _add_backend_options(prj)

    mix = sub.add_parser("mixing", help="the 2D-to-3D mixing estimator (docs/mixing.md)")
    mix_sub = mix.add_subparsers(dest="mixing_command", required=True)
    cal = mix_sub.add_parser("calibrate", help="fit the estimator on a mixing study (configs/studies/mixing.toml)")
    cal.add_argument("study", type=Path, help="the study's sweep folder")
    cal.add_argument("--seeds", type=int, nargs="+", help="the seeds to fit on (default: all; keep some back to test)")
    est = mix_sub.add_parser("estimate", help="3D c_Het and N_pc from particles measured on an image")
    est.add_argument("measured", type=Path, help="CSV: x, y, radius (m; or x_nm, y_nm, radius_nm), component")
    est.add_argument("--calibration", type=Path, required=True,
                     help="a calibrated study folder (or its mixing_calibration.json)")

    imp = sub.add_parser("import", help="read a LAMMPS/LIGGGHTS data file into a state .npz")
    imp.add_argument("data", type=Path, help="LAMMPS data file")
    imp.add_argument("--out", type=Path, required=True, help="state .npz to write")
    imp.add_argument("--atom-style", help="atom style (default: the comment after 'Atoms #')")
    imp.add_argument("--units", help="the file's unit style: si, cgs, micro, nano (default si)")
    _add_import_options(imp, bonds=True)
    _add_config_options(imp)

    swp = sub.add_parser("sweep", help="run a sweep file's points (config keys x seeds) on Dask")
    swp.add_argument("sweep", type=Path, help="sweep TOML: base, [set], [axes], combine, seeds (docs/sweeps.md)")
    swp.add_argument("--out", type=Path, help="sweep folder (default: outputs/<sweep file name>)")
    where = swp.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. tcp://host:8786")
    where.add_argument("--cluster", choices=["local", "slurm", "pbs"], default="local",
                       help="start the workers: local processes, or batch jobs through dask-jobqueue")
    swp.add_argument("--workers", type=int, help="worker processes or batch jobs (default: cores / backend.threads)")
    swp.add_argument("--resume", action="store_true", help="skip finished points, continue interrupted ones")
    swp.add_argument("--dry-run", action="store_true", help="list the points and their config errors, run nothing")

    rep = sub.add_parser("sweep-report", help="rebuild a sweep folder's sweep.csv and plots from its points")
    rep.add_argument("folder", type=Path, help="sweep folder")

    sub.add_parser("info", help="version, Taichi, available backends, cache folder")

    bench = sub.add_parser("bench", help="run a benchmark script from benchmarks/")
    bench.add_argument("name", help="benchmark name, e.g. neighbors")
    bench.add_argument("args", nargs=argparse.REMAINDER, help="arguments passed to the benchmark")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from taichi_dem.config import ConfigError  # the other errors are ValueError or RuntimeError

    handlers = {"run": cmd_run, "validate": cmd_validate, "analyze": cmd_analyze, "export": cmd_export,
                "import": cmd_import, "sweep": cmd_sweep, "sweep-report": cmd_sweep_report,
                "project": cmd_project, "mixing": cmd_mixing,
                "info": cmd_info, "bench": cmd_bench}
    if getattr(args, "preset", None):
        args.overrides.append(f"run.preset={json.dumps(args.preset)}")
    try:
        with interrupts.installed():
            return handlers[args.command](args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (RuntimeError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except interrupts.Interrupted as exc:
        print(f"interrupted ({signal.Signals(exc.signum).name}): {exc.what}", file=sys.stderr)
        return exc.exit_code


def cmd_run(args: argparse.Namespace) -> int:
    from taichi_dem.config import load_config
    from taichi_dem.pipeline import console, default_run_folder
    from taichi_dem.stages import run

    overrides = list(args.overrides) + _import_overrides(args)
    if args.input is not None:
        overrides.append(f"run.input={json.dumps(str(args.input.resolve()))}")
    for key, value in (("run.seed", args.seed), ("run.replicas", args.replicas), ("backend.arch", args.arch),
                       ("backend.precision", args.precision), ("backend.threads", args.threads)):
        if value is not None:
            overrides.append(f"{key}={value!r}" if isinstance(value, str) else f"{key}={value}")
    cfg = load_config(args.config, overrides)
    folder = args.out or default_run_folder(cfg)
    try:
        run(cfg, folder, overwrite=args.overwrite, resume=args.resume, source=str(args.config or "quickstart"),
            argv=["taichi-dem", *args.argv])
    except interrupts.Interrupted as exc:
        raise interrupts.Interrupted(exc.signum, _resume_hint(folder, args.argv, exc.what)) from None
    console.print(f"run complete: {folder}")
    return 0


def _resume_hint(folder: Path, argv: list[str], saved: str) -> str:
    """What an interrupted run kept (its completed stages; `saved`: what the stage in progress
    saved, if it says), and the command (`argv`: the run's arguments) that continues it."""
    try:
        stages = [s["name"] for s in json.loads((folder / "manifest.json").read_text())["stages"] if s.get("completed")]
    except (OSError, ValueError, KeyError):
        stages = []
    kept = f"{folder} keeps the completed stages {stages}" if stages else f"{folder} holds no completed stage yet"
    if saved.startswith("saved "):
        kept += f" and {saved}"
    again = [a for a in argv if a not in ("--overwrite", "--resume")]
    again += [] if "--out" in again else ["--out", str(folder)]
    return f"{kept}; continue with: taichi-dem {shlex.join(again)} --resume"


def cmd_validate(args: argparse.Namespace) -> int:
    """The resolved config, after every check `run` makes before its first stage (the time-step
    checks start the backend when a DEM stage is listed); with --explain the model instead
    (`preflight.explain`)."""
    from taichi_dem.backend import init_backend
    from taichi_dem.config import config_to_toml, load_config

    cfg = load_config(args.config, args.overrides)
    preflight.check(cfg, args.config)
    if any(s in cfg.run.stages for s in preflight.DEM_STAGES):
        b = cfg.backend
        init_backend(b.arch, b.precision, b.threads, b.offline_cache, b.cache_dir)
        preflight.check_time_step(cfg, args.config)
    if args.explain:
        print("\n".join(preflight.explain(cfg)))
    else:
        print(config_to_toml(cfg), end="")
    return 0


def cmd_analyze(args: argparse.Namespace) -> int:
    """Analyse a state with the [analysis] section of the run's config (a run folder) or of the
    defaults (a state file), with --set overrides."""
    import shutil

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from taichi_dem.analysis import analyze, settings
    from taichi_dem.backend import init_backend
    from taichi_dem.config import ConfigError, config_to_dict, validate_config
    from taichi_dem.files import write_json
    from taichi_dem.pipeline import RunFolderError, latest_state
    from taichi_dem.snapshot import StateFileError, load_snapshot

    source = Path(args.state)
    outside = [o for o in args.overrides if not o.strip().startswith("analysis.")]
    if outside:
        raise ConfigError("--set", [f"{o!r}: analyze takes only [analysis] keys (analysis.KEY=VALUE)" for o in outside])
    state = latest_state(source)
    manifest = source / "manifest.json"
    raw = json.loads(manifest.read_text())["config"] if source.is_dir() and manifest.exists() else {}
    cfg = validate_config(raw, str(source), args.overrides)
    snap = load_snapshot(state)
    if snap.n == 0:
        raise StateFileError(f"{state}: holds no particles; nothing to analyse")
    out = args.out or (source / "analysis" if source.is_dir() else state.with_name(f"{state.stem}_analysis"))
    if out.exists() and any(out.iterdir()):
        if not args.overwrite:
            raise RunFolderError(f"{out} exists and is not empty; pass --overwrite to replace it or --out DIR")
        shutil.rmtree(out)
    b = cfg.backend
    init_backend(args.arch or b.arch, args.precision or b.precision, args.threads if args.threads is not None
                 else b.threads, b.offline_cache, b.cache_dir)
    with Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                  disable=not cfg.analysis.pore_sizes, transient=True) as progress:
        task = progress.add_task("pore sizes (fraction of the grid)", total=1.0)
        try:
            results = analyze(snap, out, settings(cfg.analysis, cfg.contact.contact_shell),
                              lambda f: progress.update(task, completed=f))
        except ValueError as exc:  # what the state cannot give: name it
            raise ValueError(f"{state}: {exc}") from None
    write_json(out / "results.json", {"state": str(state), "analysis": config_to_dict(cfg.analysis), **results})
    print(f"{out}: porosity {results['porosity']['porosity']:.4f}, mean coordination "
          f"{results['coordination']['mean']['total']:.3f}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from taichi_dem.analysis.vtk_io import export_vtk
    from taichi_dem.lammps_data import write_data
    from taichi_dem.pipeline import latest_state
    from taichi_dem.snapshot import load_snapshot

    if args.vtk is None and args.lammps is None:
        print("error: export needs --vtk DIR and/or --lammps FILE.data", file=sys.stderr)
        return EXIT_USAGE
    from taichi_dem.config import ContactSection

    snap = load_snapshot(latest_state(args.state))
    if args.vtk is not None:
        for path in export_vtk(snap, args.vtk):
            print(path)
    if args.lammps is not None:
        print(write_data(snap, args.lammps, atom_style=args.atom_style, units=args.units, density=args.density,
                         radius=args.radius, contact_shell=ContactSection().contact_shell))
    return 0


def cmd_project(args: argparse.Namespace) -> int:
    """`analysis.mixing.project_state` of a state along --direction, into --out."""
    from taichi_dem.analysis.mixing import project_state
    from taichi_dem.backend import init_backend
    from taichi_dem.config import BackendSection, ConfigError, ProjectionSection
    from taichi_dem.files import write_json
    from taichi_dem.pipeline import latest_state
    from taichi_dem.snapshot import load_snapshot

    from pydantic import ValidationError

    try:
        direction = tuple(float(v) for v in args.direction.split(","))
        section = ProjectionSection(target="state", direction=direction, pixel=args.pixel, psi=args.psi)
    except (ValueError, ValidationError, TypeError) as exc:
        errors = exc.errors() if isinstance(exc, ValidationError) else []
        lines = [f"--{'.'.join(map(str, e['loc'])) or 'direction'}: {e['msg']}" for e in errors] or \
            [f"--direction {args.direction!r}: expected three numbers x,y,z"]
        raise ConfigError("command line", lines) from None
    source = Path(args.state)
    state = latest_state(source)
    snap = load_snapshot(state)
    out = args.out or (source / "projection" if source.is_dir() else state.with_name(f"{state.stem}_projection"))
    b = BackendSection()
    init_backend(args.arch or b.arch, args.precision or b.precision, args.threads if args.threads is not None
                 else b.threads, b.offline_cache, b.cache_dir)
    results = project_state(snap, out, direction=section.direction, pixel=section.pixel, psi=section.psi,
                            contact_factor=section.contact_factor, attenuation_length=section.attenuation_length)
    write_json(out / "results.json", {"state": str(state), **results})
    print(f"{out}: {results['particles']} of {snap.n} particles accessible (psi {section.psi:g}), 2D coordination "
          f"{results['coordination']:.3f}, 2D c_Het {results['c_het']:.3f} ({results['c_het_normalised']:.3f} of it)")
    return 0


def cmd_mixing(args: argparse.Namespace) -> int:
    """`analysis.mixing.calibrate` a study, or `estimate` from measured particles."""
    from taichi_dem.analysis.mixing import calibrate, estimate

    if args.mixing_command == "calibrate":
        fit = calibrate(args.study, args.seeds)["c_het_3d"]
        c, rms = fit["coefficients"], fit["residual_rms"]
        print(f"{args.study / 'mixing_calibration.json'}: c_Het,3D = {c[0]:.4f} + {c[1]:.4f} x + {c[2]:.4f} x^2, "
              f"x = c_Het,2D / c_2D ({fit['points']} projections, residual {rms:.3f})")
        return 0
    result = estimate(args.measured, args.calibration)
    print(json.dumps(result, indent=2))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """Expand and check the sweep file, then run its points (`taichi_dem.sweep.run_sweep`)."""
    from taichi_dem.pipeline import console
    from taichi_dem.sweep import load_sweep, run_sweep

    if args.workers is not None and args.workers < 1:
        print(f"error: --workers {args.workers}: at least 1", file=sys.stderr)
        return EXIT_USAGE
    plan = load_sweep(args.sweep)
    bad = [p for p in plan.points if p.error]
    if args.dry_run:
        for p in plan.points:
            print(f"{p.key}: {p.error or 'ok'}")
        return EXIT_USAGE if bad else 0
    out = args.out or Path("outputs") / args.sweep.stem
    logging.getLogger("taichi_dem").setLevel(logging.INFO)
    try:
        status = run_sweep(plan, out, scheduler=args.scheduler, cluster=args.cluster, workers=args.workers,
                           resume=args.resume)
    except interrupts.Interrupted as exc:
        again = [a for a in args.argv if a != "--resume"] + ([] if "--out" in args.argv else ["--out", str(out)])
        raise interrupts.Interrupted(exc.signum, f"{out} keeps the finished points; the interrupted ones continue "
                                                 f"from their checkpoints with: taichi-dem {shlex.join(again)} --resume"
                                     ) from None
    failed = sorted(k for k, s in status.items() if s["status"] == "failed")
    console.print(f"sweep {out}: {len(status) - len(failed)} of {len(status)} points done; table {out / 'sweep.csv'}")
    for key in failed:
        console.print(f"  failed: {key}: {status[key]['error']}")
    return EXIT_FAILURE if failed else 0


def cmd_sweep_report(args: argparse.Namespace) -> int:
    from taichi_dem.analysis.sweep_report import write_report
    from taichi_dem.sweep import SweepError

    if not (args.folder / "sweep.json").exists():
        raise SweepError(f"{args.folder}: no sweep.json; not a sweep folder")
    for path in write_report(args.folder):
        print(path)
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    """A data file read as `run.input` reads one ([run.import] and contact.contact_shell from
    the options and --set), saved as a state .npz."""
    from taichi_dem.config import validate_config
    from taichi_dem.inputs import read_data_file
    from taichi_dem.snapshot import save_snapshot

    cfg = validate_config({}, "command line", [*args.overrides, *_import_overrides(args)])
    snap = read_data_file(args.data, cfg.run.import_, cfg.contact.contact_shell)
    save_snapshot(snap, args.out)
    types = ", ".join(f"{t}:{c}" for t, c in snap.meta.get("types", {}).items())
    print(f"{args.out}: {snap.n} particles (types {types}; {cfg.run.import_.radius} diameters), {snap.n_bonds} "
          f"bonds ({cfg.run.import_.bonds}), box {snap.box.tolist()} m")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    import taichi as ti

    from taichi_dem.backend import available_archs, default_cache_dir

    print(f"taichi-dem {__version__}")
    print(f"taichi     {'.'.join(map(str, ti.__version__))}")
    print(f"python     {sys.version.split()[0]}")
    print(f"backends   {', '.join(available_archs())}")
    print(f"cache      {default_cache_dir()}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    script = Path(__file__).resolve().parent.parent / "benchmarks" / f"{args.name}.py"
    if not script.exists():
        script = Path("benchmarks") / f"{args.name}.py"
    if not script.exists():
        print(f"error: no benchmark {args.name!r} (looked for benchmarks/{args.name}.py in the source tree "
              "and the current folder)", file=sys.stderr)
        return EXIT_USAGE
    sys.argv = [str(script), *args.args]
    runpy.run_path(str(script), run_name="__main__")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

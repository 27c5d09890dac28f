"""Command line: `jaxbed demo | run | show | scenes | bench | plot | calibrate` (also `python -m jaxbed`)."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from pathlib import Path

from .bed import BedPreparationError
from .calibration.config import run_calibration
from .config import precision_scope
from .driver import measure_compile, run_scene
from .estimate import measure_scale
from .io import RunFileError, check_complete
from .metrics import describe_intrusion
from .plot import plot_run
from .scenarios.derksen.compare import plot_compare
from .scenarios.derksen.sweep import PARAMETERS, plot_sweep
from .scene import SceneError, builtin_scenes, load_scene, preview_scene

EXIT_OK, EXIT_RUN_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _error(message: str) -> int:
    print(f"jaxbed: error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _report(report) -> int:
    res = report.results
    print(f"\n{report.status}: {report.step}/{report.n_steps} steps in {report.wall_s:.1f} s "
          f"(compile {report.compile_s:.1f} s, {res.get('mlups', 0):.2f} MLUPS) -> {report.path}")
    for key in ("decay_rate_error", "profile_error"):
        if key in res:
            print(f"  {key} = {res[key]:+.3e} (against the analytic solution)")
    if "impact_reynolds" in res:
        print("  " + describe_intrusion(res))
    if report.message:
        print(f"  {report.message}", file=sys.stderr)
    if report.status == "interrupted":
        if report.checkpoint is not None:
            print(f"  checkpoint: {report.checkpoint} (continue with --resume {report.checkpoint})")
        return 128 + int(report.signal or 2)  # 130 for Ctrl-C, 143 for SIGTERM
    return EXIT_OK if report.ok or report.status == "paused" else EXIT_RUN_FAILED


def memory_problem(needed: int) -> str | None:
    """Why a scene whose arrays take `needed` bytes cannot run on this machine (None if it may): more
    than its physical memory."""
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not a POSIX system: no check
        return None
    if needed > total:
        return (f"the scene needs {needed / 2**30:.4g} GiB for its lattice populations alone, more than this "
                f"machine's {total / 2**30:.4g} GiB of memory; reduce the domain or the resolution (dx, "
                "cells_per_diameter), or run it on a larger machine")
    return None


def _scene_bytes(scene) -> int:
    """Bytes of a resolved scene's (or a derksen preview's) largest arrays, the populations."""
    if hasattr(scene, "memory"):
        return scene.memory()["populations"]
    return scene.population_bytes if scene.fluid.enabled else 0  # a dry run has no lattice


def cmd_scenes(args) -> int:
    scenes = builtin_scenes()
    width = max(map(len, scenes), default=0)
    for name, description in scenes.items():
        print(f"{name:{width}s}  {description}")
    return EXIT_OK


def cmd_show(args) -> int:
    """The resolved scene; a scenario scene (derksen) is previewed without building its bed, with an
    estimate of its run time on this machine (`jaxbed.estimate`; --measure rescales it)."""
    scale = 1.0
    if args.measure:
        scale = measure_scale()
        print(f"measured: a 64^3 regularized fluid step runs {scale:.3g}x the RESULTS.md time now",
              file=sys.stderr if args.toml else sys.stdout)
    scene = preview_scene(args.scene, args.set, scale=scale)
    too_big = memory_problem(_scene_bytes(scene))
    if too_big:
        return _error(too_big)
    if args.toml:  # standard output is the TOML alone (`jaxbed show X --toml > x.toml`); the summary to stderr
        print(scene.summary(), file=sys.stderr)
        print(scene.to_toml())
    else:
        print(scene.summary())
    if args.compile:
        out = sys.stderr if args.toml else sys.stdout
        print("compiling (building the scene first) ...", file=out, flush=True)
        full = load_scene(args.scene, args.set)
        with precision_scope(full.numerics.precision):
            measured = measure_compile(full)
        chunks = ", ".join(f"{n} x {every} steps: {seconds:.1f} s" for n, every, seconds in measured["chunks"])
        print(f"  compile    {measured['total_s']:.1f} s measured on this machine ({chunks}; initial record "
              f"{measured['record_s']:.1f} s); build {measured['build_s']:.1f} s", file=out)
    return EXIT_OK


def check_run_paths(scene: str, out: Path | None, checkpoint, resume) -> str | None:
    """Why the run's output paths cannot be used (None if they can), decided before anything is built:
    the run file and the checkpoint must be two files, neither the scene file nor (for the run file)
    the restart file being resumed; their folders are created here and must be writable; the restart
    file must exist and be a whole HDF5 file. A restart file may be resumed and rewritten as the
    checkpoint (`--resume ck.h5 --checkpoint ck.h5`)."""
    named = {"--out": out, "--checkpoint": checkpoint, "--resume": resume}
    paths = {flag: Path(p).expanduser().resolve() for flag, p in named.items() if p}
    scene_file = Path(scene).expanduser()
    if scene_file.is_file():
        for flag in ("--out", "--checkpoint"):
            if paths.get(flag) == scene_file.resolve():
                return f"{flag} {named[flag]} is the scene file itself; choose another path (run files are HDF5)"
    for a, b in (("--out", "--checkpoint"), ("--out", "--resume")):
        if a in paths and paths.get(a) == paths.get(b):
            return (f"{a} and {b} are the same file ({named[a]}): the run would overwrite it; give the run file "
                    "and the restart file different paths")
    if "--resume" in paths:
        if not paths["--resume"].is_file():
            return f"--resume {resume}: no such file"
        try:
            check_complete(paths["--resume"], "checkpoint")
        except RunFileError as err:
            return f"--resume {err}"
    for flag in ("--out", "--checkpoint"):
        if flag not in paths:
            continue
        if paths[flag].is_dir():
            return f"{flag} {named[flag]} is a folder; give a file path"
        folder = paths[flag].parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            return f"{flag} {named[flag]}: cannot create its folder {folder} ({err.strerror or err})"
        if not os.access(folder, os.W_OK):
            return f"{flag} {named[flag]}: its folder {folder} is not writable"
    return None


def cmd_run(args) -> int:
    early = check_run_paths(args.scene, Path(args.out) if args.out else None, args.checkpoint, args.resume)
    if early:
        return _error(early)
    too_big = memory_problem(_scene_bytes(preview_scene(args.scene, args.set)))  # before a bed is built
    if too_big:
        return _error(too_big)
    scene = load_scene(args.scene, args.set)
    for w in scene.warnings:
        print(f"warning: {w}", file=sys.stderr)
    out = Path(args.out or f"{scene.name}.h5")
    late = None if args.out else check_run_paths(args.scene, out, args.checkpoint, args.resume)
    if late:
        return _error(late)
    with precision_scope(scene.numerics.precision):
        report = run_scene(scene, out, checkpoint=args.checkpoint, resume=args.resume, progress=not args.quiet,
                           max_wall_s=args.max_wall)
    code = _report(report)
    if report.in_flight:  # a second Ctrl-C: all is written; do not wait for the abandoned chunk to finish
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    if args.plot:
        for p in plot_run(out):
            print(f"  plot: {p}")
    return code


def cmd_demo(args) -> int:
    """The embedded default job: the two analytic fluid scenes, then a miniature Derksen intrusion
    (a short cylinder falling into a 47-sphere bed; the built-in `derksen_mini`, `MINI_CASE`).
    `--quick`: only the Derksen intrusion, 600 steps (to first contact and a little beyond)."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mini = [f"run.bed_cache='{(out / 'bed-cache').as_posix()}'"]
    if args.quick:
        mini += ["run.steps=600", "run.records=30", "run.fields=2"]
    jobs = [("derksen_mini", "derksen_mini", mini)]
    if not args.quick:
        jobs = [("taylor_green", "taylor_green", ["run.field_interval=0.0325"]), ("poiseuille", "poiseuille", []),
                *jobs]
    code = EXIT_OK
    for name, source, overrides in jobs:
        if name == "derksen_mini":
            print("\npreparing the miniature Derksen bed (dry settling, cached in the output folder) ...")
        scene = load_scene(source, overrides)
        print(f"\n== {name}: {scene.description}")
        report = run_scene(scene, out / f"{name}.h5", progress=not args.quiet)
        code = max(code, _report(report))
        for p in plot_run(report.path):
            print(f"  plot: {p}")
    return code


def cmd_plot(args) -> int:
    missing = [r for r in args.runs if not Path(r).exists()]
    if missing:
        return _error(f"run file {missing[0]} does not exist")
    times = None
    if args.times:
        try:
            times = [float(v) for v in args.times.split(",")]
        except ValueError:
            return _error(f"--times {args.times!r}: expected comma-separated times in s, e.g. 0.01,0.02")
    try:
        if args.sweep and args.compare:
            return _error("--sweep and --compare: choose one")
        if args.compare:
            print(plot_compare(args.runs, args.out or Path(args.runs[0]).parent))
            return EXIT_OK
        if args.sweep:
            if args.sweep not in PARAMETERS:
                return _error(f"--sweep {args.sweep!r}: valid parameters are {', '.join(PARAMETERS)}")
            print(plot_sweep(args.runs, args.sweep, args.out or Path(args.runs[0]).parent))
            return EXIT_OK
        for run in args.runs:
            for p in plot_run(run, args.out, times=times):
                print(p)
    except (ValueError, OSError) as err:
        return _error(str(err))
    return EXIT_OK


BENCHMARKS = ("fluid", "coupled", "contacts", "physics", "calibration", "tradeoff", "stability", "reproduction")


def cmd_bench(args) -> int:
    if args.what not in BENCHMARKS:
        return _error(f"bench {args.what!r} is not available; valid: {', '.join(BENCHMARKS)}")
    importlib.import_module(f".bench.{args.what}", __package__).main(args.rest)
    return EXIT_OK


def cmd_calibrate(args) -> int:
    """Fit contact parameters to measured outcomes (a calibration TOML file; `jaxbed.calibration.config`)."""
    if not Path(args.config).exists():
        return _error(f"calibration file {args.config} does not exist")

    try:
        with precision_scope("float64"):  # gradients and fits in float64 (float32 scenes keep their dtype)
            result = run_calibration(args.config, progress=not args.quiet)
    except ValueError as err:
        return _error(str(err))
    except FloatingPointError as err:
        print(f"jaxbed: calibration failed: {err}", file=sys.stderr)
        return EXIT_RUN_FAILED
    print(result.summary())
    return EXIT_OK


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxbed", description="Differentiable particle-resolved solid–liquid "
                                "simulation (lattice Boltzmann + immersed boundaries) in JAX.")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="run the embedded default scenes and print their errors")
    d.add_argument("--out", default="jaxbed-demo", help="output folder (default: ./jaxbed-demo)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.add_argument("--quick", action="store_true", help="only the Derksen intrusion, 600 steps (about a minute)")
    d.set_defaults(func=cmd_demo)

    r = sub.add_parser("run", help="run a scene file or built-in scene")
    r.add_argument("scene", help="path to a scene TOML file, or a built-in scene name (see `jaxbed scenes`)")
    r.add_argument("--out", help="run file (HDF5); default <scene name>.h5")
    r.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value, e.g. --set numerics.tau=0.55 (repeatable)")
    r.add_argument("--checkpoint", help="write a restart file here at the end (or when stopped)")
    r.add_argument("--resume", help="continue from this restart file (with the --out of the run's earlier part, "
                                    "that run file is continued; with another --out it holds the resumed part)")
    r.add_argument("--max-wall", type=float, metavar="SECONDS",
                   help="pause after the chunk that passes this wall time (with --checkpoint: continue later "
                        "with --resume)")
    r.add_argument("--plot", action="store_true", help="write the plots next to the run file")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("show", help="print the resolved scene with its lattice figures and warnings")
    s.add_argument("scene")
    s.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    s.add_argument("--toml", action="store_true",
                   help="print the resolved scene as TOML on standard output (the summary goes to standard error)")
    s.add_argument("--measure", action="store_true", help="time a few fluid steps of a 64^3 lattice first and "
                   "rescale the run-time estimate of a derksen scene by it")
    s.add_argument("--compile", action="store_true", help="also build the scene (a derksen bed is prepared or read "
                   "from its cache) and compile what its run compiles, without running it: the measured compile "
                   "time per distinct chunk")
    s.set_defaults(func=cmd_show)

    sc = sub.add_parser("scenes", help="list the built-in scenes")
    sc.set_defaults(func=cmd_scenes)

    pl = sub.add_parser("plot", help="plot run files (with the figures of the scenario that made the scene: the "
                        "paper's panels for a Derksen run), or a "
                        "sweep of depth and final angle over several runs (--sweep), or several runs' histories "
                        "overlaid (--compare)")
    pl.add_argument("runs", nargs="+", metavar="run.h5")
    pl.add_argument("--out", help="folder for the figures (default: next to the (first) run file)")
    pl.add_argument("--sweep", metavar="PARAMETER", help="plot s and Psi_inf of all the run files against "
                    "mu_ab, mu_bb or gamma (runs sharing a value are realizations: mean and std)")
    pl.add_argument("--compare", action="store_true", help="overlay the Fig. 4 panels (z_a, u_za, psi against "
                    "t|u_zi|/d_a) of all the run files in one figure, compare_history.png")
    pl.add_argument("--times", help="mid-plane velocity figures at these times, comma-separated, in s "
                    "(default: four spread over the run)")
    pl.set_defaults(func=cmd_plot)

    b = sub.add_parser("bench", help="benchmarks (`jaxbed bench WHAT --help`; WHAT: " + ", ".join(BENCHMARKS) + ")")
    b.add_argument("what", help="which benchmark: " + ", ".join(BENCHMARKS))
    b.add_argument("rest", nargs=argparse.REMAINDER, help="arguments of the benchmark")
    b.set_defaults(func=cmd_bench)

    c = sub.add_parser("calibrate", help="fit friction (and other contact parameters) to measured depths, "
                       "angles or z_a(t) curves by gradient")
    c.add_argument("config", help="calibration TOML file (format: jaxbed.calibration.config)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=cmd_calibrate)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except (SceneError, BedPreparationError, RunFileError) as err:
        return _error(str(err))
    except (FileNotFoundError, IsADirectoryError, PermissionError) as err:
        return _error(str(err))
    except KeyboardInterrupt:
        print("\njaxbed: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

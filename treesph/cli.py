"""The ``treesph`` command line: ``treesph run PARAMS.toml`` and ``treesph info SNAPSHOT``.

    treesph run PARAMS.toml [--output DIR] [--set section.key=value ...] [--threads N]
    treesph run run.param ...        (a GADGET-2 parameter file, via treesph.gadget_params)
    treesph run --restart DIR [PARAMS.toml] [--set ...]   (continue from DIR/restart/)
    treesph info SNAPSHOT
    treesph convert-params RUN.param > run.toml
    treesph render SNAPSHOT [--field density] [-o out.png]
    treesph profile SNAPSHOT [--field density] [--kind radial|cylindrical] [-o out.png]
    treesph movie OUTDIR [--field density] [-o FRAMEDIR] [--movie run.gif]
    treesph plot-energy OUTDIR;  treesph track OUTDIR --ids ...
    treesph validate [--smoke | --quick | --full] [--output DIR]
    treesph --version

Logging goes to stderr through the ``treesph`` logger (INFO). A progress bar over simulation
time is shown only when stderr is a terminal. Bad input (an unknown or invalid parameter, a
missing file) prints one line and exits with status 2; an error during a run (e.g. a
timestep below dt_min) prints one line and exits with status 1. See docs/running.md.
SIGTERM or SIGINT stops a run at its next synchronised time with a checkpoint and exit status 3
(docs/restarts.md); ``--restart DIR`` continues it.

``convert-params`` prints the TOML equivalent of a GADGET-2 parameter file on stdout (and only
that: the ignored keys and the mapping's notes are log lines on stderr); the TOML loads to the
same configuration as ``treesph run RUN.param`` (docs/gadget_interop.md).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

from . import __version__

__all__ = ["main"]

log = logging.getLogger("treesph")

EXIT_OK = 0
EXIT_RUN_ERROR = 1
EXIT_BAD_INPUT = 2
EXIT_CHECKPOINTED = 3  # stopped by SIGTERM/SIGINT after writing a checkpoint


class _Formatter(logging.Formatter):
    """"treesph: message" for INFO, "treesph: warning: message" above."""

    def format(self, record):
        msg = record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"treesph: {record.levelname.lower()}: {msg}"
        return f"treesph: {msg}"


def _setup_logging(quiet: bool) -> logging.Handler:
    for h in list(log.handlers):
        if getattr(h, "_treesph_cli", False):
            log.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler._treesph_cli = True
    handler.setFormatter(_Formatter())
    log.addHandler(handler)
    log.setLevel(logging.WARNING if quiet else logging.INFO)
    log.propagate = False
    return handler


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    if isinstance(exc, FileNotFoundError) and exc.filename is not None:
        text = f"{exc.filename}: {exc.strerror or 'file not found'}"
    return " ".join(text.split())  # one line, whatever the message held


def _fail(code: int, exc: BaseException) -> int:
    print(f"treesph: error: {_one_line(exc)}", file=sys.stderr)
    return code


def _numba_cache_empty() -> bool:
    from ._jit import CACHE_DIR

    try:
        with os.scandir(CACHE_DIR) as it:
            return next(it, None) is None
    except (FileNotFoundError, NotADirectoryError):
        return True


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="treesph",
        description="treesph: a TreeSPH code in the style of GADGET-2 (Python + Numba).")
    ap.add_argument("--version", action="version", version=f"treesph {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    run = sub.add_parser(
        "run", help="run a simulation from a TOML parameter file",
        description="Run a simulation: writes DIR/snapshot_NNN.hdf5 at the output times and "
                    "DIR/diagnostics.csv (see docs/running.md).")
    run.add_argument("params", metavar="PARAMS.toml", nargs="?",
                     help="parameter file: TOML, or a GADGET-2 parameter file (run.param)")
    run.add_argument("--restart", metavar="DIR",
                     help="continue the run whose output folder is DIR from its checkpoint "
                          "(DIR/restart/checkpoint.hdf5); PARAMS, if given, must match it")
    run.add_argument("--output", "-o", metavar="DIR", help="output folder (overrides output.dir)")
    run.add_argument("--set", dest="overrides", action="append", default=[],
                     metavar="SECTION.KEY=VALUE",
                     help="override one parameter (repeatable), e.g. --set gravity.theta=0.7")
    run.add_argument("--threads", type=int, metavar="N",
                     help="Numba threads (overrides run.threads; 0 = all cores)")
    run.add_argument("--quiet", "-q", action="store_true", help="log warnings and errors only")
    run.add_argument("--no-progress", action="store_true", help="never show a progress bar")

    info = sub.add_parser("info", help="print a summary of a snapshot",
                          description="Print a summary of a snapshot (GADGET-style HDF5).")
    info.add_argument("snapshot", metavar="SNAPSHOT", help="snapshot file")

    conv = sub.add_parser(
        "convert-params", help="print a GADGET-2 parameter file as treesph TOML",
        description="Print the treesph TOML equivalent of a GADGET-2 parameter file on stdout "
                    "(treesph convert-params run.param > run.toml); ignored keys and notes "
                    "are logged on stderr.")
    conv.add_argument("param", metavar="RUN.param", help="GADGET-2 parameter file")
    conv.add_argument("--quiet", "-q", action="store_true", help="log warnings and errors only")

    ren = sub.add_parser(
        "render", help="render an SPH image of a snapshot to PNG",
        description="Project (or slice) a snapshot's particles with the SPH kernel onto a "
                    "grid and write a PNG with a colour bar in physical units (docs/rendering.md)."
                    " Collisionless particles get smoothing lengths from their neighbours.")
    ren.add_argument("snapshot", metavar="SNAPSHOT", help="snapshot file")
    ren.add_argument("--field", default="density",
                     help="density (default) or a dataset name, e.g. InternalEnergy, "
                          "Velocities_z")
    ren.add_argument("--axis", default="z", choices=("x", "y", "z"), help="line of sight")
    ren.add_argument("--width", help="image width, e.g. 10 or '10 kpc' (default: the extent)")
    ren.add_argument("--center", help="image centre 'x,y,z' (default: the centre of mass)")
    ren.add_argument("--kind", default="projection", choices=("projection", "slice"))
    ren.add_argument("--resolution", type=int, default=512, help="pixels per side")
    ren.add_argument("--ptype", help="particle type: a number, a name or 'all' (default: gas "
                                     "if any, else all)")
    ren.add_argument("--cmap", default="viridis")
    ren.add_argument("--linear", action="store_true", help="linear colour scale (default log)")
    ren.add_argument("--vmin", type=float)
    ren.add_argument("--vmax", type=float)
    ren.add_argument("-o", "--output", metavar="PNG", help="output file (default "
                                                          "SNAPSHOT_FIELD.png)")
    ren.add_argument("--quiet", "-q", action="store_true", help="log warnings and errors only")

    pe = sub.add_parser(
        "plot-energy", help="plot a run's energies from OUTDIR/diagnostics.csv",
        description="Plot kinetic, thermal, potential and total energy and the relative "
                    "energy error against time from a run's diagnostics.csv.")
    pe.add_argument("outdir", metavar="OUTDIR", help="a run's output folder (or its CSV)")
    pe.add_argument("-o", "--output", metavar="PNG", help="output file (default "
                                                          "OUTDIR/energy.png)")

    tr = sub.add_parser(
        "track", help="follow particles through a run's snapshots by ParticleIDs",
        description="Write the time series (position, velocity, and for gas density, u, h, "
                    "entropy, temperature) of chosen particles through every snapshot of a "
                    "run folder as CSV (see treesph.track).")
    tr.add_argument("outdir", metavar="OUTDIR", help="a run's output folder")
    tr.add_argument("--ids", type=int, nargs="+", required=True, help="ParticleIDs to follow")
    tr.add_argument("-o", "--output", metavar="CSV", help="output file (default "
                                                          "OUTDIR/tracks.csv)")
    tr.add_argument("--base", default="snapshot", help="snapshot file stem (default snapshot)")

    pr = sub.add_parser(
        "profile", help="plot a radial or cylindrical profile of a snapshot",
        description="Bin a snapshot's particles in spherical shells (radial) or annuli about "
                    "an axis (cylindrical) and plot a field's profile with units from the "
                    "snapshot (docs/rendering.md).")
    pr.add_argument("snapshot", metavar="SNAPSHOT", help="snapshot file")
    pr.add_argument("--field", default="density",
                    help="density (shell density; Sigma for cylindrical), enclosed_mass, v_r, "
                         "v_phi, v_R, scale_height, count, sph_density, or a dataset, e.g. "
                         "InternalEnergy, Velocities_z")
    pr.add_argument("--kind", default="radial", choices=("radial", "cylindrical"))
    pr.add_argument("--bins", type=int, default=32, help="number of bins (default 32)")
    pr.add_argument("--r-min", help="inner radius, e.g. 0.01 or '10 pc' (default: the "
                                    "smallest, or 0 with --linear)")
    pr.add_argument("--r-max", help="outer radius (default: the largest)")
    pr.add_argument("--linear", action="store_true", help="linear bins (default logarithmic)")
    pr.add_argument("--center", "--centre", dest="center",
                    help="centre 'x,y,z' (default: the centre of mass)")
    pr.add_argument("--axis", default="z",
                    help="cylindrical axis: x, y, z, L (the angular momentum) or 'ax,ay,az'")
    pr.add_argument("--z-max", help="cylindrical: keep |z| <= z_max only")
    pr.add_argument("--weights", default="mass", choices=("mass", "volume", "none"),
                    help="weighting of a field's mean and percentiles")
    pr.add_argument("--ptype", help="particle type: a number, a name or 'all' (default: gas "
                                    "if any, else all)")
    pr.add_argument("-o", "--output", metavar="PNG", help="output file (default "
                                                          "SNAPSHOT_profile_FIELD.png)")
    pr.add_argument("--json", metavar="JSON", help="also write the profile as JSON")
    pr.add_argument("--quiet", "-q", action="store_true", help="log warnings and errors only")

    mv = sub.add_parser(
        "movie", help="render one frame per snapshot of a run, on one colour scale",
        description="Render every snapshot of a run folder as a numbered PNG frame "
                    "(frame_0000.png, ...) with one colour scale and one frame for all, and "
                    "print the ffmpeg command that makes a movie of them (docs/rendering.md).")
    mv.add_argument("outdir", metavar="OUTDIR", help="a run's output folder")
    mv.add_argument("--field", default="density",
                    help="density (default) or a dataset name, e.g. InternalEnergy")
    mv.add_argument("--axis", default="z", choices=("x", "y", "z"), help="line of sight")
    mv.add_argument("--width", help="frame width, e.g. 10 or '10 kpc' (default: the first "
                                    "snapshot's extent)")
    mv.add_argument("--center", "--centre", dest="center",
                    help="frame centre 'x,y,z' (default: the first snapshot's)")
    mv.add_argument("--follow", help="'com' (follow the centre of mass) or ParticleIDs "
                                     "'1,2,3' to keep centred")
    mv.add_argument("--kind", default="projection", choices=("projection", "slice"))
    mv.add_argument("--resolution", type=int, default=512, help="pixels per side")
    mv.add_argument("--ptype", help="particle type (as for render)")
    mv.add_argument("--cmap", default="viridis")
    mv.add_argument("--linear", action="store_true", help="linear colour scale (default log)")
    mv.add_argument("--vmin", type=float)
    mv.add_argument("--vmax", type=float)
    mv.add_argument("--scale", default="ends", choices=("ends", "first", "last", "all"),
                    help="frames that set the colour scale when vmin/vmax are not given")
    mv.add_argument("--base", default="snapshot", help="snapshot file stem (default snapshot)")
    mv.add_argument("--movie", metavar="FILE", help="also write FILE.gif (Pillow) or FILE.mp4 "
                                                    "(if ffmpeg is installed)")
    mv.add_argument("--fps", type=int, default=10, help="frames per second (default 10)")
    mv.add_argument("-o", "--output", metavar="FRAMEDIR",
                    help="frame folder (default OUTDIR/frames_FIELD)")
    mv.add_argument("--quiet", "-q", action="store_true", help="log warnings and errors only")

    va = sub.add_parser(
        "validate", help="run the problem suite against its references and write the report",
        description="Run the problem suite (Sod, Sedov, Noh, advection, Evrard, Kepler and "
                    "Plummer against rebound, disc and ring where their scripts exist), "
                    "compare each with its reference and write validation.md (needs a source "
                    "checkout: it runs analysis/validate.py).")
    mode = va.add_mutually_exclusive_group()
    mode.add_argument("--smoke", action="store_true", help="tiny runs for CI (seconds each)")
    mode.add_argument("--quick", action="store_true", help="small runs, minutes (default)")
    mode.add_argument("--full", action="store_true",
                      help="the published report: the problem files, with speed-against-"
                           "error studies at three resolutions")
    va.add_argument("--output", metavar="DIR", help="report folder (default docs/)")
    va.add_argument("--problems", nargs="+", metavar="NAME", help="a subset of the suite")
    va.add_argument("--keep-others", action="store_true",
                    help="with --problems: keep the other problems' earlier results in the "
                         "report")
    va.add_argument("--quiet", "-q", action="store_true", help="log warnings and errors only")
    return ap


def _is_toml(path: str) -> bool:
    """A .toml file, or any file that parses as TOML; else a GADGET-2 parameter file."""
    if path.endswith(".toml"):
        return True
    from .config import _toml

    try:
        with open(path, "rb") as fh:
            _toml.load(fh)
    except (_toml.TOMLDecodeError, UnicodeDecodeError):
        return False
    except OSError:
        return True  # let load_config report the missing or unreadable file
    return True


def _load_params(path: str, overrides):
    """TOML parameters, or a GADGET-2 parameter file (``run.param``) converted by
    treesph.gadget_params (its notes are logged), then validated with the overrides."""
    from .config import load_config

    if _is_toml(path):
        return load_config(path, overrides)
    from .gadget_params import read_gadget_params

    gp = read_gadget_params(path)
    log.info("%s: a GADGET-2 parameter file", path)
    for note in gp.notes:
        log.info("note: %s", note)
    return load_config(gp.to_treesph_dict(), overrides)


def _restart_sim(args, overrides):
    """The Simulation of ``--restart DIR`` (docs/restarts.md)."""
    from .config import ConfigError
    from .simulation import Simulation

    if args.output is not None:
        raise ConfigError("--output cannot be used with --restart: the run continues in its "
                          f"own folder {args.restart}")
    cfg = _load_params(args.params, overrides) if args.params is not None else None
    return Simulation.from_checkpoint(args.restart, config=cfg,
                                      overrides=overrides if cfg is None else ())


def _cmd_run(args) -> int:
    from .config import ConfigError

    # checked before the kernel modules are imported: importing them may already fill it
    first_run = _numba_cache_empty()
    overrides = list(args.overrides)
    if args.threads is not None:
        overrides.append(f"run.threads={args.threads}")
    from .io import SnapshotError
    from .io.checkpoint import CheckpointError

    try:
        if args.params is None and args.restart is None:
            raise ConfigError("run: give a parameter file PARAMS.toml, or --restart DIR")
        cfg = _load_params(args.params, overrides) if args.restart is None else None
        if first_run:
            log.info("compiling Numba kernels (first run only, ~10 s)…")
        from .simulation import RunInterrupted, Simulation
        from .timestep import TimestepError

        if args.restart is not None:
            sim = _restart_sim(args, overrides)
        else:
            sim = Simulation.from_config(cfg, output_dir=args.output)
    except (ConfigError, CheckpointError, SnapshotError, FileNotFoundError,
            IsADirectoryError, PermissionError) as exc:  # SnapshotError: a bad ics.file
        return _fail(EXIT_BAD_INPUT, exc)

    progress = (not args.no_progress) and sys.stderr.isatty()
    try:
        if progress:
            from tqdm.contrib.logging import logging_redirect_tqdm

            with logging_redirect_tqdm(loggers=[log]):
                summary = sim.run(progress=True)
        else:
            summary = sim.run(progress=False)
    except RunInterrupted as exc:
        print(f"treesph: {exc}; resume with: treesph run --restart {exc.output_dir}",
              file=sys.stderr)
        return EXIT_CHECKPOINTED
    except (TimestepError, OSError) as exc:
        return _fail(EXIT_RUN_ERROR, exc)
    except KeyboardInterrupt:
        print("treesph: interrupted", file=sys.stderr)
        return 130
    if summary.diagnostics:
        log.info("wrote %d snapshot(s) and %s", len(summary.snapshots), summary.diagnostics)
    return EXIT_OK


def _cmd_info(args) -> int:
    from .io import snapshot_summary

    try:
        text = snapshot_summary(args.snapshot)
    except (FileNotFoundError, IsADirectoryError, PermissionError, ValueError, OSError) as exc:
        return _fail(EXIT_BAD_INPUT, exc)
    print(text)
    return EXIT_OK


def _cmd_convert_params(args) -> int:
    from .config import ConfigError, load_config
    from .gadget_params import read_gadget_params

    try:
        gp = read_gadget_params(args.param)  # logs every ignored key (stderr)
        for note in gp.notes:
            log.info("note: %s", note)
        load_config(gp.to_treesph_dict())  # print only what `treesph run` would accept
        text = gp.to_toml(ignored_as_comments=False)  # they are on stderr (logged above)
    except (ConfigError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        return _fail(EXIT_BAD_INPUT, exc)
    sys.stdout.write(text)
    sys.stdout.flush()
    return EXIT_OK


def _cmd_render(args) -> int:
    from .render import render_snapshot

    out = args.output
    if out is None:
        stem = os.path.splitext(args.snapshot)[0]
        out = f"{stem}_{args.field}.png"
    try:
        render_snapshot(args.snapshot, field=args.field, axis=args.axis, width=args.width,
                        center=args.center, kind=args.kind, resolution=args.resolution,
                        out=out, cmap=args.cmap, log=not args.linear, ptype=args.ptype,
                        vmin=args.vmin, vmax=args.vmax)
    except (FileNotFoundError, IsADirectoryError, PermissionError, ValueError, OSError) as exc:
        return _fail(EXIT_BAD_INPUT, exc)
    log.info("wrote %s", out)
    return EXIT_OK


def _cmd_plot_energy(args) -> int:
    from .plots import plot_energy

    try:
        path = plot_energy(args.outdir, args.output)
    except (FileNotFoundError, IsADirectoryError, PermissionError, ValueError, OSError) as exc:
        return _fail(EXIT_BAD_INPUT, exc)
    log.info("wrote %s", path)
    return EXIT_OK


def _cmd_track(args) -> int:
    from .track import track, write_tracks

    out = args.output or os.path.join(args.outdir, "tracks.csv")
    try:
        path = write_tracks(track(args.outdir, args.ids, base=args.base), out)
    except (FileNotFoundError, IsADirectoryError, PermissionError, ValueError, OSError) as exc:
        return _fail(EXIT_BAD_INPUT, exc)
    log.info("wrote %s", path)
    return EXIT_OK


def _cmd_profile(args) -> int:
    from .profiles import profile_snapshot

    out = args.output
    if out is None:
        stem = os.path.splitext(args.snapshot)[0]
        out = f"{stem}_profile_{args.field}.png"
    axis = args.axis
    if "," in axis:
        try:
            axis = [float(v) for v in axis.split(",")]
        except ValueError:
            return _fail(EXIT_BAD_INPUT, ValueError(f"--axis: cannot read {args.axis!r}"))
    try:
        profile_snapshot(args.snapshot, field=args.field, kind=args.kind, bins=args.bins,
                         r_min=args.r_min, r_max=args.r_max, log=not args.linear,
                         centre=args.center, axis=axis, ptype=args.ptype,
                         weights=None if args.weights == "none" else args.weights,
                         z_max=args.z_max, out=out, json_out=args.json)
    except (FileNotFoundError, IsADirectoryError, PermissionError, ValueError, OSError) as exc:
        return _fail(EXIT_BAD_INPUT, exc)
    log.info("wrote %s%s", out, f" and {args.json}" if args.json else "")
    return EXIT_OK


def _cmd_movie(args) -> int:
    from .movie import ffmpeg_command, render_frames

    follow = args.follow
    if follow is not None and follow.strip().lower() != "com":
        try:
            follow = [int(v) for v in follow.replace(",", " ").split()]
        except ValueError:
            return _fail(EXIT_BAD_INPUT, ValueError(
                f"--follow: expected 'com' or ParticleIDs, got {args.follow!r}"))
    try:
        frames = render_frames(args.outdir, field=args.field, axis=args.axis,
                               width=args.width, centre=args.center, kind=args.kind,
                               resolution=args.resolution, vmin=args.vmin, vmax=args.vmax,
                               out=args.output, follow=follow, log=not args.linear,
                               cmap=args.cmap, ptype=args.ptype, scale=args.scale,
                               base=args.base, movie=args.movie, fps=args.fps)
    except (FileNotFoundError, IsADirectoryError, PermissionError, ValueError, OSError) as exc:
        return _fail(EXIT_BAD_INPUT, exc)
    folder = frames[0].parent
    digits = len(frames[0].stem.split("_")[-1])
    log.info("wrote %d frames to %s", len(frames), folder)
    print(" ".join(ffmpeg_command(folder, folder / "movie.mp4", fps=args.fps, digits=digits)))
    return EXIT_OK


def _cmd_validate(args) -> int:
    import runpy
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "analysis" / "validate.py"
    if not script.is_file():
        return _fail(EXIT_BAD_INPUT, FileNotFoundError(
            f"treesph validate runs {script}, which is not there: it needs a source checkout "
            "(pip install -e .)"))
    mod = runpy.run_path(str(script))
    mode = "full" if args.full else "smoke" if args.smoke else "quick"
    try:
        mod["validate"](mode, args.output, args.problems, keep_others=args.keep_others)
    except ValueError as exc:  # a bad mode or problem name, before anything runs
        return _fail(EXIT_BAD_INPUT, exc)
    except (RuntimeError, OSError) as exc:  # a problem failed to run (the report says why)
        return _fail(EXIT_RUN_ERROR, exc)
    return EXIT_OK


def main(argv=None) -> int:
    """Entry point of the ``treesph`` command; returns the exit status."""
    ap = _parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors (status 2)
        return int(exc.code) if isinstance(exc.code, int) else EXIT_BAD_INPUT
    handler = _setup_logging(getattr(args, "quiet", False))
    try:
        if args.command == "run":
            return _cmd_run(args)
        if args.command == "convert-params":
            return _cmd_convert_params(args)
        if args.command == "render":
            return _cmd_render(args)
        if args.command == "plot-energy":
            return _cmd_plot_energy(args)
        if args.command == "validate":
            return _cmd_validate(args)
        if args.command == "track":
            return _cmd_track(args)
        if args.command == "profile":
            return _cmd_profile(args)
        if args.command == "movie":
            return _cmd_movie(args)
        return _cmd_info(args)
    finally:
        log.removeHandler(handler)
        handler.flush()

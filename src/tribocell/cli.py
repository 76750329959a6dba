"""Command line: ``tribocell run | sweep | status | superpose | plot | export`` (SPEC §7).

Exit codes: 0 done (run converged), 1 bad input (message on stderr, no traceback),
2 the run stopped early (its files are still written).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from . import __version__
from .config import ConfigError, load_config

PLOT_KINDS = ("signal", "scan", "snapshot", "animation")


class _InputError(Exception):
    """Bad user input: reported on stderr with exit code 1."""


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"by {signal.Signals(signum).name}")


def _run(args: argparse.Namespace) -> int:
    from .checkpoint import CHECKPOINT_FILE, load_checkpoint

    ck = None
    if args.resume:
        ck = load_checkpoint(args.resume)
        # the checkpoint's own config with the --set overrides, unless a CONFIG is given
        config = (load_config(args.config, args.set) if args.config else ck.config.with_overrides(args.set)).resolve()
        ck.check(config)
        from .study import CHECKPOINT_DIR

        if not args.out and ck.path.parent.name == CHECKPOINT_DIR:
            # a sweep case's state: its run directory is the sweep's to publish
            raise _InputError(f"{str(ck.path)!r} is the checkpoint of a sweep case; rerun the sweep to go on "
                              f"with it, or give --out DIR for a run of its own")
        out = Path(args.out) if args.out else ck.path.parent
        print(f"resuming {str(ck.path)!r} at t/T = {abs(ck.slide) / config.cell.width:.4g} "
              f"({ck.n_steps} steps; it said: {ck.meta['status']})")
    else:
        config = load_config(args.config, args.set).resolve()
        out = Path(args.out) if args.out else Path("runs") / (Path(args.config).stem if args.config else "default")

    from .simulate import simulate  # the numerical core, loaded only when needed
    from .store import summary_dict, write_result

    # a scheduler's SIGTERM (wall-time limit, scancel) stops the run like Ctrl-C: the steps
    # so far and the checkpoint are written, and the exit code is 2
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        result = simulate(config, progress=not args.quiet, checkpoint=out / CHECKPOINT_FILE, resume=ck)
    finally:
        signal.signal(signal.SIGTERM, previous)
    write_result(result, out)
    s = summary_dict(result)
    fmt = lambda x: "n/a (no steady steps)" if x is None else f"{x:.6g}"  # noqa: E731
    print(f"AFC               {fmt(s['afc'])}")
    print(f"P2P-MFC           {fmt(s['p2p'])}")
    print(f"steps             {s['n_steps']}")
    print(f"Newton iterations {s['newton_iterations']}")
    print(f"wall time         {s['wall_seconds']:.1f} s")
    print(f"status            {s['status']}")
    if s["drifting"]:
        passes = result.config.loading.passes
        print(f"warning           the signal still drifts: its last pass differs from the one before by "
              f"{s['afc_drift']:+.3g} in AFC and {s['p2p_drift']:+.3g} in P2P-MFC, so its transient "
              f"outlasts the start of the steady window and AFC and P2P are not those of steady "
              f"sliding: go on with more passes and a later window, e.g. `tribocell run --resume {out} "
              f"--set loading.passes={passes + 2:g} --set loading.steady_from={passes - 1:g}`")
    if s["cavity_closed"]:
        from .cavity import closed_cavity_warning

        d = result.diagnostics
        print(f"warning           {closed_cavity_warning(d['outlines'], d['h_min'], d.get('cavity_contact', 0.0))}")
    print(f"output            {out}")
    return 0 if result.converged else 2


def _plot(args: argparse.Namespace) -> int:
    if args.kind == "scan" or (args.kind == "signal" and _is_study_dir(Path(args.result))):
        return _plot_study(args)
    if args.kind in ("snapshot", "animation"):
        return _plot_fields(args)
    if args.kind != "signal":
        raise _InputError(f"plot kind {args.kind!r} is not yet available (available: signal)")
    from .plot import save_signal_plot
    from .store import PLOT_FILE, read_result

    src = Path(args.result)
    try:
        ds = read_result(src)
    except (FileNotFoundError, OSError, ValueError) as exc:
        raise _InputError(f"cannot read result {str(src)!r}: {exc}") from None
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / PLOT_FILE
    save_signal_plot(ds, out)
    print(f"AFC {ds.attrs.get('afc', float('nan')):.6g}, P2P-MFC {ds.attrs.get('p2p', float('nan')):.6g}, "
          f"status {ds.attrs.get('status', '?')}")
    print(f"wrote {out}")
    return 0


def _read_fields(src: Path):
    """A run's result with its stored displacement fields, or an _InputError."""
    from .store import read_result

    try:
        ds = read_result(src)
    except (FileNotFoundError, OSError, ValueError) as exc:
        raise _InputError(f"cannot read result {str(src)!r}: {exc}") from None
    if "snapshot_u" not in ds:
        ds = _last_state_from_checkpoint(src, ds)
    if "snapshot_u" not in ds:
        raise _InputError(f"{str(src)!r} holds no displacement fields: rerun with --set solver.store_fields=true")
    return ds


def _last_state_from_checkpoint(src: Path, ds):
    """``ds`` with the field of its last step from the run's checkpoint (the state where
    the run ended, e.g. to look at a failure), where the checkpoint belongs to it."""
    import numpy as np

    from .checkpoint import CHECKPOINT_FILE, load_checkpoint

    path = (src if src.is_dir() else src.parent) / CHECKPOINT_FILE
    if not path.is_file():
        return ds
    try:
        ck = load_checkpoint(path)
    except ConfigError:
        return ds
    n = ds.sizes["step"]
    if ck.n_steps != n or not np.array_equal(ck.arrays["h_mfc"], ds["mfc"].values, equal_nan=True):
        return ds
    print(f"no stored fields: the last step ({n - 1}, t/T = {ds['t_over_T'].values[-1]:.4g}) from {str(path)!r}")
    ds = ds.assign_coords(snapshot_step=("snapshot", np.array([n - 1])))
    ds["snapshot_u"] = (("snapshot", "dof"), ck.last_field()[None].astype(np.float32))
    return ds


def _plot_fields(args: argparse.Namespace) -> int:
    """``plot RUN_DIR --kind snapshot [--at t/T ...]`` or ``--kind animation``."""
    from .snapshot import save_animation, save_snapshots

    src = Path(args.result)
    ds = _read_fields(src)
    base = src if src.is_dir() else src.parent
    try:
        if args.kind == "snapshot":
            out = Path(args.out) if args.out else base / "snapshot.png"
            out, steps = save_snapshots(ds, out, at=args.at, steps=args.steps,
                                        zoom=None if args.zoom is None else tuple(args.zoom))
        else:
            out = Path(args.out) if args.out else base / "animation.gif"
            out, steps = save_animation(ds, out, max_frames=args.frames)
    except ValueError as exc:
        raise _InputError(str(exc)) from None
    t = ds["t_over_T"].values
    print(f"{args.kind}: {len(steps)} step(s) at t/T = " + ", ".join(f"{t[s]:.3f}" for s in steps[:8])
          + (" ..." if len(steps) > 8 else ""))
    print(f"wrote {out}")
    return 0


def _export(args: argparse.Namespace) -> int:
    """``export RUN_DIR --vtk [--out DIR]``: .vtu per stored step and a .pvd collection."""
    from .export import export_vtk

    src = Path(args.result)
    ds = _read_fields(src)
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / "vtk"
    pvd, paths = export_vtk(ds, out)
    print(f"VTK: {len(paths)} step(s), {pvd}")
    return 0


def _is_study_dir(path: Path) -> bool:
    return path.is_dir() and (path / "study.nc").is_file()


def _read_study_nc(path: Path, what: str = "study"):
    import xarray as xr

    nc = path / "study.nc" if path.is_dir() else path
    if not nc.is_file():
        raise _InputError(f"no {what} at {str(path)!r} (expected a sweep directory holding study.nc)")
    try:
        with xr.open_dataset(nc, engine="h5netcdf") as ds:
            return ds.load()
    except (OSError, ValueError) as exc:
        raise _InputError(f"cannot read {str(nc)!r}: {exc}") from None


def _plot_study(args: argparse.Namespace) -> int:
    """``plot STUDY_DIR --kind scan``: P2P/AFC curves; ``--cases``: signal overlays."""
    from .plot import plot_scan, plot_study_signals, save_figure

    src = Path(args.result)
    if args.kind == "scan" and src.exists() and not _is_study_dir(src) and src.suffix != ".nc":
        raise _InputError(f"plot kind 'scan' is not yet available for a single run ({str(src)!r}):"
                          " give a sweep directory holding study.nc")
    ds = _read_study_nc(src)
    sp = None
    if args.superpose:
        sp_path = Path(args.superpose)
        sp_path = sp_path / "superpose.nc" if sp_path.is_dir() else sp_path
        if not sp_path.is_file():
            raise _InputError(f"no superposition result at {str(sp_path)!r} (run `tribocell superpose`)")
        import xarray as xr

        with xr.open_dataset(sp_path, engine="h5netcdf") as f:
            sp = f.load()
    elif (src / "superpose.nc").is_file():
        import xarray as xr

        with xr.open_dataset(src / "superpose.nc", engine="h5netcdf") as f:
            sp = f.load()
    try:
        if args.cases is not None or args.kind == "signal":
            cases = None
            if args.cases:
                cases = [int(c) for c in args.cases.split(",") if c.strip()]
            fig = plot_study_signals(ds, cases, superpose=sp, alpha=args.alpha)
            default = "signals.png"
        else:
            fig = plot_scan(ds, x=args.x, curve=args.curve, superpose=sp)
            default = "scan.png"
    except ValueError as exc:
        raise _InputError(str(exc)) from None
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / default
    save_figure(fig, out)
    n = int(ds["finished"].sum())
    print(f"study {ds.attrs.get('study', '?')}: {n} of {ds['finished'].size} cases finished")
    print(f"wrote {out}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from .study import load_study, run_study

    if args.workers is not None and args.workers < 1:
        raise _InputError(f"--workers must be at least 1 (got {args.workers})")
    study = load_study(args.study)  # validates every case before anything starts
    out = Path(args.out) if args.out else Path("runs") / Path(args.study).stem
    print(f"study {study.name}: {len(study.cases)} cases ({study.kind}) -> {out}", flush=True)
    print(f"where its cases stand, from another shell: tribocell status {out}", flush=True)
    report = run_study(study, out, workers=args.workers, scheduler=args.scheduler, progress=not args.quiet)
    import xarray as xr

    with xr.open_dataset(report.study_nc, engine="h5netcdf") as ds:
        unconverged = int((ds["finished"] & ~ds["converged"]).sum())
        drifting = int((ds["finished"] & ds["drifting"]).sum())
        closed = int((ds["finished"] & ds["cavity_closed"]).sum()) if "cavity_closed" in ds else 0
    print(f"cases             {report.n_cases} distinct: {len(report.done)} done now, "
          f"{len(report.skipped)} skipped (finished before), {len(report.failed)} failed, "
          f"{len(report.not_run)} not run")
    if unconverged:
        print(f"not converged     {unconverged} finished case(s) stopped early (see status in study.nc)")
    if drifting:
        print(f"still drifting    {drifting} case(s) whose last two passes differ (afc_drift, p2p_drift in "
              f"study.nc): their transient outlasts the start of the steady window; run more passes "
              f"with a later loading.steady_from")
    if closed:
        print(f"cavity closed     {closed} case(s) whose soft particle's cavity walls came closer than one "
              f"master element (cavity_closed in study.nc): without solver.cavity_contact the model has "
              f"no contact between them, so their signal may depend on the path (tribocell run prints why)")
    for key, reason in list(report.failed.items())[:5]:
        print(f"failed            {key}: {reason}")
    if report.interrupted:
        print("interrupted       finished cases are kept; rerun the same command to resume")
    print(f"wall time         {report.wall_seconds:.1f} s")
    print(f"study.nc          {report.study_nc}")
    if report.superpose_nc:
        print(f"superpose.nc      {report.superpose_nc}")
    elif report.superpose_error:
        print(f"superpose         not computed: {report.superpose_error}")
    return 0 if report.complete and not unconverged else 2


def _status(args: argparse.Namespace) -> int:
    from .status import format_rows, status

    rows = [row for path in args.dirs for row in status(path)]  # every path is read before printing
    if args.json:
        import dataclasses
        import json

        print(json.dumps([dataclasses.asdict(r) for r in rows], indent=1))
    else:
        print(format_rows(rows))
    return 0


def _superpose(args: argparse.Namespace) -> int:
    import numpy as np

    from .plot import plot_superpose, save_figure
    from .study import SUPERPOSE_NC, load_study, superpose_from_study, superpose_runs

    roles = (args.mean, args.asperity, args.particle)
    if args.study_dir and any(roles):
        raise _InputError("give a sweep directory with a [superpose] study, or --mean/--asperity/--particle, not both")
    alphas = np.linspace(-1.0, 1.0, args.alphas)
    try:
        if args.study_dir:
            src = Path(args.study_dir)
            study = load_study(src / "study.toml")
            if not study.superpose:
                raise _InputError(f"{str(src / 'study.toml')!r} has no [superpose] table")
            sp = superpose_from_study(study, src, alphas=alphas)
            if sp is None:
                raise _InputError(f"the three [superpose] cases of {str(src)!r} are not all finished")
            out = Path(args.out) if args.out else src
        else:
            if not all(roles):
                raise _InputError("give --mean, --asperity and --particle (three run directories)")
            sp = superpose_runs(*roles, alphas=alphas)
            out = Path(args.out) if args.out else Path("runs") / "superpose"
    except (FileNotFoundError, KeyError) as exc:
        raise _InputError(f"cannot read the runs: {exc}") from None
    except ValueError as exc:
        raise _InputError(str(exc)) from None
    out.mkdir(parents=True, exist_ok=True)
    sp.to_netcdf(out / SUPERPOSE_NC, engine="h5netcdf")
    computed = _read_study_nc(Path(args.scan), "α scan") if args.scan else None
    try:
        fig = plot_superpose(sp, computed)
    except ValueError as exc:
        raise _InputError(f"--scan: {exc}") from None
    figure = Path(args.figure) if args.figure else out / "superpose.png"
    save_figure(fig, figure)
    p2p = sp["p2p_pred"].values
    i = int(np.argmin(p2p))
    print(f"f_bar             {sp.attrs['f_bar']:.6g}")
    print(f"P2P predicted     {p2p.min():.4g} … {p2p.max():.4g}, smallest at α = {sp['alpha'].values[i]:g}")
    print(f"wrote             {out / SUPERPOSE_NC}, {figure}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tribocell",
        description="Friction of soft textured interfaces: micromechanical unit-cell simulations.",
    )
    parser.add_argument("--version", action="version", version=f"tribocell {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="simulate one cell", description="Simulate one unit cell "
                         "and write result.nc, summary.json, mfc.png and checkpoint.npz (the state to "
                         "resume from).")
    run.add_argument("config", nargs="?", metavar="CONFIG", help="TOML config (default: the default cell)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override one config key (dotted path, TOML value), e.g. interface.mu=0.2; repeatable")
    run.add_argument("--out", metavar="DIR", help="output directory (default: runs/<config name or 'default'>)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--resume", metavar="DIR",
                     help="go on from the checkpoint.npz of this run directory (or that file), with its "
                          "config and the --set overrides (e.g. a larger loading.passes, other solver "
                          "settings); writes into DIR unless --out is given")
    run.set_defaults(func=_run)

    plot = sub.add_parser("plot", help="plot a result", description="Plot a run's result.")
    plot.add_argument("result", metavar="RESULT_DIR_OR_NC", help="run directory or result.nc")
    plot.add_argument("--kind", choices=PLOT_KINDS, default="signal", help="what to plot (default: signal)")
    plot.add_argument("--out", metavar="FILE", help="image file (default: mfc.png beside the result)")
    plot.add_argument("--cases", metavar="I,J,...",
                      help="study: overlay the MFC signals of these cases (indices in study order)")
    plot.add_argument("--x", metavar="KEY", help="scan: the swept key on the x axis (default: the first)")
    plot.add_argument("--curve", metavar="KEY", help="scan: one curve per value of this key (default: the second)")
    plot.add_argument("--superpose", metavar="DIR_OR_NC",
                      help="scan: overlay this superposition prediction (default: the study's own, if any)")
    plot.add_argument("--alpha", type=float, help="signal overlays: also draw the prediction at this α")
    plot.add_argument("--at", type=float, nargs="+", metavar="t/T",
                      help="snapshot: the instants to draw (nearest stored steps; default: max and min MFC "
                           "of the steady part)")
    plot.add_argument("--steps", type=int, nargs="+", metavar="I",
                      help="snapshot: the stored steps to draw, by index (instead of --at)")
    plot.add_argument("--zoom", type=float, nargs=3, metavar=("X", "Y", "HALF"),
                      help="snapshot: only the square of half-width HALF µm around (X, Y), in the picture's "
                           "coordinates, the master's surface point by point")
    plot.add_argument("--frames", type=int, default=48, metavar="N",
                      help="animation: at most N frames from the stored sliding steps (default 48)")
    plot.set_defaults(func=_plot)

    export = sub.add_parser(
        "export", help="export stored fields (VTK)",
        description="Write the displacement and stress fields stored in a run (solver.store_fields = true) "
                    "as one .vtu per step and a .pvd collection for ParaView.")
    export.add_argument("result", metavar="RESULT_DIR_OR_NC", help="run directory or result.nc")
    export.add_argument("--vtk", action="store_true", default=True, help="VTK .vtu/.pvd (the one format; default)")
    export.add_argument("--out", metavar="DIR", help="output directory (default: <run dir>/vtk)")
    export.set_defaults(func=_export)

    sweep = sub.add_parser(
        "sweep", help="run a parameter study",
        description="Run every case of a study file (SPEC §7) on dask.distributed and combine them "
                    "into DIR/study.nc. Finished cases are skipped, so rerunning resumes. Exit code 2 "
                    "if a case failed, did not converge or the sweep was interrupted.")
    sweep.add_argument("study", metavar="STUDY.toml", help="study file: base, [set], [grid] or [[cases]]")
    engine = sweep.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, metavar="N",
                        help="local worker processes, one thread each (default: the number of CPUs)")
    engine.add_argument("--scheduler", metavar="ADDRESS",
                        help="use a running dask scheduler, e.g. tcp://host:8786 (see docs/studies.md)")
    sweep.add_argument("--out", metavar="DIR", help="sweep directory (default: runs/<study name>)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.set_defaults(func=_sweep)

    stat = sub.add_parser(
        "status", help="where runs and sweeps stand",
        description="Read run directories (tribocell run) and sweep directories (tribocell sweep) and "
                    "print a row per run or case: converged, stopped (and why), interrupted, failed, "
                    "unfinished (how far its checkpoint got, how long ago it was saved) or not started; "
                    "steps, regularized steps, wall time, AFC and P2P. Reads files only: safe while "
                    "the runs go on.")
    stat.add_argument("dirs", nargs="+", metavar="DIR", help="run or sweep directory")
    stat.add_argument("--json", action="store_true",
                      help="a JSON list of the rows (label, state, passes, slide, total, steps, regularized, "
                           "wall_seconds, afc, p2p, drifting, saved_ago, note) instead of the table")
    stat.set_defaults(func=_status)

    sup = sub.add_parser(
        "superpose", help="superposition predictor (SPEC §5 item 5)",
        description="Predict the MFC of the bilateral composite cell for any particle position α from "
                    "three decoupled runs: f = f̄ + f̃_asp(t) + f̃_par(t + αT/2). Writes superpose.nc "
                    "and a P2P-vs-α figure.")
    sup.add_argument("study_dir", nargs="?", metavar="STUDY_DIR",
                     help="sweep directory of a study with a [superpose] table")
    sup.add_argument("--mean", metavar="DIR", help="run dir: unilateral homogeneous cell (gives f̄)")
    sup.add_argument("--asperity", metavar="DIR", help="run dir: bilateral cell without particle")
    sup.add_argument("--particle", metavar="DIR", help="run dir: unilateral cell, particle at α = 0")
    sup.add_argument("--scan", metavar="STUDY_DIR", help="overlay a computed α scan (a sweep directory)")
    sup.add_argument("--alphas", type=int, default=37, metavar="N", help="α points on [-1, 1] (default 37)")
    sup.add_argument("--out", metavar="DIR", help="output directory (default: STUDY_DIR or runs/superpose)")
    sup.add_argument("--figure", metavar="FILE", help="figure file (.png, .pdf, .svg; default OUT/superpose.png)")
    sup.set_defaults(func=_superpose)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ConfigError, _InputError) as exc:
        print(f"tribocell {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())

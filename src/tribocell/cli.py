"""Command line: ``tribocell run | plot`` (SPEC §7).

Exit codes: 0 done (run converged), 1 bad input (message on stderr, no traceback),
2 the run stopped early (its files are still written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .config import ConfigError, load_config

PLOT_KINDS = ("signal", "scan", "snapshot", "animation")


class _InputError(Exception):
    """Bad user input: reported on stderr with exit code 1."""


def _run(args: argparse.Namespace) -> int:
    config = load_config(args.config, args.set).resolve()
    out = Path(args.out) if args.out else Path("runs") / (Path(args.config).stem if args.config else "default")

    from .simulate import simulate  # the numerical core, loaded only when needed
    from .store import summary_dict, write_result

    result = simulate(config, progress=not args.quiet)
    write_result(result, out)
    s = summary_dict(result)
    fmt = lambda x: "n/a (no steady steps)" if x is None else f"{x:.6g}"  # noqa: E731
    print(f"AFC               {fmt(s['afc'])}")
    print(f"P2P-MFC           {fmt(s['p2p'])}")
    print(f"steps             {s['n_steps']}")
    print(f"Newton iterations {s['newton_iterations']}")
    print(f"wall time         {s['wall_seconds']:.1f} s")
    print(f"status            {s['status']}")
    print(f"output            {out}")
    return 0 if result.converged else 2


def _plot(args: argparse.Namespace) -> int:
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tribocell",
        description="Friction of soft textured interfaces: micromechanical unit-cell simulations.",
    )
    parser.add_argument("--version", action="version", version=f"tribocell {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="simulate one cell", description="Simulate one unit cell "
                         "and write result.nc, summary.json and mfc.png.")
    run.add_argument("config", nargs="?", metavar="CONFIG", help="TOML config (default: the default cell)")
    run.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                     help="override one config key (dotted path, TOML value), e.g. interface.mu=0.2; repeatable")
    run.add_argument("--out", metavar="DIR", help="output directory (default: runs/<config name or 'default'>)")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)

    plot = sub.add_parser("plot", help="plot a result", description="Plot a run's result.")
    plot.add_argument("result", metavar="RESULT_DIR_OR_NC", help="run directory or result.nc")
    plot.add_argument("--kind", choices=PLOT_KINDS, default="signal", help="what to plot (default: signal)")
    plot.add_argument("--out", metavar="FILE", help="image file (default: mfc.png beside the result)")
    plot.set_defaults(func=_plot)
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

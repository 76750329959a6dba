"""Convergence in the rounding of Coulomb's stick–slip corner (``solver.slip_smoothing``,
δ, theory eq. 5.5b): AFC and P2P of one cell for a sequence of δ down to the exact law
δ = 0, with the cost of each run (steps, Newton iterations, linear solves, wall time).

A row is printed as soon as its run ends; the last columns are the changes of AFC
against the next smaller δ and against δ = 0 (when it is in the list).

    python benchmarks/smoothing.py                              # the default cell, 3 passes
    python benchmarks/smoothing.py --delta 1e-2 1e-3 0 --set loading.passes=1
"""

from __future__ import annotations

import argparse

from tribocell.config import load_config
from tribocell.signal import summarize
from tribocell.simulate import simulate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--delta", type=float, nargs="+", default=[1e-2, 3e-3, 1e-3, 3e-4, 1e-4, 0.0])
    args = ap.parse_args(argv)
    rows = []
    print(f"{'delta':>8} {'status':<12}{'AFC':>14}{'P2P':>11}{'steps':>6}{'its':>6}{'solves':>7}{'wall s':>8}")
    for d in args.delta:
        r = simulate(load_config(args.config, [*args.set, f"solver.slip_smoothing={d}"]))
        s = summarize(r)
        rows.append((d, s["afc"]))
        print(f"{d:8.0e} {r.status[:11]:<12}{s['afc']:14.10f}{s['p2p']:11.3e}{r.n_steps:6d}"
              f"{int(sum(r.steps['newton_iterations'])):6d}{r.timings.get('n_solves', 0):7d}"
              f"{r.wall_seconds:8.1f}", flush=True)
    exact = dict(rows).get(0.0)
    print("\nchange of AFC")
    for (d, a), (d2, a2) in zip(rows, rows[1:] + [(None, None)]):
        nxt = "" if a2 is None else f"{a - a2:+.3e} against δ = {d2:.0e}"
        ref = "" if exact is None or d == 0 else f"   {a - exact:+.3e} against δ = 0"
        print(f"  δ = {d:.0e}: {nxt}{ref}")


if __name__ == "__main__":
    main()

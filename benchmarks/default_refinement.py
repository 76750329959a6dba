"""Mesh refinement of the default 1 µm cell, measured on partial slides.

The default cell is unilateral and homogeneous: after the stick-to-slip transient
(U ≲ 0.35 W) its MFC is steady, constant up to discretization noise. So each case
slides only to U = 0.6 W (``--passes``) and reports the mean and the max − min of the
MFC over the sliding steps with 0.4 ≤ U/W ≤ 0.6 (``--window``), which is what a full
3-pass run (64 min here at commit 9ddaa96, docs/verification.md §4) would give as
AFC, at a fraction of the cost.

A case is a list of ``--set``-style overrides of the default cell, given as one
argument with the overrides separated by spaces (no spaces inside a value). Each row
is printed as soon as its case ends. A case that stops early keeps its window
statistics if it got into the window (status says where it stopped); one that runs
past ``--timeout`` seconds is interrupted and recorded as timed out.

    python benchmarks/default_refinement.py                     # the study in docs/verification.md §4.1
    python benchmarks/default_refinement.py --case "slave.elements=[8,12]" \\
        --case "master.elements=[45,81] slave.elements=[8,12]" --timeout 2400
"""

from __future__ import annotations

import argparse
import shlex

import numpy as np
from _timelimit import time_limit  # benchmarks/ is on the path when a script runs

from tribocell.config import load_config
from tribocell.model import Model
from tribocell.simulate import simulate

#: the session-3 slave mesh refinement (on the then default master [45, 54]), then two finer masters
CASES = [
    "slave.elements=[4,3]", "slave.elements=[8,6]", "slave.elements=[8,12]",
    "slave.elements=[12,18]", "slave.elements=[16,24]",
    "master.elements=[45,81] slave.elements=[8,12]",
    "master.elements=[68,81] slave.elements=[8,12]",
]


def window_stats(r, lo, hi):
    """(mean, max − min, end reached) of the MFC over the sliding steps with lo ≤ U/W ≤ hi."""
    u = np.abs(r.steps["slide"]) / r.config.cell.width
    sel = r.sliding & (u >= lo - 1e-9) & (u <= hi + 1e-9)
    if not sel.any():
        return None
    mfc = r.steps["mfc"][sel]
    return float(mfc.mean()), float(mfc.max() - mfc.min()), bool(u[r.sliding].max() >= hi - 1e-9)


def short_status(status):
    """The reason a run stopped, with its place as U only (no V, p, solver detail)."""
    return status.split(", V =")[0][:70]


def run_case(case, common, window, timeout):
    """One markdown row for one case (a list of overrides; ``common`` applies too)."""
    cfg = load_config(None, common + case)
    n = Model(cfg.resolve()).n
    name = " ".join(case) or "(default cell)"
    with time_limit(timeout) as limit:
        try:
            r = simulate(cfg)
        except KeyboardInterrupt:  # the alarm fired outside simulate's own guard
            return f"| {name} | {n} | timed out ({timeout} s), no steps kept | — | — | — | — | ≥ {timeout} |"
    status = "ok" if r.converged else short_status(r.status)
    if limit["fired"]:
        status = f"timed out ({timeout} s) at " + status.split(" at ", 1)[-1]
    ws = window_stats(r, *window)
    if ws is None:
        mean = spread = "—"
    else:
        mean, spread = f"{ws[0]:.5f}", f"{ws[1]:.1e}"
        if not ws[2]:
            status += " (window partly)"
    return (f"| {name} | {n} | {status} | {mean} | {spread} | {r.n_steps} | "
            f"{int(r.steps['newton_iterations'].sum())} | {r.wall_seconds:.0f} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", action="append", metavar="'KEY=VALUE ...'",
                    help="overrides of one case (repeat for more cases; default: the §4.1 study)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override for every case")
    ap.add_argument("--passes", type=float, default=0.6, help="sliding distance in periods W (default 0.6)")
    ap.add_argument("--window", type=float, nargs=2, default=[0.4, 0.6], metavar=("LO", "HI"),
                    help="steady window in U/W (default 0.4 0.6)")
    ap.add_argument("--timeout", type=int, default=2400, help="seconds per case (default 2400)")
    args = ap.parse_args(argv)
    common = [f"loading.passes={args.passes}"] + args.set
    print("every case:", " ".join(common), f"| window {args.window[0]} ≤ U/W ≤ {args.window[1]}")
    print("\n| case | dofs | status | MFC mean | MFC max−min | steps | Newton its | wall s |")
    print("|---|---|---|---|---|---|---|---|", flush=True)
    for case in args.case or CASES:
        print(run_case(shlex.split(case), common, args.window, args.timeout), flush=True)


if __name__ == "__main__":
    main()

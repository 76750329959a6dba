"""Convergence study of AFC and P2P under mesh, degree, step and penalty refinement.

Prints one Markdown table per refinement family (the latest output goes into
docs/verification.md). Each row changes one numerical parameter of the base cell.

    python benchmarks/convergence.py                 # the gentle 10 µm cell, bilateral
    python benchmarks/convergence.py --set master.texture.rms=0 ...
"""

from __future__ import annotations

import argparse
import time

from tribocell.config import load_config
from tribocell.signal import summarize
from tribocell.simulate import simulate

GENTLE = [
    "cell.width=10", "slave.height=6", "master.height=6", "master.texture.rms=0.04",
    "loading.passes=2",
]


def families(cfg):
    ms, mm = cfg.master.elements, cfg.slave.elements
    spp = cfg.loading.steps_per_pass
    pen = cfg.solver.penalty
    return {
        "master mesh [vertical, horizontal]": [
            {"master.elements": [max(2, round(ms[0] * f)), max(3, round(ms[1] * f))]} for f in (0.5, 1.0, 1.5)],
        "slave mesh [vertical, horizontal]": [
            {"slave.elements": [max(2, round(mm[0] * f)), max(3, round(mm[1] * f))]} for f in (1.0, 2.0)],
        "degree": [{"solver.degree": p} for p in (2, 3)],
        "steps per pass": [{"loading.steps_per_pass": int(spp * f)} for f in (0.5, 1.0, 2.0)],
        "penalty (normal = tangential)": [
            {"solver.penalty": pen * f, "solver.penalty_tangent": pen * f} for f in (0.3, 1.0, 3.0)],
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--only", help="run one family (substring of its name)")
    args = ap.parse_args(argv)
    base_over = GENTLE + args.set
    base = load_config(None, base_over).resolve()
    print("base cell overrides:", " ".join(base_over) or "(default cell)")
    for name, rows in families(base).items():
        if args.only and args.only not in name:
            continue
        print(f"\n### {name}\n")
        print("| value | AFC | P2P | status | Newton its | wall s |")
        print("|---|---|---|---|---|---|")
        for over in rows:
            cfg = base.with_overrides(over)
            t0 = time.perf_counter()
            r = simulate(cfg)
            s = summarize(r)
            val = ", ".join(f"{v}" for v in over.values())
            status = "ok" if r.converged else "stopped: " + r.status[:40]
            print(f"| {val} | {s['afc']:.5f} | {s['p2p']:.5f} | {status} | "
                  f"{int(r.steps['newton_iterations'].sum())} | {time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()

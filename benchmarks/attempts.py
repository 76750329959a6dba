"""Attempt log of a run: every solve of a step (predictor × contact solver), with its
outcome, Newton iterations, linear solves and reason, and a summary of where the
linear solves go (pressure ramp against slide; converged against failed attempts).

    python benchmarks/attempts.py                         # default cell, ramp + first step
    python benchmarks/attempts.py --set loading.ramp_steps=16
    python benchmarks/attempts.py --set loading.passes=0.1 --quiet

The failed attempts are what makes a run slow (docs/verification.md §5): most end with
"Newton stagnates (active-set cycling)", Newton cycling between held contact states
that the free states reject (theory §7.2); a converged state the slave pierces counts
as failed (theory §7.4).
"""

from __future__ import annotations

import argparse
import time

from tribocell.config import load_config
from tribocell.simulate import simulate
from tribocell.solver import Stepper


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--quiet", action="store_true", help="print the summary only")
    args = ap.parse_args(argv)
    sets = args.set if any(s.startswith("loading.passes=") for s in args.set) else ["loading.passes=0.003", *args.set]
    cfg = load_config(args.config, sets)
    log = []
    orig = Stepper._attempt

    def attempt(self, q_pred, U, p, v_fixed, multipliers=None, contact_solver=None, max_iter=None):
        n0, t0 = self.newton.timings.get("n_solves", 0), time.perf_counter()
        out, cs = orig(self, q_pred, U, p, v_fixed, multipliers, contact_solver, max_iter)
        log.append(dict(phase="slide" if U != 0 else ("approach" if v_fixed else "ramp"), U=U, p=p,
                        ok=out.converged, its=out.iterations, solves=self.newton.timings.get("n_solves", 0) - n0,
                        seconds=time.perf_counter() - t0, augmentations=len(out.residuals), reason=out.reason))
        return out, cs

    Stepper._attempt = attempt
    try:
        r = simulate(cfg)
    finally:
        Stepper._attempt = orig
    if not args.quiet:
        for a in log:
            print(f"{a['phase']:<8} U {a['U']:.5f} p {a['p']:.4g}  {'ok  ' if a['ok'] else 'FAIL'} its {a['its']:3d} "
                  f"solves {a['solves']:3d} aug {a['augmentations']:2d} {a['seconds']:6.2f} s  {a['reason'][:60]}")
    print(f"run: {r.status}, {r.n_steps} steps, {r.wall_seconds:.1f} s")
    print(f"{'phase':<9}{'attempts':>9}{'failed':>8}{'solves':>8}{'in failed':>11}{'seconds':>9}")
    for phase in ("approach", "ramp", "slide"):
        a = [x for x in log if x["phase"] == phase]
        if a:
            fail = [x for x in a if not x["ok"]]
            print(f"{phase:<9}{len(a):>9}{len(fail):>8}{sum(x['solves'] for x in a):>8}"
                  f"{sum(x['solves'] for x in fail):>11}{sum(x['seconds'] for x in a):>9.1f}")
    reasons = {}
    for x in log:
        if not x["ok"]:
            key = x["reason"].split(":")[0].split(" (")[0]
            reasons[key] = reasons.get(key, 0) + 1
    for k, n in sorted(reasons.items(), key=lambda kv: -kv[1]):
        print(f"  failed: {n:4d} × {k}")


if __name__ == "__main__":
    main()

"""Hard regimes (issue #4): does every corner of the study box run to the end?

The box: μ up to 0.5, MR from 1e-4 to 1e2, p̄ from 0.05 to 2 MPa, G_s from 0.5 to
100 MPa, with a particle near the surface. Each case takes one parameter to one end of
its range, the others at the base (the default cell with a particle, unless ``--base``
or ``--set`` say otherwise). The table prints, per case, whether the run completed, how
many steps needed inertia regularization or a snap relaxation (theory §7.11), how many
the semi-smooth Newton solved (``solver.contact_solver = "auto"``, the default, theory §7.9),
how many had closest points of active contact nodes jump across the slave (``jumps``,
theory §5.12), how many had the piercing guard on (``guarded``: all with
``solver.piercing_guard``, or those after it was switched on as the last resort,
theory §5.11), the wall time, AFC/P2P and, for a run that stopped, its verdict (theory §7.10: collapse,
a state near inversion; else for a sliding failure the stability of its last state:
snap, stick-slip snap or numerical failure).

    python benchmarks/hard_regimes.py                          # default cell, 3 passes
    python benchmarks/hard_regimes.py --corners ...            # the 16 corners of the box
    python benchmarks/hard_regimes.py --passes 0.5 --base examples/cell_10um.toml \\
        --set master.particle.vf=0.25 --set master.particle.shift=2.5   # quick look
    python benchmarks/hard_regimes.py --corners --homogeneous --timeout 1800   # no particle

``--homogeneous`` drops the particle (and with it the MR range: 8 corners of μ, p̄, G_s).
``--timeout`` stops a case after that many seconds; it keeps its steps and says so.

Runs are sequential and in-process (one core); a full table on the default cell takes
hours here.
"""

from __future__ import annotations

import argparse
import time

from _timelimit import time_limit  # benchmarks/ is on the path when a script runs

from tribocell.config import ConfigError, load_config
from tribocell.signal import summarize
from tribocell.simulate import simulate
from tribocell.solver import NEAR_INVERSION

#: (label, overrides) — each one end of one range of the box
CASES = [
    ("base", {}),
    ("mu = 0.5", {"interface.mu": 0.5}),
    ("MR = 1e-4", {"master.particle.mr": 1e-4}),
    ("MR = 1e2", {"master.particle.mr": 1e2}),
    ("p = 0.05 MPa", {"loading.pressure": 0.05}),
    ("p = 2 MPa", {"loading.pressure": 2.0}),
    ("G_s = 0.5 MPa", {"slave.shear_modulus": 0.5}),
    ("G_s = 100 MPa", {"slave.shear_modulus": 100.0}),
]

#: the ends of each range, for ``--corners`` (all 2⁴ combinations)
ENDS = [("interface.mu", "mu", (0.0, 0.5)), ("master.particle.mr", "MR", (1e-4, 1e2)),
        ("loading.pressure", "p", (0.05, 2.0)), ("slave.shear_modulus", "G_s", (0.5, 100.0))]


def corner_cases(homogeneous: bool = False):
    """The 16 corners of the box: every combination of the ends of the four ranges (8,
    without MR, for a master without particle)."""
    from itertools import product

    ends = [e for e in ENDS if not (homogeneous and e[0].startswith("master.particle"))]
    cases = []
    for values in product(*(v for _, _, v in ends)):
        label = " ".join(f"{short}={v:g}" for (_, short, _), v in zip(ends, values))
        cases.append((label, {key: v for (key, _, _), v in zip(ends, values)}))
    return cases


def _verdict(r) -> str:
    """The verdict of a failure (theory §7.10): collapse (a state near inversion), pierced
    (the last attempts pierced the master's surface, theory §7.4), else the stability
    verdict of a sliding failure: snap, stick-slip, numerical."""
    if r.converged:
        return "-"
    comp, st = r.diagnostics.get("compression"), r.diagnostics.get("stability")
    if comp is not None and comp.det_f < NEAR_INVERSION:
        return "collapse"
    if "pierces the master's contact surface" in r.status:
        return "pierced"
    return "-" if st is None else st.kind


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", help="base config file (default: the default cell)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--passes", type=float, default=3.0)
    ap.add_argument("--only", nargs="*", help="labels of the cases to run (default: all)")
    ap.add_argument("--corners", action="store_true",
                    help="run the 16 corners of the box instead of one end of one range per case")
    ap.add_argument("--homogeneous", action="store_true", help="no particle in the master (no MR cases)")
    ap.add_argument("--timeout", type=int, default=0, metavar="S", help="stop a case after S seconds (0: none)")
    args = ap.parse_args(argv)
    particle = [] if args.homogeneous else ["master.particle.mr=8", "master.particle.shift=-0.02"]
    base = load_config(args.base, [*particle, f"loading.passes={args.passes}", *args.set])
    rows = []
    if args.corners:
        cases = corner_cases(args.homogeneous)
    else:  # without a particle the MR cases have nothing to set
        cases = [(label, over) for label, over in CASES
                 if not (args.homogeneous and any(k.startswith("master.particle") for k in over))]
    w = max(len(label) for label, _ in cases)
    print(f"{'case':<{w}} {'completed':>9} {'regularized':>11} {'relaxed':>7} {'semi-smooth':>11} {'jumps':>6} "
          f"{'guarded':>7} {'wall s':>8} {'AFC':>9} {'P2P':>9} {'failure':>10}  status")
    for label, over in cases:
        if args.only and label not in args.only:
            continue
        try:
            cfg = base.with_overrides(over)
        except ConfigError as err:  # e.g. a particle the case's geometry rejects
            print(f"{label:<{w}} {'invalid':>9} {'':>11} {'':>7} {'':>11} {'':>6} {'':>7} {'':>8} {'':>9} {'':>9} "
                  f"{'':>10}  {err}")
            continue
        t0 = time.perf_counter()
        with time_limit(args.timeout):
            try:
                r = simulate(cfg)
            except KeyboardInterrupt:  # the alarm fired outside simulate's own guard
                print(f"{label:<{w}} {'timed out':>9}  after {args.timeout} s, no steps kept", flush=True)
                continue
        s = summarize(r)
        n_reg = int(r.steps["regularized"].sum())
        n_rel = int(r.steps["relaxed"].sum())
        n_ssn = int(r.timings.get("n_semismooth_steps", 0))  # contact_solver "auto" (theory §7.9)
        # steps whose attempts had closest points of active nodes jump (theory §5.12)
        n_jump = int((r.steps["projection_jumps"] > 0).sum())
        # steps with the piercing guard on, e.g. switched on as the last resort (theory §5.11)
        n_guard = int(r.steps["guarded"].sum())
        row = (label, r.converged, n_reg, time.perf_counter() - t0, s["afc"], s["p2p"], r.status, n_rel, n_ssn)
        rows.append(row)
        print(f"{label:<{w}} {'yes' if r.converged else 'no':>9} {n_reg:>11d} {n_rel:>7d} {n_ssn:>11d} {n_jump:>6d} "
              f"{n_guard:>7d} {row[3]:8.1f} {s['afc']:9.5f} {s['p2p']:9.5f} {_verdict(r):>10}  {r.status}", flush=True)
    done = sum(r[1] for r in rows)
    print(f"\n{done}/{len(rows)} completed, {sum(r[2] for r in rows)} regularized, "
          f"{sum(r[7] for r in rows)} relaxed and {sum(r[8] for r in rows)} semi-smooth steps in all")


if __name__ == "__main__":
    main()

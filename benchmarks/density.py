"""Density check of the inertia regularization (SPEC §2, issue #4): how much does the
scaled density move AFC and P2P, and does halving it change them negligibly?

Every sliding step is solved dynamically (``dynamics.density``) at a ladder of densities,
each halved once, and compared with the quasi-static run of the same cell. Default cell:
the gentle 10 µm cell with a bilateral texture and a stiff particle on the coarse CI
mesh, where the quasi-static solver converges, so the quasi-static signal is the
reference the regularized one must reproduce.

    python benchmarks/density.py
    python benchmarks/density.py --densities 1e-3 1e-5 --set interface.mu=0.3
"""

from __future__ import annotations

import argparse
import time

from tribocell.config import load_config
from tribocell.signal import summarize
from tribocell.simulate import simulate

GENTLE = ["cell.width=10", "slave.height=6", "master.height=6", "slave.elements=[3,6]",
          "master.elements=[8,16]", "loading.passes=1.25", "loading.steps_per_pass=8", "loading.ramp_steps=4",
          "master.texture.rms=0.15", "master.particle.mr=8", "master.particle.shift=2.7",
          "master.particle.vf=0.25"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", help="base config file (default: the gentle bilateral + particle cell)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--densities", nargs="*", type=float, default=[1e-1, 1e-3, 1e-5],
                    help="kg/m³; each is also run at half its value")
    args = ap.parse_args(argv)
    base = load_config(args.base, ([] if args.base else GENTLE) + args.set)
    t0 = time.perf_counter()
    ref = simulate(base)
    s_ref = summarize(ref)
    print(f"quasi-static: {ref.status}, AFC {s_ref['afc']:.8f}, P2P {s_ref['p2p']:.8f} "
          f"({time.perf_counter() - t0:.1f} s)")
    print(f"{'rho kg/m3':>10} {'AFC':>11} {'P2P':>11} {'AFC-qs':>10} {'P2P-qs':>10} "
          f"{'halving: dAFC':>14} {'dP2P':>10} {'regularized':>11} {'wall s':>7}")
    for rho in args.densities:
        rows = []
        for r_ in (rho, rho / 2):
            t0 = time.perf_counter()
            r = simulate(base.with_overrides({"dynamics.density": r_}))
            rows.append((r_, r, summarize(r), time.perf_counter() - t0))
        (_, _, sa, _), (_, _, sb, _) = rows
        for i, (r_, r, s, wall) in enumerate(rows):
            if not r.converged or s["afc"] is None:
                print(f"{r_:10.3g}  {r.status[:100]}")
                continue
            halving = (f"{sb['afc'] - sa['afc']:14.2e} {sb['p2p'] - sa['p2p']:10.2e}"
                       if i == 1 and sa["afc"] is not None and sb["afc"] is not None else f"{'':>14} {'':>10}")
            print(f"{r_:10.3g} {s['afc']:11.8f} {s['p2p']:11.8f} {s['afc'] - s_ref['afc']:10.2e} "
                  f"{s['p2p'] - s_ref['p2p']:10.2e} {halving} {int(r.steps['regularized'].sum()):11d} {wall:7.1f}",
                  flush=True)


if __name__ == "__main__":
    main()

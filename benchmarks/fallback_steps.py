"""Is a fallback-regularized signal converged in its dynamic steps? (issue #4)

Where the quasi-static solver cannot pass, the fallback slides on with inertia
(theory §7.8). Its steps are cut back where their local error (eq. 7.6d) exceeds
``dynamics.error_tol`` (10⁻³ by default; 0: off, the steps chosen by Newton's
convergence alone). This script runs one case at a ladder of those tolerances, and once
at half the fallback's density (SPEC §2: the density must not matter), and prints per
variant the steps, the regularized steps, the wall time, AFC and P2P, their change
against the first variant, and whether the signal still drifts between its last two
passes (then the variants compare a transient, not steady sliding; theory §8). With
``--workdir`` each variant's files (result.nc, summary.json, mfc.png) are kept in a
folder of its own; ``--figure`` lays the variants' MFC over each other (``--redraw``:
from the folders of an earlier run, without running).

Default case: the gentle stick-slip corner of the hard-regime box
(benchmarks/hard_regimes.py, μ 0.5, MR 1e2, p̄ 2 MPa, G_s 0.5 MPa on the 10 µm cell,
master [8, 16], slave [3, 6], 8 steps per pass, 3 passes), the refinement that set the
default tolerance (docs/verification.md §5b, session 37).

    python benchmarks/fallback_steps.py --no-half-density --workdir DIR \\
        --figure docs/figures/fallback_steps.png                     # about 15 min here
    python benchmarks/fallback_steps.py --tols off 1e-2 --no-half-density --passes 1.5
    python benchmarks/fallback_steps.py --case interface.mu=0 --case master.particle.mr=1e-4 \\
        --case loading.pressure=2 --case slave.shear_modulus=100 --workdir runs/fs   # near-void
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from tribocell.config import load_config
from tribocell.signal import summarize
from tribocell.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent

#: the gentle box of benchmarks/hard_regimes.py --corners (docs/verification.md §5b)
GENTLE = ["master.particle.mr=8", "master.particle.shift=2.5", "master.particle.vf=0.25",
          "master.elements=[8,16]", "slave.elements=[3,6]", "loading.steps_per_pass=8"]
#: its stick-slip corner μ 0.5, MR 1e2, p̄ 2 MPa, G_s 0.5 MPa
CORNER = ["interface.mu=0.5", "master.particle.mr=100", "loading.pressure=2.0", "slave.shear_modulus=0.5"]


def _tol(text: str) -> float:
    return 0.0 if text.lower() in ("none", "off") else float(text)


def variants(tols, half_density: bool, density: float):
    """(label, overrides) of each run: one per tolerance, then the first at half density."""
    out = [(f"error_tol {t:g}" if t else "error_tol off", {"dynamics.error_tol": t}) for t in tols]
    if half_density:
        out.append((f"density {density / 2:g}", {"dynamics.error_tol": tols[0],
                                                  "dynamics.fallback_density": density / 2}))
    return out


def _folder(workdir: Path, label: str) -> Path:
    """Where ``--workdir`` keeps a variant's files."""
    return workdir / label.replace(" ", "_")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", default=str(ROOT / "examples" / "cell_10um.toml"),
                    help="base config file (default: examples/cell_10um.toml with the gentle box's mesh)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="applied to every variant")
    ap.add_argument("--case", action="append", metavar="KEY=VALUE",
                    help="the case's own settings (default: the stick-slip corner μ 0.5, MR 1e2, p̄ 2, G_s 0.5)")
    ap.add_argument("--passes", type=float, default=3.0)
    ap.add_argument("--tols", nargs="+", type=_tol, default=[0.0, 1e-3, 1e-4],
                    help="dynamics.error_tol of each variant ('off' or 0: off); the first is the reference")
    ap.add_argument("--no-half-density", dest="half_density", action="store_false",
                    help="leave out the run at half the fallback density")
    ap.add_argument("--workdir", type=Path, help="keep each variant's result files in a folder of its own here")
    ap.add_argument("--figure", type=Path, metavar="PNG",
                    help="draw the variants' MFC over each other (the whole slide and its last pass)")
    ap.add_argument("--redraw", action="store_true",
                    help="with --workdir and --figure: draw from the variants kept there, without running")
    args = ap.parse_args(argv)
    if args.redraw and (args.workdir is None or args.figure is None):
        ap.error("--redraw needs --workdir and --figure")
    case = CORNER if args.case is None else args.case
    base = load_config(args.base, [*GENTLE, *case, f"loading.passes={args.passes}", *args.set])
    runs = variants(args.tols, args.half_density, base.dynamics.fallback_density)
    if args.redraw:
        from tribocell.store import read_result

        drawn = []
        for label, _ in runs:
            if (_folder(args.workdir, label) / "result.nc").is_file():
                ds = read_result(_folder(args.workdir, label))
                drawn.append((label, ds["t_over_T"].values, ds["mfc"].values, ds["sliding"].values.astype(bool)))
        return figure(drawn, args.figure)
    for _, over in runs:  # every variant is valid before the first one starts
        base.with_overrides(over)
    print(f"case: {' '.join(case)}; {args.passes:g} passes")
    print(f"{'variant':<18} {'completed':>9} {'steps':>6} {'regularized':>11} {'wall s':>8} {'AFC':>10} "
          f"{'P2P':>10} {'dAFC':>10} {'dP2P':>10}  status")
    ref, drawn = None, []
    for label, over in runs:
        cfg = base.with_overrides(over)
        t0 = time.perf_counter()
        r = simulate(cfg)
        wall = time.perf_counter() - t0
        if args.workdir is not None:
            from tribocell.store import write_result

            write_result(r, _folder(args.workdir, label))
        drawn.append((label, r["t_over_T"], r["mfc"], r.sliding))
        s = summarize(r)
        afc, p2p = s["afc"], s["p2p"]
        if ref is None:
            ref = (afc, p2p)
        d = (f"{afc - ref[0]:10.2e} {p2p - ref[1]:10.2e}" if None not in (afc, p2p, *ref)
             else f"{'-':>10} {'-':>10}")
        num = (lambda x: f"{x:10.6f}" if x is not None else f"{'-':>10}")  # noqa: E731
        print(f"{label:<18} {'yes' if r.converged else 'no':>9} {r.n_steps:>6d} "
              f"{int(r.steps['regularized'].sum()):>11d} {wall:8.1f} {num(afc)} {num(p2p)} {d}  {r.status}"
              + (f" (still drifting: {s['afc_drift']:+.2g} in AFC, {s['p2p_drift']:+.2g} in P2P a pass)"
                 if s["drifting"] else ""),
              flush=True)
    if args.figure is not None:
        figure(drawn, args.figure)


def figure(drawn, out: Path) -> None:
    """MFC against t/T of each variant (label, t/T, MFC, sliding mask): the whole slide,
    and its last pass enlarged, where the variants part."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(8, 6.5))
    end = max(float(t[s].max()) for _, t, _, s in drawn if s.any())
    for label, t, mfc, s in drawn:
        for ax in axes:
            ax.plot(t[s], mfc[s], lw=1.0, label=label)
    lo = max(end - 1.0, 0.0)
    axes[1].set_xlim(lo, end)
    last = np.concatenate([mfc[s & (t >= lo)] for _, t, mfc, s in drawn])
    if last.size:
        pad = 0.05 * (last.max() - last.min() or 1.0)
        axes[1].set_ylim(last.min() - pad, last.max() + pad)
    for ax, title in zip(axes, ("the whole slide", "the last pass")):
        ax.set_xlabel("normalized time t/T (passes)")
        ax.set_ylabel("MFC (-)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

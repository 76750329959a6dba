"""Composite master: mesh convergence of P2P and AFC, and the wall time of a 3-pass
bilateral + particle cell (issue 3). Prints markdown tables (docs/verification.md §6).

    python benchmarks/particles.py              # convergence table + timing
    python benchmarks/particles.py --timing-only
    python benchmarks/particles.py --alpha-scan --steps-per-pass 8   # smoothness in α
    python benchmarks/particles.py --shift-scan --steps-per-pass 16  # smoothness in d
    python benchmarks/particles.py --default-cell unilateral --workdir runs/bench_particles
    python benchmarks/particles.py --default-alpha 0 1 2 3 4 5 6 7 --workdir runs/bench_alpha
    python benchmarks/particles.py --default-alpha 5 6 7 --passes 3 --over-pass 3 \
        --set dynamics.error_tol=1e-2 --workdir DIR      # DIR: copies of 2-pass checkpoints

The first three on the gentle 10 µm × 6 µm cell (SPEC §3 variant), particle MR = 8,
VF = 0.25 (r = 2.185 µm), centred in the master (d = 2.7 µm, y = 3 µm above the mean
contact line), α = 0. ``--default-cell`` refines the master of a composite default
1 µm cell (SPEC §5: MR 8 particle, VF 0.25, α = 0, d = 0; ``bilateral`` adds the master
texture RMS 0.04 µm) through three passes; these runs take hours each on a laptop core,
so each keeps a checkpoint in ``--workdir`` and a second call resumes it (a finished
run is read back in seconds).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tribocell.checkpoint import load_checkpoint
from tribocell.config import Config, parse_value
from tribocell.signal import afc as afc_of
from tribocell.signal import p2p as p2p_of
from tribocell.signal import summarize
from tribocell.simulate import simulate

BASE = {
    "cell.width": 10.0,
    "slave.height": 6.0,
    "master.height": 6.0,
    "slave.elements": [3, 6],
    "loading.ramp_steps": 4,
    "master.particle": {"mr": 8.0, "alpha": 0.0, "shift": 2.7, "vf": 0.25},
}

#: master meshes [vertical, horizontal], each 1.5× finer than the previous one
MESHES = ([8, 16], [12, 24], [18, 36], [27, 54])


#: ``--set`` overrides applied on top of every case (e.g. solver.projection=vertical)
EXTRA: dict = {}


def master_dofs(mesh) -> int:
    """Displacement dofs of a degree-2 master [vertical, horizontal] (periodic across)."""
    return 2 * (mesh[0] + 2) * mesh[1]


def run(over: dict) -> tuple[dict, float, object]:
    cfg = Config().with_overrides({**BASE, **over, **EXTRA})
    t0 = time.perf_counter()
    r = simulate(cfg)
    return summarize(r), time.perf_counter() - t0, r


def convergence(steps_per_pass: int) -> None:
    print(f"### P2P and AFC under master-mesh refinement (unilateral, 2 passes, {steps_per_pass} steps/pass)\n")
    print("| master mesh | dofs | P2P-MFC | AFC | status | wall (s) |")
    print("|---|---|---|---|---|---|")
    for mesh in MESHES:
        s, wall, r = run({"master.elements": mesh, "loading.passes": 2.0, "loading.steps_per_pass": steps_per_pass})
        dofs = master_dofs(mesh)
        print(f"| {mesh} | {dofs} | {s['p2p']:.5f} | {s['afc']:.5f} | {r.status} | {wall:.0f} |", flush=True)
    print()


def timing(steps_per_pass: int) -> None:
    over = {"master.texture.rms": 0.04, "master.elements": [18, 36], "loading.passes": 3.0,
            "loading.steps_per_pass": steps_per_pass}
    s, wall, r = run(over)
    print(f"### 3-pass bilateral + particle cell (gentle 10 µm, master [18, 36], {steps_per_pass} steps/pass)\n")
    print("| steps | Newton iterations | P2P-MFC | AFC | status | wall (s) | bulk (s) | contact (s) |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| {r.n_steps} | {int(r['newton_iterations'].sum())} | {s['p2p']:.5f} | {s['afc']:.5f} | {r.status} "
          f"| {wall:.0f} | {r.timings.get('bulk', 0):.1f} | {r.timings.get('contact', 0):.1f} |\n", flush=True)


def _print_differences(names, rows) -> None:
    """The largest first and second differences of each column of ``rows`` (one row per
    scan position, the columns named by ``names``): smooth means small second ones."""
    import numpy as np

    for name, v in zip(names, np.array(rows).T):
        print(f"\nmax |Δ {name}| = {np.abs(np.diff(v)).max():.2e}, max |Δ² {name}| = {np.abs(np.diff(v, 2)).max():.2e}")
    print()


def alpha_scan(steps_per_pass: int, n: int = 7) -> None:
    """AFC and P2P at neighbouring positions 1/36 apart: differences should be smooth."""
    print(f"### AFC and P2P at α = k/36 (unilateral, master [8, 16], 2 passes, {steps_per_pass} steps/pass)\n")
    print("| α | P2P-MFC (refined, eq. 8.2) | P2P of the samples | AFC | status |")
    print("|---|---|---|---|---|")
    rows = []
    for k in range(n):
        alpha = k / 36
        s, _, r = run({"master.elements": [8, 16], "loading.passes": 2.0, "loading.steps_per_pass": steps_per_pass,
                       "master.particle": {**BASE["master.particle"], "alpha": alpha}})
        rows.append((s["p2p"], s["p2p_samples"], s["afc"]))
        print(f"| {alpha:.4f} | {s['p2p']:.6f} | {s['p2p_samples']:.6f} | {s['afc']:.6f} | {r.status} |", flush=True)
    _print_differences(("P2P (refined)", "P2P (samples)", "AFC"), rows)


def shift_scan(steps_per_pass: int, n: int = 7, mesh=(16, 32)) -> None:
    """AFC and P2P at vertical shifts d = 2.7 µm + k h_y/8, k = 0 … n − 1 (h_y the master's
    element height): the particle crosses one layer of elements in eighths, which the
    knots cannot follow (theory §10), so this is where the particle's boundary model
    shows. Smooth in d means small second differences."""
    hy = BASE["master.height"] / mesh[0]
    print(f"### AFC and P2P at d = 2.7 µm + k·h_y/8 (gentle cell, master {list(mesh)}, h_y = {hy:.4g} µm, "
          f"2 passes, {steps_per_pass} steps/pass; set: {EXTRA or 'defaults'})\n")
    print("| k | d (µm) | P2P-MFC (refined, eq. 8.2) | AFC | status |")
    print("|---|---|---|---|---|")
    rows = []
    for k in range(n):
        d = 2.7 + k * hy / 8
        s, _, r = run({"master.elements": list(mesh), "loading.passes": 2.0, "loading.steps_per_pass": steps_per_pass,
                       "master.particle": {**BASE["master.particle"], "shift": d}})
        rows.append((s["p2p"], s["afc"]))
        print(f"| {k} | {d:.4f} | {s['p2p']:.7f} | {s['afc']:.7f} | {r.status} |", flush=True)
    _print_differences(("P2P", "AFC"), rows)


#: the composite default 1 µm cells of SPEC §5, and the master meshes they are refined on
DEFAULT_CELLS = {"unilateral": {"master.particle.mr": 8.0},
                 "bilateral": {"master.particle.mr": 8.0, "master.texture.rms": 0.04}}
DEFAULT_MESHES = ([45, 54], [45, 81], [45, 108])


def checkpointed(ck: Path, cfg_of):
    """(result, wall s over all resumes) of the run kept in checkpoint ``ck``, resumed or
    started there with ``cfg_of(finished)`` (``finished``: the checkpoint when its run is
    complete, else None). A finished run is only read back: rewriting its checkpoint
    would add the read to its wall time. One extended past its end (more passes, other
    settings) is not saved again, and its wall time is the checkpoint's plus the
    extension's."""
    kept = load_checkpoint(ck) if ck.exists() else None
    finished = kept if kept is not None and kept.meta["status"] == "converged" else None
    r = simulate(cfg_of(finished), checkpoint=None if finished else ck, resume=kept)
    extended = finished is not None and r.n_steps > finished.n_steps  # slid further
    return r, (finished.meta["wall_seconds"] if finished and not extended else r.wall_seconds)


def default_cell(kind: str, workdir: Path, meshes) -> None:
    """P2P and AFC of a composite default cell under master refinement across the period."""
    import numpy as np

    workdir.mkdir(parents=True, exist_ok=True)
    fmt = (lambda v: "—" if v is None or v != v else f"{v:.5f}")  # None/NaN: no steady window
    print(f"### {kind} composite default 1 µm cell (MR 8, α = 0), 3 passes, master refinement\n")
    print("| master mesh | master dofs | status | U reached (µm) | steps (regularized) | Newton its "
          "| AFC | P2P | pass 2 / pass 3 mean | wall, all resumes (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for mesh in meshes:
        ck = workdir / f"{kind}_{mesh[0]}x{mesh[1]}.npz"
        cfg = Config().with_overrides({**DEFAULT_CELLS[kind], "master.elements": list(mesh), **EXTRA})
        r, wall = checkpointed(ck, lambda finished: cfg)
        s = summarize(r)
        u, mfc = np.asarray(r["slide"]), np.asarray(r["mfc"])
        # time averages over each pass (the steps are uneven), as the AFC
        means = [afc_of(u, mfc, r.sliding & (u >= k - 1e-9) & (u <= k + 1 + 1e-9), k, r.sliding, k + 1)
                 for k in (1.0, 2.0)]
        afc, p2p = s["afc"], s["p2p"]
        print(f"| {list(mesh)} | {master_dofs(mesh)} | {r.status[:60]} | {u.max():.4f} "
              f"| {r.n_steps} ({int(np.asarray(r['regularized']).sum())}) | {int(np.asarray(r['newton_iterations']).sum())} "
              f"| {fmt(afc)} | {fmt(p2p)} | {fmt(means[0])} / {fmt(means[1])} | {wall:.0f} |", flush=True)
        if r.converged:
            rows.append((mesh, afc, p2p))
    if len(rows) > 1:
        mesh, afc, p2p = rows[-1]
        print(f"\nagainst {list(mesh)}: " + ", ".join(
            f"{list(m)} AFC {abs(a - afc) / abs(afc):.2%}, P2P {abs(p - p2p) / abs(p2p):.2%}" for m, a, p in rows[:-1]))
    print()


def default_alpha(ks, workdir: Path, passes: float, mesh=(45, 81), figure: Path | None = None,
                  over: int = 2) -> None:
    """AFC and P2P of the unilateral composite default cell at α = k/36 on the default mesh.

    A particle moved by Δα only shifts the steady signal in time (docs/studies.md). With the
    knots following the particle (solver.mesh_follows_particle, the default; theory §10)
    every α is then the α = 0 cell slid further, and AFC and P2P are the same for all k
    once the first pass's transient is gone. With ``--set solver.mesh_follows_particle=false``
    they depend on α through where the particle and the step grid fall on the master's
    elements: the phase NH·α/2 mod 1, in elements (the "phase" column). On NH = 81,
    α = k/36 has phase k/8 mod 1, so k = 0..7 sample one element at 1/8 and every other
    position of the 1/36 grid on [−1, 1] repeats one of them. Each k keeps a checkpoint
    ``alpha_k{k}.npz`` in ``workdir`` and is resumed; the values are over pass ``over``,
    U ∈ [over − 1, over] µm (default the second pass, so runs of 2 and of 3 passes
    compare; a later pass, to compare a run extended with other dynamic settings).
    """
    import numpy as np

    workdir.mkdir(parents=True, exist_ok=True)
    nh = mesh[1]
    print(f"### unilateral composite default cell (MR 8, VF 0.25, d = 0), master {list(mesh)}, "
          f"α = k/36; AFC and P2P over pass {over}\n")
    print("| k | α | phase (elements) | status | steps (regularized) | Newton its | AFC | P2P "
          "| max / min MFC | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows, signals = [], {}
    for k in ks:
        alpha = k / 36

        def cfg_of(finished):  # a finished run is read back with the passes it slid
            slid = abs(finished.slide) / finished.config.cell.width if finished else 0.0
            return Config().with_overrides({**DEFAULT_CELLS["unilateral"], "master.elements": list(mesh),
                                            "master.particle.alpha": alpha, "loading.passes": max(passes, slid),
                                            **EXTRA})

        r, wall = checkpointed(workdir / f"alpha_k{k}.npz", cfg_of)
        u, t, mfc = np.asarray(r["slide"]), r.steps["t_over_T"], np.asarray(r["mfc"])
        w = r.sliding & (u >= over - 1.0 - 1e-9) & (u <= over + 1e-9)
        ok = r.converged or u.max() >= over - 1e-9
        nan = float("nan")
        # over whole passes, interpolated at the ends: the steps fall on the knots, which
        # follow the particle (theory §10), not on U = 1, 2
        a, p = (afc_of(t, mfc, w, over - 1.0, r.sliding, float(over)), p2p_of(mfc, w, t)) if ok else (nan, nan)
        hi, lo = (mfc[w].max(), mfc[w].min()) if ok and w.any() else (nan, nan)  # of the samples
        phase = (nh * alpha / 2) % 1.0
        print(f"| {k} | {alpha:.5f} | {phase:.3f} | {r.status[:60]} "
              f"| {r.n_steps} ({int(np.asarray(r['regularized']).sum())}) "
              f"| {int(np.asarray(r['newton_iterations']).sum())} | {a:.6f} | {p:.6f} | {hi:.6f} / {lo:.6f} "
              f"| {wall:.0f} |", flush=True)
        if ok:
            rows.append((phase, a, p))
            signals[k] = (u[r.sliding], mfc[r.sliding])
    if 0 in signals and len(signals) > 1:
        # the signal at α against the α = 0 one advanced by αT/2 (docs/studies.md)
        u0, f0 = signals[0]
        print(f"\nf_k(U) − f_0(U + α/2) over pass {over}, RMS in time / on the grid of base steps: " + ", ".join(
            "k = {}: {:.1e} / {:.1e}".format(k, *_shift_rms(u0, f0, *signals[k], k / 36, nh, over))
            for k in sorted(signals) if k))
    if figure is not None:
        _alpha_figure(figure, signals, rows, mesh, over)
    if len(rows) > 1:
        rows.sort()
        ph, a, p = (np.array(v) for v in zip(*rows))
        print(f"\nover {len(rows)} phases: AFC {a.min():.6f} to {a.max():.6f} (spread {a.max() - a.min():.2e}), "
              f"P2P {p.min():.6f} to {p.max():.6f} (spread {p.max() - p.min():.2e})")
        print("neighbouring phases: " + ", ".join(
            f"{ph[i]:.3f}→{ph[i + 1]:.3f}: ΔAFC {a[i + 1] - a[i]:+.1e}, ΔP2P {p[i + 1] - p[i]:+.1e}"
            for i in range(len(rows) - 1))
            # phase 1 is phase 0 again: the last position neighbours the first
            + (f", {ph[-1]:.3f}→1 ≡ 0: ΔAFC {a[0] - a[-1]:+.1e}, ΔP2P {p[0] - p[-1]:+.1e}" if ph[0] == 0 else ""))
    print()


def _shift_rms(u0, f0, u, f, alpha: float, nh: int, over: int = 2) -> tuple[float, float]:
    """f(U) − f0(U + α/2) over pass ``over`` (W = 1 µm: U in passes), f0 interpolated: its RMS
    in time (the snaps' dense steps weigh by their length) and its RMS on the base-step
    grid U = j/NH."""
    import numpy as np

    w = (u >= over - 1.0 - 1e-9) & (u <= over + 1e-9) & (u + alpha / 2 <= u0.max() + 1e-9)  # where f0 was computed
    uw, d = u[w], f[w] - np.interp(u[w] + alpha / 2, u0, f0)
    timed = np.sqrt(np.trapezoid(d**2, uw) / (uw[-1] - uw[0]))
    frac = (uw * nh) % 1.0
    grid = (frac < 1e-6) | (frac > 1 - 1e-6)
    return float(timed), float(np.sqrt(np.mean(d[grid] ** 2)))


def _alpha_figure(path: Path, signals: dict, rows: list, mesh, over: int = 2) -> None:
    """Pass ``over`` of each signal moved back by α/2, and AFC and P2P over the phase."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2, width_ratios=[2, 1])
    for k in sorted(signals):
        u, f = signals[k]
        w = (u >= over - 1.0 - 1e-9) & (u <= over + 1e-9)
        ax.plot(u[w] + k / 72 - (over - 1.0), f[w], lw=1, label=f"α = {k}/36")
    ax.set(xlabel=f"U/W − {over - 1} + α/2 (pass {over}, moved by the particle's shift)", ylabel="MFC",
           title=f"unilateral composite default cell, master {list(mesh)}")
    ax.legend(fontsize=7, ncol=2)
    ph, a, p = (np.array(v) for v in zip(*sorted(rows))) if rows else ([], [], [])
    bx.plot(ph, (np.asarray(a) - np.mean(a)) * 1e4, "o-", label="AFC − mean")
    bx.plot(ph, (np.asarray(p) - np.mean(p)) * 1e4, "s-", label="P2P − mean")
    bx.set(xlabel="phase N_H·α/2 mod 1 (elements)", ylabel="× 10⁻⁴", title="over one element")
    bx.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps-per-pass", type=int, default=16)
    ap.add_argument("--timing-only", action="store_true")
    ap.add_argument("--alpha-scan", action="store_true", help="only the scan of α = k/36, k = 0..N-1")
    ap.add_argument("--shift-scan", action="store_true",
                    help="only the scan of d over one element layer in eighths (gentle cell, master [16, 32])")
    ap.add_argument("--n-alpha", type=int, default=7, metavar="N", help="positions of --alpha-scan / --shift-scan")
    ap.add_argument("--default-cell", choices=sorted(DEFAULT_CELLS), default=None,
                    help="only the master refinement of this composite default 1 µm cell")
    ap.add_argument("--default-alpha", type=int, nargs="+", default=None, metavar="K",
                    help="only the unilateral composite default cell at α = K/36 on the default mesh")
    ap.add_argument("--passes", type=float, default=2.0, help="--default-alpha passes (default 2)")
    ap.add_argument("--figure", type=Path, default=None, help="--default-alpha: write this PNG")
    ap.add_argument("--over-pass", type=int, default=2, metavar="N",
                    help="--default-alpha: AFC and P2P over pass N, U ∈ [N − 1, N] µm (default 2)")
    ap.add_argument("--workdir", type=Path, default=Path("runs/bench_particles"),
                    help="checkpoints of --default-cell, resumed when present")
    ap.add_argument("--mesh", action="append", default=None, metavar="NV,NH",
                    help="--default-cell master mesh (repeatable; default 45,54 45,81 45,108)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config override applied to every case (repeatable)")
    args = ap.parse_args(argv)
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--set {item!r}: expected KEY=VALUE")
        EXTRA[key.strip()] = parse_value(value.strip())
    if args.default_cell:
        meshes = [tuple(int(v) for v in m.split(",")) for m in args.mesh] if args.mesh else DEFAULT_MESHES
        default_cell(args.default_cell, args.workdir, meshes)
        return 0
    if args.default_alpha:
        if not 1 <= args.over_pass <= args.passes:
            ap.error(f"--over-pass {args.over_pass}: must be a pass the runs slide, 1 to --passes ({args.passes:g})")
        default_alpha(args.default_alpha, args.workdir, args.passes, figure=args.figure, over=args.over_pass)
        return 0
    if args.alpha_scan:
        alpha_scan(args.steps_per_pass, args.n_alpha)
        return 0
    if args.shift_scan:
        shift_scan(args.steps_per_pass, args.n_alpha)
        return 0
    if not args.timing_only:
        convergence(args.steps_per_pass)
    timing(args.steps_per_pass)
    return 0


if __name__ == "__main__":
    sys.exit(main())

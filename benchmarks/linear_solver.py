"""PARDISO's ordering and analysis policy on the matrices a run solves (theory §7.7).

Runs a cell for ``--seconds`` and keeps the matrices of its linear solves (one
LinearSolver, i.e. the Newton tangent K, or the semi-smooth Newton's bordered matrix
where that solver ran; they differ in size). For the largest kind it prints, for
minimum-degree and nested-dissection orderings, the entries in the factors, the
analysis and the factorization + solve times (best of 5, one thread), and the
relative residual ‖Ax − b‖/‖b‖ of every kept matrix factorized with the analysis of
the first one (the policy before session 19) against its own analysis.

    python benchmarks/linear_solver.py                                 # the default cell
    python benchmarks/linear_solver.py --seconds 60 --set master.particle.mr=8 ...
"""

from __future__ import annotations

import argparse
import signal
import time

import numpy as np
import pypardiso
from threadpoolctl import threadpool_limits

import tribocell.linsolve as L
from tribocell.config import load_config
from tribocell.simulate import simulate


def _solver(ordering):
    ps = pypardiso.PyPardisoSolver(mtype=11)
    for i, v in {**L._IPARM, 2: ordering, 18: -1}.items():  # 18 < 0: report the fill
        ps.set_iparm(i, v)
    return ps


def _call(ps, phase, A, b):
    ps.set_phase(phase)
    return ps._call_pardiso(A, np.asfortranarray(b.reshape(-1, 1))).ravel()


def _best(f, k=5):
    t = []
    for _ in range(k):
        t0 = time.perf_counter()
        f()
        t.append(time.perf_counter() - t0)
    return min(t)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--seconds", type=int, default=40, help="how long the cell runs (default 40)")
    ap.add_argument("--keep", type=int, default=30, help="matrices kept per size (default 30)")
    args = ap.parse_args(argv)
    cfg = load_config(args.config, args.set).resolve()

    kept: dict[tuple, list] = {}
    orig = L.LinearSolver.solve

    def solve(self, A, b):
        lst = kept.setdefault(A.shape, [])
        if len(lst) < args.keep:
            lst.append((A.copy(), b.copy()))
        return orig(self, A, b)

    def stop(*_):
        raise KeyboardInterrupt

    L.LinearSolver.solve = solve
    signal.signal(signal.SIGALRM, stop)
    signal.alarm(args.seconds)
    try:
        simulate(cfg)
    except KeyboardInterrupt:
        pass
    finally:
        signal.alarm(0)
        L.LinearSolver.solve = orig

    with threadpool_limits(1):
        for shape, mats in sorted(kept.items(), key=lambda kv: -kv[0][0]):
            A, b = mats[len(mats) // 2]
            print(f"\n{shape[0]} unknowns, {A.nnz} entries, {len(mats)} matrices kept")
            print("| ordering | entries in the factors | analysis | factorization + solve |")
            print("|---|---|---|---|")
            for name, o in (("minimum degree", 0), ("nested dissection (METIS)", 2)):
                ps = _solver(o)
                _call(ps, 11, A, b)
                t11 = _best(lambda: _call(ps, 11, A, b))
                t23 = _best(lambda: _call(ps, 23, A, b))
                print(f"| {name} | {ps.iparm[17]} | {t11 * 1e3:.1f} ms | {t23 * 1e3:.1f} ms |")
                ps.free_memory(everything=True)
            stale, own = [], []
            ps = _solver(0)
            A0, b0 = mats[0]
            for A, b in mats[1:]:
                _call(ps, 11, A0, b0)
                x = _call(ps, 23, A, b)
                stale.append(np.linalg.norm(A @ x - b) / np.linalg.norm(b))
                _call(ps, 11, A, b)
                x = _call(ps, 23, A, b)
                own.append(np.linalg.norm(A @ x - b) / np.linalg.norm(b))
            ps.free_memory(everything=True)
            if stale:
                print(f"relative residual, analysis of the first matrix: max {max(stale):.1e}, "
                      f"{sum(r > L.LinearSolver.residual_tol for r in stale)} of {len(stale)} above "
                      f"{L.LinearSolver.residual_tol:g}; own analysis: max {max(own):.1e}")


if __name__ == "__main__":
    main()

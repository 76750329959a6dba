"""Timing of one cell: total wall time, Newton iterations, and the split between
bulk assembly, contact and linear solves, with the time of one factorization +
solve of the final tangent for comparison (issue #2 targets: default cell ≤ 15 s,
time per Newton iteration ≤ 2 × one factorization + solve).

    python benchmarks/timing.py                       # the default cell
    python benchmarks/timing.py --set cell.width=10 --set slave.height=6 ...
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tribocell.config import load_config
from tribocell.linsolve import LinearSolver
from tribocell.model import Model
from tribocell.signal import summarize
from tribocell.simulate import simulate


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    cfg = load_config(args.config, args.set).resolve()
    simulate(load_config(None, ["loading.passes=0.05", "master.elements=[4,6]"]))  # JIT warm-up
    r = simulate(cfg)
    s = summarize(r)
    its = int(r.steps["newton_iterations"].sum())
    t = r.timings
    print(f"status            : {r.status}")
    print(f"steps             : {r.n_steps} ({int(r.sliding.sum())} sliding)")
    print(f"AFC, P2P          : {s['afc']:.6f}, {s['p2p']:.3e}")
    print(f"wall time         : {r.wall_seconds:.2f} s")
    print(f"Newton iterations : {its}")
    n_sol, n_ev = int(t.get("n_solves", 0)), int(t.get("n_evaluations", 0))
    print(f"all iterations    : {n_sol} linear solves, {n_ev} evaluations (failed attempts and "
          f"line-search trials included; the bulk of {int(t.get('n_bulk_reused', 0))} reused)")
    for k in ("bulk", "contact", "solve"):
        print(f"  {k:<16}: {t.get(k, 0):7.2f} s  ({1e3 * t.get(k, 0) / max(its, 1):6.2f} ms per converged-step "
              f"iteration, {1e3 * t.get(k, 0) / max(n_sol, 1):6.2f} ms per solve)")
    per_it = r.wall_seconds / max(its, 1)
    per_solve = r.wall_seconds / max(n_sol, 1)
    # one factorization + solve of a tangent of the same pattern
    model = Model(cfg)
    st_q = np.zeros(model.n)
    cs = model.initial_state()
    ev = model.evaluate(st_q, 0.0, 0.0, cs)
    K = ev.K.copy()
    K.data[model.diag_slots] += 1.0  # the unloaded tangent is singular in V
    ls = LinearSolver()
    ls.solve(K, ev.R)  # symbolic analysis, as in a run
    n_rep = 10
    t0 = time.perf_counter()
    for _ in range(n_rep):
        ls.solve(K, ev.R)
    t_fact = (time.perf_counter() - t0) / n_rep
    print(f"one factor+solve  : {1e3 * t_fact:.2f} ms ({ls.backend}, {model.n} dofs, nnz {model.nnz})")
    print(f"wall per iteration: {1e3 * per_it:.2f} ms = {per_it / t_fact:.2f} x factor+solve "
          f"(converged-step iterations only)")
    print(f"wall per solve    : {1e3 * per_solve:.2f} ms = {per_solve / t_fact:.2f} x factor+solve "
          f"(every Newton iteration, also of failed attempts)")


if __name__ == "__main__":
    main()

"""Attempt log of a run: every solve of a step (predictor × contact solver), with its
outcome, Newton iterations, linear solves and reason, and two summaries: where the
linear solves go (pressure ramp against slide; converged against failed attempts),
and, for the slide, where the time goes by step: quasi-static or with inertia, passed
or failed, and the step's length against the last step that passed (longer: a
doubling or the return to the base step; the same; shorter: a cut-back, or a step
clipped at a grid point).

    python benchmarks/attempts.py                         # default cell, ramp + first step
    python benchmarks/attempts.py --set loading.ramp_steps=16
    python benchmarks/attempts.py --set loading.passes=0.1 --quiet
    python benchmarks/attempts.py --resume runs/crawl --seconds 300 --quiet   # a crawl, from its checkpoint
    python benchmarks/attempts.py --resume runs/crawl --seconds 300 --augmentations  # and what Uzawa does

A third summary groups the sliding attempts by their target U: a target tried at ever
shorter lengths and never passed is a point the cut-backs close in on (a wall), and
`--augmentations` records, for each augmentation of an Uzawa attempt, the node whose
multiplier changed most (eq. 7.2) with its state, gap and multipliers: whether a stall
is a node switching state, or one whose multiplier creeps the same way every time
(docs/verification.md §5b, session 36).

The failed attempts are what makes a run slow (docs/verification.md §5): most end with
"Newton stagnates (active-set cycling)", Newton cycling between held contact states
that the free states reject (theory §7.2); a converged state the slave pierces counts
as failed (theory §7.4).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np

from tribocell.checkpoint import load_checkpoint
from tribocell.config import load_config
from tribocell.simulate import simulate
from tribocell.solver import Newton, Stepper, multiplier_changes


def steps_of(log: list[dict]) -> list[dict]:
    """The sliding attempts of ``log`` grouped into steps: consecutive attempts at the
    same target and length, up to the one that passed. Each step: its ``mode``,
    ``length`` (µm), ``ok``, ``attempts``, ``seconds``, ``solves`` and ``kind``, its
    length against that of the last step that passed: "first", "longer", "same" or
    "shorter" (relative difference above 1e-6)."""
    steps, last_ok = [], None
    for a in log:
        if a["phase"] != "slide":
            continue
        s = steps[-1] if steps else None
        if s is None or s["ok"] or s["U"] != a["U"] or s["length"] != a["length"]:
            if last_ok is None:
                kind = "first"
            elif a["length"] > last_ok * (1 + 1e-6):
                kind = "longer"
            elif a["length"] < last_ok * (1 - 1e-6):
                kind = "shorter"
            else:
                kind = "same"
            s = dict(U=a["U"], length=a["length"], mode=a["mode"], kind=kind, ok=False, attempts=0, seconds=0.0,
                     solves=0)
            steps.append(s)
        s["attempts"] += 1
        s["seconds"] += a["seconds"]
        s["solves"] += a["solves"]
        if a["ok"]:
            s["ok"] = True
            last_ok = a["length"]
    return steps


def step_table(steps: list[dict]) -> list[str]:
    """Lines of a table over (mode, passed or failed, kind): steps, attempts, seconds."""
    groups = defaultdict(lambda: [0, 0, 0.0])
    for s in steps:
        g = groups[(s["mode"], "passed" if s["ok"] else "failed", s["kind"])]
        g[0] += 1
        g[1] += s["attempts"]
        g[2] += s["seconds"]
    total = sum(s["seconds"] for s in steps) or 1.0
    lines = [f"{'mode':<13}{'step':<8}{'length':<9}{'steps':>6}{'attempts':>9}{'seconds':>9}{'share':>7}"]
    for (mode, outcome, kind), (n, att, sec) in sorted(groups.items()):
        lines.append(f"{mode:<13}{outcome:<8}{kind:<9}{n:>6}{att:>9}{sec:>9.1f}{sec / total:>7.0%}")
    return lines


def target_table(log: list[dict], top: int = 10) -> list[str]:
    """Lines of a table over the targets U of the sliding attempts of ``log`` (the same
    to 10⁻⁹ µm: a slide drifts off its grid points by 10⁻¹³ µm a step), the ``top``
    costliest first: attempts, whether any passed, seconds, the lengths tried (longest
    and shortest, in base steps) and the share of the slide's attempt time."""
    groups = {}
    for a in log:
        if a["phase"] != "slide":
            continue
        g = groups.setdefault(round(a["U"], 9), dict(U=a["U"], attempts=0, passed=False, seconds=0.0, lengths=[]))
        g["attempts"] += 1
        g["passed"] |= a["ok"]
        g["seconds"] += a["seconds"]
        g["lengths"].append(a["length"] / a["base"] if a.get("base") else a["length"])
    total = sum(g["seconds"] for g in groups.values()) or 1.0
    lines = [f"{'target U (µm)':<15}{'attempts':>9}{'passed':>8}{'seconds':>9}{'share':>7}{'longest':>10}{'shortest':>10}"]
    for g in sorted(groups.values(), key=lambda g: -g["seconds"])[:top]:
        lines.append(f"{g['U']:<15.9f}{g['attempts']:>9}{'yes' if g['passed'] else 'no':>8}{g['seconds']:>9.1f}"
                     f"{g['seconds'] / total:>7.0%}{max(g['lengths']):>10.2e}{min(g['lengths']):>10.2e}")
    return lines


def augmentation_record(ev, lam_bar, t_bar, p_ref: float, W: float, mu: float) -> dict:
    """What one augmentation changed (theory eq. 7.2): the largest change of a normal
    and of a tangential multiplier, relative as in eq. 7.2, and the node (index, which
    multiplier, active, stick, weighted gap g in µm, λ and t after the solve and the
    friction limit μλκ) where the larger of the two is."""
    c = ev.contact
    dl, dt = multiplier_changes(c, lam_bar, t_bar, p_ref, W)
    i, j = int(np.argmax(dl)), int(np.argmax(dt))
    node, which = (i, "lambda") if dl[i] >= dt[j] else (j, "t")
    return dict(change=float(max(dl[i], dt[j])), node=node, which=which, active=bool(c.active[node]),
                stick=bool(c.stick[node]), gap=float(c.g[node]), lam=float(c.lam[node]), t=float(c.t[node]),
                limit=float(mu * c.lam[node] * c.kappa[node]))


def run(cfg, ck=None, seconds: float | None = None, augmentations: bool = False):
    """Simulate ``cfg`` (from the checkpoint ``ck``, if given) with every step attempt
    logged; after ``seconds`` of attempts the run is stopped as by Ctrl-C. Returns the
    result and the log. ``augmentations``: each Uzawa attempt also gets ``augs``, the
    :func:`augmentation_record` of each of its augmentations (None for a Newton solve
    that failed)."""
    log = []
    orig = Stepper._attempt
    orig_solve = Newton.solve
    t_start = time.perf_counter()
    augs, ctx = [], {"p_ref": 1.0}  # this attempt's augmentations; its p̄ (eq. 7.2)

    def solve(self, q0, U, p, cs, v_fixed=False):
        lam_bar, t_bar = cs.lam_bar.copy(), cs.t_bar.copy()
        nr = orig_solve(self, q0, U, p, cs, v_fixed)
        ok = nr.converged and nr.ev is not None
        augs.append(augmentation_record(nr.ev, lam_bar, t_bar, ctx["p_ref"], self.model.W, self.model.contact.mu)
                    if ok else None)
        return nr

    def attempt(self, q_pred, U, p, v_fixed, multipliers=None, contact_solver=None, max_iter=None, **kw):
        if seconds is not None and time.perf_counter() - t_start > seconds:
            raise KeyboardInterrupt(f"after {seconds:g} s (--seconds)")
        n0, t0, U0 = self.newton.timings.get("n_solves", 0), time.perf_counter(), self.U
        augs.clear()
        ctx["p_ref"] = self.p_bar
        out, cs = orig(self, q_pred, U, p, v_fixed, multipliers, contact_solver, max_iter, **kw)
        log.append(dict(phase="slide" if self.loop is not None else ("approach" if v_fixed else "ramp"), U=U, p=p,
                        length=abs(U - U0), base=self.loop.base if self.loop is not None else None,
                        mode="inertia" if self.dynamic else "quasi-static", solver=contact_solver or "uzawa",
                        ok=out.converged, its=out.iterations, solves=self.newton.timings.get("n_solves", 0) - n0,
                        seconds=time.perf_counter() - t0, augmentations=len(out.residuals), reason=out.reason))
        if augmentations and (contact_solver or "uzawa") == "uzawa":
            log[-1]["augs"] = list(augs)
        return out, cs

    Stepper._attempt = attempt
    if augmentations:
        Newton.solve = solve
    try:
        return simulate(cfg, resume=ck), log
    finally:
        Stepper._attempt = orig
        Newton.solve = orig_solve


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", nargs="?")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--resume", metavar="DIR_OR_NPZ", help="go on from this checkpoint (with its config and --set)")
    ap.add_argument("--seconds", type=float, metavar="S", help="stop (as Ctrl-C would) after S s of attempts")
    ap.add_argument("--quiet", action="store_true", help="print the summaries only")
    ap.add_argument("--augmentations", action="store_true",
                    help="under each failed Uzawa attempt, its last three augmentations")
    args = ap.parse_args(argv)
    ck = None
    if args.resume:
        ck = load_checkpoint(args.resume)
        cfg = ck.config.with_overrides(args.set)
    else:
        sets = args.set if any(s.startswith("loading.passes=") for s in args.set) else ["loading.passes=0.003",
                                                                                           *args.set]
        cfg = load_config(args.config, sets)
    r, log = run(cfg, ck, args.seconds, args.augmentations)
    if not args.quiet:
        for a in log:
            rel = f" {a['length'] / a['base']:.2e} base" if a["phase"] == "slide" and a["base"] else ""
            print(f"{a['phase']:<8} U {a['U']:.7f} p {a['p']:.4g}{rel} {a['mode'][:3]} {a['solver']:<10} "
                  f"{'ok  ' if a['ok'] else 'FAIL'} its {a['its']:3d} solves {a['solves']:3d} "
                  f"aug {a['augmentations']:2d} {a['seconds']:6.2f} s  {a['reason'][:60]}")
            for k, x in enumerate(a.get("augs") or []) if not a["ok"] else ():
                if k < len(a["augs"]) - 3 or x is None:
                    continue
                print(f"    augmentation {k + 1:2d}: change {x['change']:.3e} at node {x['node']} ({x['which']}, "
                      f"{'active' if x['active'] else 'open'}, {'stick' if x['stick'] else 'slip'}) "
                      f"g {x['gap']:.3e} µm, λ {x['lam']:.5g}, t {x['t']:.5g}, μλκ {x['limit']:.5g}")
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
    steps = steps_of(log)
    if steps:
        print()
        print("\n".join(step_table(steps)))
        print()
        print("\n".join(target_table(log)))


if __name__ == "__main__":
    main()

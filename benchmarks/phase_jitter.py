"""How much the discrete response depends on where a particle falls on the master's mesh.

A periodic flat slab of the master's material (W × H, the default 1 µm × 0.6 µm) holds
one circular particle; its bottom row of control points is fixed and its top row is
moved by (u_x, u_y). The slab is translation invariant along x, so the continuum
reaction on the top, (F_x, F_y), does not depend on the particle's position x_c at all:
whatever varies as x_c moves over one element is the discretization of the particle
(theory §10). The script solves the slab (finite strain, Newton to round-off) at
``--positions`` positions spread over one element and prints, per boundary model and
mesh, the mean of F_x and F_y and their spread (max − min) over the positions relative
to the mean: the jitter a unilateral cell's AFC and P2P inherit as the particle moves
(there they depend on α only through its position on the mesh, docs/verification.md §6).

    python benchmarks/phase_jitter.py                      # MR 8, 0.1, 1e-4; default mesh
    python benchmarks/phase_jitter.py --mr 8 --refine 1 2 3 --positions 3

``--refine k`` multiplies both element counts of [45, 81] by k (the finest meshes take
minutes); the extrapolated limit of the sharp model's F_x (first order in h) is printed
where three levels of the sharp model are given, and each model's mean error against it.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tribocell.slab import RADIUS, Slab, H, W

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mr", type=float, nargs="+", default=[8.0, 0.1, 1e-4])
    ap.add_argument("--refine", type=int, nargs="+", default=[1], help="multiples of the default [45, 81]")
    ap.add_argument("--widths", type=float, nargs="+", default=[1.0, 2.0, 3.0],
                    help="graded boundaries, w/h (solver.particle_boundary_width)")
    ap.add_argument("--positions", type=int, default=9, help="positions over one element (both ends)")
    ap.add_argument("--strain", type=float, default=0.01 / H, help="u_x/H = −u_y/H of the top")
    args = ap.parse_args(argv)
    models = [("sharp", 0.0)] + [("graded", w) for w in args.widths]
    ux, uy = args.strain * H, -args.strain * H
    print(f"{'MR':>7} {'mesh':>9} {'boundary':<12}{'mean F_x':>15}{'spread F_x':>12}{'mean F_y':>15}"
          f"{'spread F_y':>12}{'area/πr²−1':>12}{'s':>6}")
    for mr in args.mr:
        means = {}
        for k in args.refine:
            slab = Slab(45 * k, 81 * k)
            h = W / (81 * k)
            xs = 0.5 + h * np.linspace(0.0, 1.0, args.positions)
            for boundary, w in models:
                t0 = time.time()
                F, areas = [], []
                for xc in xs:
                    ph = slab.phase(boundary, w, mr, xc)
                    F.append(slab.reaction(ph, ux, uy))
                    areas.append(ph.area[0] / (np.pi * RADIUS**2) - 1.0)
                F = np.array(F)
                mean = F.mean(axis=0)
                spread = np.ptp(F, axis=0) / np.abs(mean)
                means[(boundary, w, k)] = mean
                label = boundary if boundary == "sharp" else f"graded {w:g}h"
                print(f"{mr:7.0e} {45 * k:>4}×{81 * k:<4} {label:<12}{mean[0]:15.7e}{spread[0]:12.2e}"
                      f"{mean[1]:15.7e}{spread[1]:12.2e}{max(areas, key=abs):12.1e}{time.time() - t0:6.0f}",
                      flush=True)
        ks = sorted(args.refine)
        if len(ks) >= 3:
            # F = F* + C h: the two finest sharp levels give F*; the coarser, a check of the order
            f1, f2, f3 = (means[("sharp", 0.0, k)] for k in ks[-3:])
            h1, h2, h3 = (1.0 / k for k in ks[-3:])
            C = (f2 - f3) / (h2 - h3)
            limit = f3 - C * h3
            ratio = (f1 - f2) / (f2 - f3)
            print(f"  MR {mr:g}: sharp F_x → {limit[0]:.6e}, F_y → {limit[1]:.6e} (extrapolated at first "
                  f"order in h; the differences between levels have the ratios {ratio[0]:.2f} and "
                  f"{ratio[1]:.2f}, first order: {(h1 - h2) / (h2 - h3):.2f})")
            for (boundary, w, k), v in sorted(means.items(), key=lambda kv: (kv[0][2], kv[0][1])):
                label = boundary if boundary == "sharp" else f"graded {w:g}h"
                err = v / limit - 1.0
                print(f"    {45 * k}×{81 * k} {label:<12} error F_x {err[0]:+.2%}, F_y {err[1]:+.2%}")

if __name__ == "__main__":
    main()

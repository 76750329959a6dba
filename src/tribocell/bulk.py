"""Body residual and tangent: total Lagrangian, plane strain (docs/theory.md §4).

f_int[a,i] = Σ_q P_ij(F_q) ∂N_a/∂X_j w_q,   K[a i, b k] = Σ_q ∂N_a/∂X_j A_ijkl ∂N_b/∂X_l w_q
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .materials import stress_tangent


@njit(cache=True)
def assemble_bulk(u, conn, dNdX, wdet, model, Kq, Gq, dof0, want_matrix, f_out, ke_out):
    """Internal forces (added to f_out) and element matrices ke_out of one body.

    u: full displacement vector of all bodies; dof0: offset of this body's dofs.
    Kq, Gq: (n_el, n_q) moduli at quadrature points (MPa); model: (n_el, n_q) material
    ids (:data:`tribocell.materials.MODELS`), so a particle may have its own model.
    Returns (strain energy, minimum J). The minimum J ≤ 0 flags an inverted element.
    """
    n_el, n_q, n_loc = dNdX.shape[0], dNdX.shape[1], dNdX.shape[2]
    F = np.empty((2, 2))
    P = np.empty((2, 2))
    A = np.empty((2, 2, 2, 2))
    energy = 0.0
    jmin = np.inf
    for e in range(n_el):
        if want_matrix:
            for r in range(2 * n_loc):
                for c in range(2 * n_loc):
                    ke_out[e, r, c] = 0.0
        for q in range(n_q):
            F[0, 0] = 1.0
            F[0, 1] = 0.0
            F[1, 0] = 0.0
            F[1, 1] = 1.0
            for a in range(n_loc):
                d = dof0 + 2 * conn[e, a]
                for i in range(2):
                    for j in range(2):
                        F[i, j] += u[d + i] * dNdX[e, q, a, j]
            psi, J = stress_tangent(model[e, q], Kq[e, q], Gq[e, q], F, P, A)
            if J < jmin:
                jmin = J
            if J <= 0.0:
                continue
            w = wdet[e, q]
            energy += psi * w
            for a in range(n_loc):
                d = dof0 + 2 * conn[e, a]
                for i in range(2):
                    f_out[d + i] += w * (P[i, 0] * dNdX[e, q, a, 0] + P[i, 1] * dNdX[e, q, a, 1])
            if want_matrix:
                for a in range(n_loc):
                    for i in range(2):
                        # B_a,i contracted with A: C_kl = Σ_j dN_a/dX_j A_ijkl
                        c00 = dNdX[e, q, a, 0] * A[i, 0, 0, 0] + dNdX[e, q, a, 1] * A[i, 1, 0, 0]
                        c01 = dNdX[e, q, a, 0] * A[i, 0, 0, 1] + dNdX[e, q, a, 1] * A[i, 1, 0, 1]
                        c10 = dNdX[e, q, a, 0] * A[i, 0, 1, 0] + dNdX[e, q, a, 1] * A[i, 1, 1, 0]
                        c11 = dNdX[e, q, a, 0] * A[i, 0, 1, 1] + dNdX[e, q, a, 1] * A[i, 1, 1, 1]
                        r = 2 * a + i
                        for b in range(n_loc):
                            gx = dNdX[e, q, b, 0]
                            gy = dNdX[e, q, b, 1]
                            ke_out[e, r, 2 * b] += w * (c00 * gx + c01 * gy)
                            ke_out[e, r, 2 * b + 1] += w * (c10 * gx + c11 * gy)
    return energy, jmin


@njit(cache=True)
def scatter(ke, slots, data):
    """data[slots[e, r, c]] += ke[e, r, c] for slots ≥ 0 (reduced CSR assembly)."""
    n_el, n_r, n_c = ke.shape
    for e in range(n_el):
        for r in range(n_r):
            for c in range(n_c):
                s = slots[e, r, c]
                if s >= 0:
                    data[s] += ke[e, r, c]

"""Body residual and tangent: total Lagrangian, plane strain (docs/theory.md §4).

f_int[a,i] = Σ_q P_ij(F_q) ∂N_a/∂X_j w_q,   K[a i, b k] = Σ_q ∂N_a/∂X_j A_ijkl ∂N_b/∂X_l w_q
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .materials import linear_stress_tangent, stress_tangent


@njit(cache=True)
def assemble_bulk(u, conn, dNdX, wdet, model, Kq, Gq, dof0, want_matrix, f_out, slots, data, KLq, GLq):
    """Internal forces (added to f_out) and tangent of one body (added to the CSR data).

    u: full displacement vector of all bodies; dof0: offset of this body's dofs.
    Kq, Gq: (n_el, n_q) moduli at quadrature points (MPa); model: (n_el, n_q) material
    ids (:data:`tribocell.materials.MODELS`), so a particle may have its own model.
    KLq, GLq: (n_el, n_q) moduli of a small-strain linear energy added at each point
    (theory §10.5: the share of a particle integrated as a linear fictitious material),
    or (0, 0) arrays where there is none. A point whose hyperelastic moduli are both 0
    has no hyperelastic energy, so its J is not checked.
    slots[e, r, c]: the CSR position of element e's entry (r, c), −1 where a dof is
    constrained; data: the CSR values (unused when ``want_matrix`` is False).

    The tangent of a hyperelastic energy has the major symmetry A_ijkl = A_klij, so
    each element matrix is symmetric: only its upper triangle (b ≥ a) is integrated and
    the lower one is read from it while scattering.
    Returns (strain energy, minimum J). The minimum J ≤ 0 flags an inverted element.
    """
    n_el, n_q, n_loc = dNdX.shape[0], dNdX.shape[1], dNdX.shape[2]
    n_d = 2 * n_loc
    F = np.empty((2, 2))
    P = np.empty((2, 2))
    A = np.empty((2, 2, 2, 2))
    ke = np.empty((n_d, n_d))
    energy = 0.0
    jmin = np.inf
    linear = KLq.shape[0] > 0
    for e in range(n_el):
        if want_matrix:
            ke[:, :] = 0.0
        for q in range(n_q):
            f00, f01, f10, f11 = 1.0, 0.0, 0.0, 1.0
            for a in range(n_loc):
                d = dof0 + 2 * conn[e, a]
                g0, g1 = dNdX[e, q, a, 0], dNdX[e, q, a, 1]
                f00 += u[d] * g0
                f01 += u[d] * g1
                f10 += u[d + 1] * g0
                f11 += u[d + 1] * g1
            F[0, 0], F[0, 1], F[1, 0], F[1, 1] = f00, f01, f10, f11
            if Kq[e, q] > 0.0 or Gq[e, q] > 0.0:
                psi, J = stress_tangent(model[e, q], Kq[e, q], Gq[e, q], F, P, A)
                if J < jmin:
                    jmin = J
                if J <= 0.0:
                    continue
            else:
                psi = 0.0
                P[:, :] = 0.0
                A[:, :, :, :] = 0.0
            if linear and (KLq[e, q] > 0.0 or GLq[e, q] > 0.0):
                psi += linear_stress_tangent(KLq[e, q], GLq[e, q], F, P, A)
            w = wdet[e, q]
            energy += psi * w
            for a in range(n_loc):
                d = dof0 + 2 * conn[e, a]
                g0, g1 = dNdX[e, q, a, 0], dNdX[e, q, a, 1]
                f_out[d] += w * (P[0, 0] * g0 + P[0, 1] * g1)
                f_out[d + 1] += w * (P[1, 0] * g0 + P[1, 1] * g1)
            if want_matrix:
                for a in range(n_loc):
                    g0, g1 = w * dNdX[e, q, a, 0], w * dNdX[e, q, a, 1]
                    for i in range(2):
                        # row (a, i) of B^T A: C_kl = w Σ_j dN_a/dX_j A_ijkl
                        c00 = g0 * A[i, 0, 0, 0] + g1 * A[i, 1, 0, 0]
                        c01 = g0 * A[i, 0, 0, 1] + g1 * A[i, 1, 0, 1]
                        c10 = g0 * A[i, 0, 1, 0] + g1 * A[i, 1, 1, 0]
                        c11 = g0 * A[i, 0, 1, 1] + g1 * A[i, 1, 1, 1]
                        r = 2 * a + i
                        for b in range(a, n_loc):
                            gx, gy = dNdX[e, q, b, 0], dNdX[e, q, b, 1]
                            ke[r, 2 * b] += c00 * gx + c01 * gy
                            ke[r, 2 * b + 1] += c10 * gx + c11 * gy
        if want_matrix:
            for r in range(n_d):
                for c in range(n_d):
                    s = slots[e, r, c]
                    if s >= 0:
                        # (r, c) below the diagonal block row: its mirror (c, r) holds it
                        data[s] += ke[r, c] if c // 2 >= r // 2 else ke[c, r]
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

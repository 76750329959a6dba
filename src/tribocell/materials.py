"""Compressible hyperelastic energies in plane strain (C₃₃ = 1), docs/theory.md §1.

A material is its scalar energy ψ(I₁, J) with I₁ = tr C (3-D trace, so I₁ = F:F + 1
in plane strain) and J = det F. It supplies ψ and its first and second partial
derivatives; the first Piola stress P and the tangent A = ∂P/∂F follow generically
(theory eq. 1.4–1.5), in :func:`stress_tangent`.

Models (K bulk, G shear modulus, small-strain values):

* ``ogden_type`` (id 0): ψ = K/4 (J² − 1 − 2 ln J) + G/2 (J^{-2/3} I₁ − 3)   (eq. 1.2)
* ``neo_hookean`` (id 1): ψ = λ/4 (J² − 1 − 2 ln J) − G ln J + G/2 (I₁ − 3),
  λ = K − 2G/3                                                              (eq. 1.3)
"""

from __future__ import annotations

import numpy as np
from numba import njit

MODELS = {"ogden_type": 0, "neo_hookean": 1}


@njit(cache=True)
def energy_derivatives(model, K, G, I1, J):
    """ψ, ψ_I1, ψ_J, ψ_I1I1, ψ_I1J, ψ_JJ of the model at (I1, J)."""
    lnJ = np.log(J)
    if model == 0:
        j23 = J ** (-2.0 / 3.0)
        psi = 0.25 * K * (J * J - 1.0 - 2.0 * lnJ) + 0.5 * G * (j23 * I1 - 3.0)
        p1 = 0.5 * G * j23
        pJ = 0.5 * K * (J - 1.0 / J) - G / 3.0 * j23 / J * I1
        p11 = 0.0
        p1J = -G / 3.0 * j23 / J
        pJJ = 0.5 * K * (1.0 + 1.0 / (J * J)) + 5.0 * G / 9.0 * j23 / (J * J) * I1
    else:
        lam = K - 2.0 * G / 3.0
        psi = 0.25 * lam * (J * J - 1.0 - 2.0 * lnJ) - G * lnJ + 0.5 * G * (I1 - 3.0)
        p1 = 0.5 * G
        pJ = 0.5 * lam * (J - 1.0 / J) - G / J
        p11 = 0.0
        p1J = 0.0
        pJJ = 0.5 * lam * (1.0 + 1.0 / (J * J)) + G / (J * J)
    return psi, p1, pJ, p11, p1J, pJJ


@njit(cache=True)
def stress_tangent(model, K, G, F, P, A):
    """Fill P (2×2) and A (2×2×2×2, A[i,j,k,l] = ∂P_ij/∂F_kl); return (ψ, J).

    P = 2ψ₁ F + ψ_J J F⁻ᵀ; A from differentiating that once more (theory eq. 1.5).
    Returns J ≤ 0 without touching P, A when the element is inverted.
    """
    J = F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]
    if J <= 0.0:
        return np.inf, J
    I1 = F[0, 0] ** 2 + F[0, 1] ** 2 + F[1, 0] ** 2 + F[1, 1] ** 2 + 1.0
    psi, p1, pJ, p11, p1J, pJJ = energy_derivatives(model, K, G, I1, J)
    # cofactor H = J F^{-T} = dJ/dF
    H = np.empty((2, 2))
    H[0, 0] = F[1, 1]
    H[0, 1] = -F[1, 0]
    H[1, 0] = -F[0, 1]
    H[1, 1] = F[0, 0]
    for i in range(2):
        for j in range(2):
            P[i, j] = 2.0 * p1 * F[i, j] + pJ * H[i, j]
    # d H_ij / d F_kl = (H_ij H_kl - H_il H_kj) / J
    for i in range(2):
        for j in range(2):
            for k in range(2):
                for l in range(2):
                    a = 4.0 * p11 * F[i, j] * F[k, l]
                    a += 2.0 * p1J * (F[i, j] * H[k, l] + H[i, j] * F[k, l])
                    a += pJJ * H[i, j] * H[k, l]
                    a += pJ * (H[i, j] * H[k, l] - H[i, l] * H[k, j]) / J
                    if i == k and j == l:
                        a += 2.0 * p1
                    A[i, j, k, l] = a
    return psi, J


@njit(cache=True)
def linear_stress_tangent(K, G, F, P, A):
    """Add the small-strain isotropic energy ψ_L = λ/2 (tr ε)² + G ε:ε, ε = sym(F − I),
    λ = K − 2G/3 (theory eq. 10.11), to P and A; return ψ_L. Defined for every F."""
    lam = K - 2.0 * G / 3.0
    e00 = F[0, 0] - 1.0
    e11 = F[1, 1] - 1.0
    e01 = 0.5 * (F[0, 1] + F[1, 0])
    tr = e00 + e11
    P[0, 0] += lam * tr + 2.0 * G * e00
    P[1, 1] += lam * tr + 2.0 * G * e11
    P[0, 1] += 2.0 * G * e01
    P[1, 0] += 2.0 * G * e01
    for i in range(2):
        for k in range(2):
            A[i, i, k, k] += lam
            A[i, k, i, k] += G
            A[i, k, k, i] += G
    return 0.5 * lam * tr * tr + G * (e00 * e00 + e11 * e11 + 2.0 * e01 * e01)


def energy(model: str, K: float, G: float, F: np.ndarray) -> float:
    """ψ(F) for a 2×2 deformation gradient (reference implementation for tests)."""
    F = np.asarray(F, float)
    J = np.linalg.det(F)
    I1 = float(np.sum(F * F) + 1.0)
    return float(energy_derivatives(MODELS[model], K, G, I1, J)[0])


def stress(model: str, K: float, G: float, F: np.ndarray):
    """(P, A) for a 2×2 F: first Piola stress (MPa) and its tangent."""
    P = np.zeros((2, 2))
    A = np.zeros((2, 2, 2, 2))
    stress_tangent(MODELS[model], K, G, np.asarray(F, float), P, A)
    return P, A

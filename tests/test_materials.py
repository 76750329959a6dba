"""Hyperelastic energies: stress and tangent against finite differences and the
small-strain moduli K and G (docs/theory.md §1)."""

import numpy as np
import pytest

from tribocell.materials import energy, stress

MODELS = ["ogden_type", "neo_hookean"]
K, G = 12.0, 1.0


def _random_F(seed):
    rng = np.random.default_rng(seed)
    F = np.eye(2) + 0.3 * rng.standard_normal((2, 2))
    if np.linalg.det(F) <= 0.2:
        F[0, 0] += 1.0
    return F


def _d_dF(fun, F, h=1e-6):
    """Central differences of fun(F) with respect to F: result[..., k, l]."""
    cols = {}
    for k in range(2):
        for l in range(2):
            E = np.zeros((2, 2))
            E[k, l] = h
            cols[k, l] = (np.asarray(fun(F + E)) - np.asarray(fun(F - E))) / (2 * h)
    out = np.zeros(np.shape(cols[0, 0]) + (2, 2))
    for (k, l), v in cols.items():
        out[..., k, l] = v
    return out


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("seed", range(4))
def test_stress_is_energy_derivative(model, seed):
    F = _random_F(seed)
    P, _ = stress(model, K, G, F)
    Pfd = _d_dF(lambda X: energy(model, K, G, X), F)
    assert np.allclose(P, Pfd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("seed", range(4))
def test_tangent_is_stress_derivative(model, seed):
    F = _random_F(seed)
    _, A = stress(model, K, G, F)
    Afd = _d_dF(lambda X: stress(model, K, G, X)[0], F)
    assert np.allclose(A, Afd, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("model", MODELS)
def test_small_strain_limit_is_linear_elasticity(model):
    """P → λ tr(ε) I + 2G ε (plane strain, λ = K − 2G/3) as ε → 0."""
    H = np.array([[0.3, -0.7], [0.2, 0.5]])
    d = 1e-7
    P, _ = stress(model, K, G, np.eye(2) + d * H)
    eps = 0.5 * (H + H.T)
    lam = K - 2 * G / 3
    P_lin = lam * np.trace(eps) * np.eye(2) + 2 * G * eps
    assert np.allclose(P / d, P_lin, rtol=1e-5)
    assert np.allclose(stress(model, K, G, np.eye(2))[0], 0.0, atol=1e-14)
    assert energy(model, K, G, np.eye(2)) == pytest.approx(0.0, abs=1e-14)


@pytest.mark.parametrize("model", MODELS)
def test_energy_is_objective(model):
    F = _random_F(7)
    c, s = np.cos(0.7), np.sin(0.7)
    Q = np.array([[c, -s], [s, c]])
    assert energy(model, K, G, Q @ F) == pytest.approx(energy(model, K, G, F), rel=1e-12)

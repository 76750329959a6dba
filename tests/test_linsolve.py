"""The PARDISO analysis policy of theory §7.7: an attempt's solves do not depend on the
matrices solved before it, and a solve with a poor residual is analysed anew."""

import numpy as np
import pytest
import scipy.sparse as sp

from tribocell.linsolve import _HAVE_PARDISO, LinearSolver

pytestmark = pytest.mark.skipif(not _HAVE_PARDISO, reason="PARDISO (MKL) is not on this platform")


def bordered(n, m, closed, seed):
    """[[K, B], [Bᵀ, D]] with K SPD and D = 1 on the open rows, 0 on the closed ones,
    the structure the semi-smooth Newton's matrix has (D's zeros stay stored entries, so
    the pattern does not change with the active set)."""
    rng = np.random.default_rng(seed)
    K = sp.diags([-1.0, 2.5, -1.0], [-1, 0, 1], shape=(n, n)) + sp.diags(rng.random(n) * 0.1)
    B = sp.random(n, m, density=0.3, random_state=seed) + sp.eye(n, m)
    top = sp.hstack([K, B]).tocoo()
    bottom = B.T.tocoo()
    rows = np.concatenate([top.row, bottom.row + n, n + np.arange(m)])
    cols = np.concatenate([top.col, bottom.col, n + np.arange(m)])
    vals = np.concatenate([top.data, bottom.data, np.where(closed, 0.0, 1.0)])
    A = sp.csr_matrix((vals, (rows, cols)), shape=(n + m, n + m))
    A.sort_indices()
    return A


def test_an_analysed_anew_solve_does_not_depend_on_the_matrices_before_it():
    n, m = 60, 20
    A1 = bordered(n, m, np.zeros(m, bool), 1)
    A2 = bordered(n, m, np.arange(m) % 2 == 0, 1)
    assert A1.nnz == A2.nnz and (A1.indices == A2.indices).all()
    b = np.random.default_rng(2).random(n + m)
    fresh = LinearSolver("pardiso").solve(A2, b)
    s = LinearSolver("pardiso")
    s.solve(A1, b)
    s.reanalyse()
    x = s.solve(A2, b)
    np.testing.assert_array_equal(x, fresh)  # bit for bit: what a resumed run relies on
    assert s.n_analyses == 2 and s.n_reanalysed == 0


def test_a_solve_whose_residual_exceeds_the_bound_is_analysed_anew_and_redone():
    n, m = 60, 20
    A1 = bordered(n, m, np.zeros(m, bool), 3)
    A2 = bordered(n, m, np.ones(m, bool), 3)
    b = np.random.default_rng(4).random(n + m)
    s = LinearSolver("pardiso")
    s.solve(A1, b)
    s.residual_tol = 0.0  # every residual of a reused analysis is above it
    x = s.solve(A2, b)
    assert s.n_analyses == 2 and s.n_reanalysed == 1
    np.testing.assert_array_equal(x, LinearSolver("pardiso").solve(A2, b))
    assert np.linalg.norm(A2 @ x - b) <= 1e-12 * np.linalg.norm(b)
    # with the default bound a reused analysis that solves accurately is kept
    s2 = LinearSolver("pardiso")
    s2.solve(A2, b)
    x2 = s2.solve(A2, 2 * b)
    assert s2.n_analyses == 1 and s2.n_reanalysed == 0
    assert np.linalg.norm(A2 @ x2 - 2 * b) <= 1e-10 * np.linalg.norm(2 * b)

"""Sparse direct solves behind one interface (DESIGN: pypardiso, scipy fallback).

PARDISO splits a solve into an analysis (phase 11: fill-reducing ordering, and, for
these nonsymmetric matrices, a scaling and a weighted matching that move large entries
onto the diagonal) and the numerical factorization and solve (phase 23). The ordering
depends only on the sparsity pattern, fixed for a run, but the scaling and matching
depend on the matrix values. So (docs/theory.md §7.7):

* every step attempt starts with an analysis of its own first matrix
  (:meth:`LinearSolver.reanalyse`): a step then does not depend on which matrices the
  run solved before it, and a resumed run repeats the uninterrupted one bit for bit;
* within an attempt the analysis is reused, and each solve checks its relative residual
  ‖Ax − b‖/‖b‖; where the matrix has drifted from the analysed one so far that PARDISO
  had to perturb pivots and the residual exceeds :attr:`LinearSolver.residual_tol`
  (seen with the semi-smooth Newton's bordered matrix once the active set changes:
  1e-3), the matrix is analysed anew and solved again.

Where MKL is missing, scipy's SuperLU with the MMD_AT_PLUS_A ordering is used (never its
default COLAMD ordering: 3–10× slower here).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

try:  # pragma: no cover - depends on the platform
    import pypardiso as _pypardiso

    _HAVE_PARDISO = True
except Exception:  # ImportError or a missing MKL runtime
    _HAVE_PARDISO = False


#: PARDISO's options (1-based, as in MKL's documentation); the rest stay 0. MKL's
#: defaults for real nonsymmetric matrices but for the ordering: minimum degree, not
#: METIS nested dissection, factorizes these 2D matrices with 5–9 % fewer factor
#: entries and 12–20 % faster (benchmarks/linear_solver.py, docs/verification.md §5)
_IPARM = {
    1: 1,  # these values, not MKL's defaults
    2: 0,  # fill-reducing ordering: minimum degree
    10: 13,  # pivots below 1e-13 ‖A‖ are perturbed
    11: 1,  # scaling ...
    13: 1,  # ... and weighted matching (both from the analysed matrix's values)
    12: 0,  # solve A x = b, not the transposed system
}


class LinearSolver:
    """Solve A x = b for matrices that share one sparsity pattern."""

    #: relative residual above which a PARDISO solve is redone after a fresh analysis
    residual_tol = 1e-10

    def __init__(self, backend: str = "auto"):
        if backend == "auto":
            backend = "pardiso" if _HAVE_PARDISO else "splu"
        if backend == "pardiso" and not _HAVE_PARDISO:
            raise RuntimeError("pypardiso is not available on this machine; use backend='splu'")
        self.backend = backend
        self._ps = None
        self._pattern = None
        self._stale = True  # the next solve analyses its matrix first
        #: how many analyses were done, and how many of them a poor residual forced
        self.n_analyses = 0
        self.n_reanalysed = 0

    def reanalyse(self):
        """Let the next solve analyse its own matrix (called at each step attempt)."""
        self._stale = True

    def solve(self, A: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
        if self.backend == "splu":
            lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")
            return lu.solve(b)
        return self._solve_pardiso(A, b)

    def _analyse(self, A):
        if self._ps is None or self._pattern != (A.shape, A.nnz):
            self.release()
            self._ps = _pypardiso.PyPardisoSolver(mtype=11)
            for i, v in _IPARM.items():
                self._ps.set_iparm(i, v)
            self._pattern = (A.shape, A.nnz)  # one solver per sparsity pattern
        self._ps.set_phase(11)
        self._ps._call_pardiso(A, np.zeros((A.shape[0], 1), order="F"))
        self._stale = False
        self.n_analyses += 1

    def _factor_solve(self, A, b):
        self._ps.set_phase(23)
        return self._ps._call_pardiso(A, np.asfortranarray(b.reshape(-1, 1))).ravel()

    def _solve_pardiso(self, A, b):
        fresh = self._stale or self._pattern != (A.shape, A.nnz)  # None until analysed
        if fresh:
            self._analyse(A)
        x = self._factor_solve(A, b)
        if not fresh:
            nb = np.linalg.norm(b)
            if nb > 0 and not np.linalg.norm(A @ x - b) <= self.residual_tol * nb:
                self._analyse(A)
                self.n_reanalysed += 1
                x = self._factor_solve(A, b)
        return x

    def release(self):
        if self._ps is not None:
            self._ps.free_memory(everything=True)
            self._ps = None
            self._pattern = None

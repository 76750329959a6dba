"""Sparse direct solves behind one interface (DESIGN: pypardiso, scipy fallback).

PARDISO's symbolic analysis depends only on the sparsity pattern, which is fixed for a
run, so it is done once (phase 11) and every Newton iteration does only the numerical
factorization and solve (phase 23). Where MKL is missing, scipy's SuperLU with the
MMD_AT_PLUS_A ordering is used (never its default COLAMD ordering: 3–10× slower here).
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


class LinearSolver:
    """Solve A x = b for matrices that share one sparsity pattern."""

    def __init__(self, backend: str = "auto"):
        if backend == "auto":
            backend = "pardiso" if _HAVE_PARDISO else "splu"
        if backend == "pardiso" and not _HAVE_PARDISO:
            raise RuntimeError("pypardiso is not available on this machine; use backend='splu'")
        self.backend = backend
        self._ps = None
        self._pattern = None

    def solve(self, A: sp.csr_matrix, b: np.ndarray) -> np.ndarray:
        if self.backend == "splu":
            lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A")
            return lu.solve(b)
        return self._solve_pardiso(A, b)

    def _solve_pardiso(self, A, b):
        if self._ps is None or self._pattern != (A.shape, A.nnz):
            self._ps = _pypardiso.PyPardisoSolver(mtype=11)
            self._ps.set_iparm(12, 0)  # CSR input, no transpose
            self._ps.set_phase(11)
            self._ps._call_pardiso(A, np.zeros((A.shape[0], 1), order="F"))
            self._pattern = (A.shape, A.nnz)  # one solver per sparsity pattern
        self._ps.set_phase(23)
        x = self._ps._call_pardiso(A, np.asfortranarray(b.reshape(-1, 1)))
        return x.ravel()

    def release(self):
        if self._ps is not None:
            self._ps.free_memory(everything=True)
            self._ps = None

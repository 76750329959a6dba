"""Uniform B-spline bases on [0, 1]: periodic (x direction) and open (y direction).

Bases are built with scipy.interpolate.BSpline; this module adds the periodic folding
and the element bookkeeping (docs/theory.md §3). On the uniform periodic basis every
element carries the same p+1 polynomial pieces, so :meth:`Basis1D.eval` evaluates
them in the element's local coordinate from coefficients fitted once to scipy's
values, instead of all n + p functions at every point (the contact's projection
evaluates the slave's basis some 80 000 times in a 3-pass run).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline


@dataclass
class Basis1D:
    """Uniform B-spline basis of degree ``degree`` on ``n_elements`` elements of [0, 1].

    Periodic: ``n_elements`` functions, C^{p-1} across x = 0 ≡ 1.
    Open: ``n_elements + degree`` functions, interpolatory at both ends.
    """

    degree: int
    n_elements: int
    periodic: bool
    _splines: list = field(init=False, repr=False)

    def __post_init__(self):
        p, n = self.degree, self.n_elements
        if self.periodic:
            if n < p:
                raise ValueError(f"a periodic basis of degree {p} needs ≥ {p} elements, got {n}")
            t = np.arange(-p, n + p + 1, dtype=float) / n
        else:
            t = np.r_[np.zeros(p), np.linspace(0.0, 1.0, n + 1), np.ones(p)]
        n_ext = n + p
        spl = BSpline(t, np.eye(n_ext), p, extrapolate=False)
        self._splines = [spl] + [spl.derivative(k) for k in range(1, p + 1)]
        self._local = None
        if self.periodic:
            # the pieces on element 0 in its local coordinate s = n x ∈ [0, 1], as
            # power-series coefficients (p+1 powers × p+1 functions) for each derivative;
            # p+1 distinct samples fit the degree-p pieces exactly
            sj = (np.arange(p + 1) + 0.5) / (p + 1)
            S = sj[:, None] ** np.arange(p + 1)[None, :]
            self._local = [np.linalg.solve(S, f(sj / n)[:, : p + 1]) for f in self._splines]

    @property
    def n_functions(self) -> int:
        return self.n_elements if self.periodic else self.n_elements + self.degree

    def element_of(self, x: np.ndarray) -> np.ndarray:
        """Element index of parameters x ∈ [0, 1] (x = 1 belongs to the last element)."""
        return np.minimum((np.asarray(x) * self.n_elements).astype(int), self.n_elements - 1)

    def eval(self, x, nu: int = 0, element=None):
        """Nonzero basis functions (or their nu-th derivatives) at x ∈ [0, 1].

        Returns ``(values, indices)``, both of shape (len(x), p+1): the p+1 functions
        that are nonzero on the element holding each x, and their global indices.
        ``element`` forces the element (for points on element boundaries).
        """
        x = np.atleast_1d(np.asarray(x, float))
        e = self.element_of(x) if element is None else np.asarray(element)
        p = self.degree
        if nu > p:
            return np.zeros((len(x), p + 1)), self._indices(e)
        if self._local is not None:
            s = np.clip(x * self.n_elements - e, 0.0, 1.0)
            return (s[:, None] ** np.arange(p + 1)[None, :]) @ self._local[nu], self._indices(e)
        # keep the point inside its element for the evaluation (extrapolate=False)
        xe = np.clip(x, e / self.n_elements, (e + 1) / self.n_elements)
        full = self._splines[nu](xe)
        full = np.nan_to_num(full)
        cols = e[:, None] + np.arange(p + 1)[None, :]
        vals = np.take_along_axis(full, cols, axis=1)
        return vals, self._indices(e)

    def dense(self, x, nu: int = 0) -> np.ndarray:
        """Matrix (len(x), n_functions) of the basis functions (or nu-th derivatives) at x."""
        vals, idx = self.eval(x, nu)
        out = np.zeros((len(vals), self.n_functions))
        np.add.at(out, (np.arange(len(vals))[:, None], idx), vals)
        return out

    def _indices(self, e):
        cols = np.asarray(e)[:, None] + np.arange(self.degree + 1)[None, :]
        return cols % self.n_elements if self.periodic else cols


def periodic_shift(basis: Basis1D, s: float) -> np.ndarray:
    """Matrix S (n × n) with Σ_i (S c)_i N_i(x) ≈ Σ_i c_i N_i(x + s) on a periodic basis.

    The L2 projection of the shifted spline onto the basis (theory §7.6 eq. 7.3): exact
    when s is a multiple of the element size, accurate to O(h^{p+1}) otherwise.
    """
    if not basis.periodic:
        raise ValueError("periodic_shift needs a periodic basis")
    x, w, _ = gauss_points(basis.n_elements, basis.degree + 1)
    A, B = basis.dense(x), basis.dense((x + s) % 1.0)
    Aw = A.T * w
    return np.linalg.solve(Aw @ A, Aw @ B)


def gauss_points(n_elements: int, n_points: int):
    """Gauss–Legendre rule on each element of a uniform partition of [0, 1].

    Returns ``(x, w, e)``: points, weights (summing to 1) and element indices, each of
    shape (n_elements * n_points,), element-major.
    """
    g, gw = np.polynomial.legendre.leggauss(n_points)
    h = 1.0 / n_elements
    e = np.repeat(np.arange(n_elements), n_points)
    x = (e + 0.5 + 0.5 * np.tile(g, n_elements)) * h
    w = np.tile(gw, n_elements) * 0.5 * h
    return x, w, e

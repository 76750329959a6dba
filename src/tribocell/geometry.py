"""Exact body maps X(ξ, η) and their tensor-product B-spline discretization.

Each body occupies the parametric square (ξ, η) ∈ [0, 1]², periodic in ξ
(docs/theory.md §2–3):

    slave:  X = W ξ,       Y = -H_s (1 - η) + h_s(X) η           (η = 1: contact surface)
    master: X = W ξ + s,   Y = c + h_m(X) (1 - η) + H_m η          (η = 0: contact surface)

with c = max h_s - min h_m, so that the master's lowest point rests on the slave's
highest point at t = 0, and s the offset of the master's knot lines that follow its
particle (``Config.mesh_shift``, theory §10; 0 without one). The geometry is exact
(evaluated at quadrature points); the displacement lives in the B-spline space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .spline import Basis1D, gauss_points
from .texture import FourierProfile


@dataclass
class BodyMap:
    """Exact map of one body; ``contact_at_top`` is True for the slave."""

    width: float
    height: float
    profile: FourierProfile
    contact_at_top: bool
    offset: float = 0.0  # c for the master, 0 for the slave
    shift: float = 0.0  # µm, s: X = W ξ + s (the master's knots following its particle)

    def __call__(self, xi, eta):
        """X, Y and the Jacobian d(X,Y)/d(ξ,η) as arrays (..., 2) and (..., 2, 2)."""
        xi, eta = np.broadcast_arrays(np.asarray(xi, float), np.asarray(eta, float))
        x = self.width * xi + self.shift
        h, dh = self.profile(x), self.profile(x, 1) * self.width
        if self.contact_at_top:
            y = -self.height * (1 - eta) + h * eta
            dy_dxi, dy_deta = dh * eta, self.height + h
        else:
            y = self.offset + h * (1 - eta) + self.height * eta
            dy_dxi, dy_deta = dh * (1 - eta), self.height - h
        X = np.stack([x, y], axis=-1)
        jac = np.zeros(xi.shape + (2, 2))
        jac[..., 0, 0] = self.width
        jac[..., 1, 0] = dy_dxi
        jac[..., 1, 1] = dy_deta
        return X, jac

    def second_derivatives(self, xi, eta):
        """∂²(X, Y)/∂(ξ, η)², shape (..., 2, 3): for X and Y, the ξξ, ξη and ηη derivatives."""
        xi, eta = np.broadcast_arrays(np.asarray(xi, float), np.asarray(eta, float))
        x = self.width * xi + self.shift
        dh, d2h = self.profile(x, 1) * self.width, self.profile(x, 2) * self.width**2
        out = np.zeros(xi.shape + (2, 3))  # X = W ξ is affine
        if self.contact_at_top:
            out[..., 1, 0], out[..., 1, 1] = d2h * eta, dh
        else:
            out[..., 1, 0], out[..., 1, 1] = d2h * (1 - eta), -dh
        return out

    def surface(self, xi, nu: int = 0):
        """Contact surface point (nu = 0) or its ξ-derivatives, shape (..., 2)."""
        xi = np.asarray(xi, float)
        x = self.width * xi + self.shift
        out = np.zeros(xi.shape + (2,))
        if nu == 0:
            out[..., 0] = x
            out[..., 1] = self.profile(x) + (0.0 if self.contact_at_top else self.offset)
        else:
            out[..., 0] = self.width if nu == 1 else 0.0
            out[..., 1] = self.profile(x, nu) * self.width**nu
        return out


@dataclass
class BodyMesh:
    """Quadrature data of one body for the bulk kernel (arrays ready for numba).

    Control point (i, j) (i along ξ, j along η) has index i + n_xi * j; its dofs are
    2·index (x) and 2·index + 1 (y) within the body.
    """

    map: BodyMap
    bx: Basis1D
    by: Basis1D
    conn: np.ndarray  # (n_el, n_loc) control point indices
    dNdX: np.ndarray  # (n_el, n_q, n_loc, 2)
    N: np.ndarray  # (n_el, n_q, n_loc)
    wdet: np.ndarray  # (n_el, n_q) quadrature weight × det J (µm²)
    Xq: np.ndarray  # (n_el, n_q, 2) reference position of the quadrature points
    #: (n_el, n_q, n_loc, 3) second derivatives ∂²N/∂X², ∂²N/∂X∂Y, ∂²N/∂Y² (only where
    #: asked for: the strain-gradient regularization of theory §10.2)
    d2NdX2: np.ndarray | None = None

    @property
    def n_xi(self) -> int:
        return self.bx.n_functions

    @property
    def n_eta(self) -> int:
        return self.by.n_functions

    @property
    def n_cp(self) -> int:
        return self.n_xi * self.n_eta

    def row(self, j: int) -> np.ndarray:
        """Control point indices of row j (j = -1: last row)."""
        j = j % self.n_eta
        return np.arange(self.n_xi) + self.n_xi * j

    @property
    def surface_row(self) -> np.ndarray:
        return self.row(-1 if self.map.contact_at_top else 0)

    @property
    def far_row(self) -> np.ndarray:
        """The row opposite the contact surface (slave bottom, master top)."""
        return self.row(0 if self.map.contact_at_top else -1)


def build_mesh(bmap: BodyMap, elements: tuple[int, int], degree: int, n_gauss: int,
               hessian: bool = False) -> BodyMesh:
    """Tensor-product B-spline space and Gauss rule on a body (elements = [vertical, horizontal]);
    ``hessian``: also the second derivatives of the basis functions (``d2NdX2``)."""
    ny, nx = elements
    bx = Basis1D(degree, nx, periodic=True)
    by = Basis1D(degree, ny, periodic=False)
    gx, wx, ex = gauss_points(nx, n_gauss)
    gy, wy, ey = gauss_points(ny, n_gauss)
    Nx, ix = bx.eval(gx, 0, ex)
    dNx, _ = bx.eval(gx, 1, ex)
    Ny, iy = by.eval(gy, 0, ey)
    dNy, _ = by.eval(gy, 1, ey)
    d2Nx, d2Ny = bx.eval(gx, 2, ex)[0], by.eval(gy, 2, ey)[0]
    p1 = degree + 1
    nq1 = n_gauss
    # element (a along ξ, b along η) -> quadrature points (qa, qb) tensor products
    n_el = nx * ny
    n_loc = p1 * p1
    n_q = nq1 * nq1
    conn = np.empty((n_el, n_loc), np.int64)
    N = np.empty((n_el, n_q, n_loc))
    dN = np.empty((n_el, n_q, n_loc, 2))
    d2N = np.empty((n_el, n_q, n_loc, 3)) if hessian else None  # ξξ, ξη, ηη
    w = np.empty((n_el, n_q))
    XI = np.empty((n_el, n_q))
    ETA = np.empty((n_el, n_q))
    n_xi = bx.n_functions
    for b in range(ny):
        for a in range(nx):
            el = a + nx * b
            qa = slice(a * nq1, (a + 1) * nq1)
            qb = slice(b * nq1, (b + 1) * nq1)
            ia, ib = ix[a * nq1], iy[b * nq1]
            conn[el] = (ia[None, :] + n_xi * ib[:, None]).ravel()  # loc = la + p1 * lb
            # tensor products: q = qa_idx + nq1 * qb_idx; loc = la + p1 * lb
            Nq = np.einsum("qi,rj->rqji", Nx[qa], Ny[qb]).reshape(n_q, n_loc)
            dxi = np.einsum("qi,rj->rqji", dNx[qa], Ny[qb]).reshape(n_q, n_loc)
            deta = np.einsum("qi,rj->rqji", Nx[qa], dNy[qb]).reshape(n_q, n_loc)
            N[el] = Nq
            dN[el, :, :, 0] = dxi
            dN[el, :, :, 1] = deta
            if hessian:
                for c, (fx, fy) in enumerate(((d2Nx, Ny), (dNx, dNy), (Nx, d2Ny))):
                    d2N[el, :, :, c] = np.einsum("qi,rj->rqji", fx[qa], fy[qb]).reshape(n_q, n_loc)
            w[el] = (wy[qb][:, None] * wx[qa][None, :]).ravel()
            XI[el] = np.tile(gx[qa], nq1)
            ETA[el] = np.repeat(gy[qb], nq1)
    Xq, jac = bmap(XI, ETA)
    det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
    if np.any(det <= 0):
        raise ValueError("body map is not invertible: texture amplitude exceeds the body height")
    jinv = np.linalg.inv(jac)  # d(ξ,η)/dX
    dNdX = np.einsum("eqlk,eqkj->eqlj", dN, jinv)
    d2NdX2 = None
    if hessian:
        # N_,ij = (N_,kl − N_,m X_m,kl) ξ_k,i ξ_l,j with the map's second derivatives X_m,kl
        Xkl = bmap.second_derivatives(XI, ETA)  # (n_el, n_q, 2, 3): m; ξξ, ξη, ηη
        g = d2N - np.einsum("eqlm,eqmc->eqlc", dNdX, Xkl)
        G = np.empty(g.shape[:-1] + (2, 2))
        G[..., 0, 0], G[..., 0, 1], G[..., 1, 0], G[..., 1, 1] = g[..., 0], g[..., 1], g[..., 1], g[..., 2]
        H = np.einsum("eqlkn,eqki,eqnj->eqlij", G, jinv, jinv)
        d2NdX2 = np.stack([H[..., 0, 0], H[..., 0, 1], H[..., 1, 1]], axis=-1)
    return BodyMesh(bmap, bx, by, conn, dNdX, N, w * det, Xq, d2NdX2)

"""Contact of the slave's surface with itself (docs/theory.md §5.10).

A slave much softer than the pressure (G_s 0.5 MPa under p̄ 2 MPa) is flattened, and
the flanks of a steep valley that the master bridges come together and close it from
the bottom up. Without this term they pass through each other. Each slave surface
point q is projected onto the closest point of the *other* parts of the same surface
that face it (eq. 5.9, the closest-point projection of the master's points), and a
penalty ½ ε_N g² acts where its normal gap g is negative:

    Ψ_s = Σ_q w_q ½ ε_N ⟨−g_q⟩²,

w_q the reference arc length of the point. Both flanks carry points, so each side is
held off the other (a two-pass node-to-surface penalty). The term is exactly zero
while no point lies inside the slave, so a run whose surface never folds shut is
unchanged, bit for bit.
"""

from __future__ import annotations

import numpy as np

from .contact import Contact, normal_gap_hessian
from .spline import gauss_points


class SelfContact:
    """Self-contact penalty of the slave's top surface, on the contact dofs of ``contact``."""

    def __init__(self, contact: Contact, n_points: int, eps: float):
        self.contact = contact
        slave = contact.slave
        n_el = slave.bx.n_elements
        self.xi, wq, _ = gauss_points(n_el, n_points)
        dX = slave.map.surface(self.xi, 1)
        self.w = wq * np.hypot(dX[:, 0], dX[:, 1])  # reference arc length (µm)
        self.eps = eps
        #: in periods: surface points nearer than this along the surface are never a pair
        self.min_separation = 0.5 / n_el
        #: µm: the farthest a partner is looked for (two slave elements across)
        self.reach = 2.0 * contact.W / n_el
        self.n_active = 0  # points inside the slave at the last evaluation
        self.deepest = 0.0  # µm, their most negative gap

    def _pairs(self, us):
        """Each point's position, outward normal, basis values and indices, and the ζ of
        the nearest sampled point of the surface that faces it (NaN where none is within
        reach)."""
        c = self.contact
        (a, a1), (Ma, _), ia = c._slave_curve(self.xi, us, upto=1)
        na = np.stack([-a1[:, 1], a1[:, 0]], 1) / np.hypot(a1[:, 0], a1[:, 1])[:, None]
        s, cs, cs1 = c._samples(us)
        ns = np.stack([-cs1[:, 1], cs1[:, 0]], 1) / np.hypot(cs1[:, 0], cs1[:, 1])[:, None]
        zeta = np.full(len(self.xi), np.nan)
        best = np.full(len(self.xi), self.reach**2)
        sep = np.abs((s[None, :] - self.xi[:, None] + 0.5) % 1.0 - 0.5)
        facing = (na @ ns.T < 0.0) & (sep > self.min_separation)
        for k in (-1.0, 0.0, 1.0):  # the periodic images of the samples
            d2 = (cs[None, :, 0] + k * c.W - a[:, None, 0]) ** 2 + (cs[None, :, 1] - a[:, None, 1]) ** 2
            d2 = np.where(facing, d2, np.inf)
            j = np.argmin(d2, axis=1)
            dj = d2[np.arange(len(j)), j]
            take = dj < best
            best[take] = dj[take]
            zeta[take] = s[j[take]] + k
        return a, na, Ma, ia, zeta

    def evaluate(self, u, want_matrix=True):
        """(f, K, energy) of Ψ_s on the contact dofs: f (n_c,), K (n_c, n_c) or None."""
        c = self.contact
        n_c = c.n_c
        _, us = c._surface_dofs(u)
        a, na, Ma, ia, zeta = self._pairs(us)
        q = np.flatnonzero(np.isfinite(zeta))
        f = np.zeros(n_c)
        K = np.zeros((n_c, n_c)) if want_matrix else None
        self.n_active, self.deepest = 0, 0.0
        if q.size == 0:
            return f, K, 0.0
        z = zeta[q]
        bad = c._newton_normal(a[q], us, z, 1e-13, 50)
        (cb, c1, c2), (M, M1, _), ib = c._slave_curve(z, us, upto=2)
        l2 = c1[:, 0] ** 2 + c1[:, 1] ** 2
        ell = np.sqrt(l2)
        nx, ny = -c1[:, 1] / ell, c1[:, 0] / ell
        rx, ry = a[q, 0] - cb[:, 0], a[q, 1] - cb[:, 1]
        g = nx * rx + ny * ry
        kc = nx * c2[:, 0] + ny * c2[:, 1]
        D = l2 - g * kc
        sep = np.abs((z - self.xi[q] + 0.5) % 1.0 - 0.5)
        keep = (~bad & (g < 0) & (D > 0) & (sep > 0.5 * self.min_separation)
                & (na[q, 0] * nx + na[q, 1] * ny < 0) & (np.hypot(rx, ry) < self.reach))
        if not keep.any():
            return f, K, 0.0
        self.n_active, self.deepest = int(keep.sum()), float(g[keep].min())
        q, g, D, kc, l2 = q[keep], g[keep], D[keep], kc[keep], l2[keep]
        nx, ny, rx, ry = nx[keep], ny[keep], rx[keep], ry[keep]
        c1, c2, M, M1, ib = c1[keep], c2[keep], M[keep], M1[keep], ib[keep]
        Ma, ia = Ma[q], ia[q]  # the points' own basis
        ps1 = c.ps1
        nq, L = len(q), 4 * ps1
        # local dofs: the point's slave basis (x, y)..., then its partner's
        ldof = np.empty((nq, L), np.int64)
        ldof[:, 0 : 2 * ps1 : 2] = 2 * c.n_ms + 2 * ia
        ldof[:, 1 : 2 * ps1 : 2] = 2 * c.n_ms + 2 * ia + 1
        ldof[:, 2 * ps1 :: 2] = 2 * c.n_ms + 2 * ib
        ldof[:, 2 * ps1 + 1 :: 2] = 2 * c.n_ms + 2 * ib + 1
        zero = np.zeros((nq, L))
        drx, dry, dc1x, dc1y = zero.copy(), zero.copy(), zero.copy(), zero.copy()
        drx[:, 0 : 2 * ps1 : 2], drx[:, 2 * ps1 :: 2] = Ma, -M  # ∇(a_x − c_x) at fixed ζ
        dry[:, 1 : 2 * ps1 : 2], dry[:, 2 * ps1 + 1 :: 2] = Ma, -M
        dc1x[:, 2 * ps1 :: 2] = M1  # ∇c'_x at fixed ζ
        dc1y[:, 2 * ps1 + 1 :: 2] = M1
        dg = nx[:, None] * drx + ny[:, None] * dry  # eq. 5.9b
        ew = self.eps * self.w[q]
        energy = 0.5 * float(np.sum(ew * g * g))
        np.add.at(f, ldof, (ew * g)[:, None] * dg)
        if want_matrix:
            Z = (c1[:, 0, None] * drx + c1[:, 1, None] * dry + rx[:, None] * dc1x + ry[:, None] * dc1y) / D[:, None]
            e = nx[:, None] * dc1x + ny[:, None] * dc1y
            H_g = normal_gap_hessian(Z[:, :, None] * Z[:, None, :], Z, e, D, kc, g, 1.0 / l2[:, None, None])
            Kq = ew[:, None, None] * (dg[:, :, None] * dg[:, None, :] + g[:, None, None] * H_g)
            idx = (ldof[:, :, None] * n_c + ldof[:, None, :]).ravel()
            K += np.bincount(idx, weights=Kq.ravel(), minlength=n_c * n_c).reshape(n_c, n_c)
        return f, K, energy

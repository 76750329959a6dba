"""The outlines of soft particles, followed through the master's field (theory §10.4).

A particle is a phase at the master's quadrature points (theory §10), so its boundary is
no surface of the mesh. Its outline can still be followed: the points X_k of its
reference circle, k = 0 … N−1 at angles θ_k = 2πk/N, lie at parameters (ξ_k, η_k) of the
master's map (which is affine in η for fixed X, so the inverse is closed-form), and move
with the master's B-spline field, x_k = X_k + u(ξ_k, η_k). Two figures tell how far a
near-void's cavity has closed: the area the deformed outline encloses against the
reference polygon's (the shoelace formula; a homogeneous deformation F scales it by det F
exactly, as the B-splines reproduce linear fields), and the closest approach of two of
its points at least a quarter turn apart (a distance of at least r√2 in the reference
circle), where the walls would touch. Without the option of :class:`CavityContact`
(theory §10.6) the model has no contact between those walls; the failure message
reports both, so a collapse is seen for what it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

#: points on each outline
N_POINTS = 256


def _separation(n_points: int) -> np.ndarray:
    """(N, N): how many points apart two of an outline's N points are, around the circle."""
    k = np.arange(n_points)
    return np.abs((k[:, None] - k[None, :] + n_points // 2) % n_points - n_points // 2)


@dataclass(frozen=True)
class Outline:
    """How far one particle's outline has closed in a state."""

    index: int  # the particle, in the config's order
    area_ratio: float  # area enclosed by the deformed outline / by the reference one
    gap: float  # µm, closest approach of two outline points a quarter turn or more apart
    where: tuple[float, float]  # reference position (µm) of one of those two points
    diameter: float  # µm, 2r

    def describe(self) -> str:
        return (f"the outline of particle {self.index} encloses {self.area_ratio:.3g} of its area, and two "
                f"of its points a quarter turn apart are {self.gap:.3g} µm apart (its diameter: "
                f"{self.diameter:.3g} µm) near ({self.where[0]:.3g}, {self.where[1]:.3g}) µm")


class Outlines:
    """The outlines of the particles ``indices`` among ``circles`` (phase.Circle) on the
    master's ``mesh`` (geometry.BodyMesh)."""

    def __init__(self, circles, mesh, indices, n_points: int = N_POINTS):
        bmap, bx, by = mesh.map, mesh.bx, mesh.by
        W = bmap.width
        theta = 2 * np.pi * np.arange(n_points) / n_points
        self.W = W
        self.indices = list(indices)
        self.X, self.cp, self.w, self.r = [], [], [], []
        for i in self.indices:
            c = circles[i]
            X = np.stack([c.x + c.r * np.cos(theta), c.y + c.r * np.sin(theta)], axis=1)  # unwrapped
            xi = ((X[:, 0] - bmap.shift) / W) % 1.0
            x = W * xi + bmap.shift
            h = bmap.profile(x)
            # Y = c + h(X)(1 − η) + H η, affine in η for fixed X
            # (the config keeps a particle inside the master; a diagnostic never stops a run)
            eta = (X[:, 1] - bmap.offset - h) / (bmap.height - h)
            nx, ix = bx.eval(xi)
            ny, iy = by.eval(np.clip(eta, 0.0, 1.0))
            self.X.append(X)
            self.cp.append((ix[:, None, :] + bx.n_functions * iy[:, :, None]).reshape(n_points, -1))
            self.w.append((nx[:, None, :] * ny[:, :, None]).reshape(n_points, -1))
            self.r.append(c.r)
        # pairs a quarter turn or more apart
        self._far = _separation(n_points) >= n_points // 4

    def points(self, j: int, u_cp: np.ndarray) -> np.ndarray:
        """Deformed points (N, 2) of outline ``j`` for control-point displacements ``u_cp``
        (n_cp, 2) of the master."""
        return self.X[j] + np.einsum("ka,kac->kc", self.w[j], u_cp[self.cp[j]])

    def state(self, u_cp: np.ndarray) -> list[Outline]:
        """Each outline's :class:`Outline` for control-point displacements ``u_cp``."""
        out = []
        for j, i in enumerate(self.indices):
            x = self.points(j, u_cp)
            X = self.X[j]
            area = 0.5 * np.sum(x[:, 0] * np.roll(x[:, 1], -1) - np.roll(x[:, 0], -1) * x[:, 1])
            ref = 0.5 * np.sum(X[:, 0] * np.roll(X[:, 1], -1) - np.roll(X[:, 0], -1) * X[:, 1])
            d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
            d = np.where(self._far, d, np.inf)
            k = int(np.argmin(d) // d.shape[1])
            out.append(Outline(i, float(area / ref), float(d.min()), (float(X[k, 0] % self.W), float(X[k, 1])),
                               2 * self.r[j]))
        return out


def most_closed(outlines) -> Outline | None:
    """Of the outlines ``outlines`` (:meth:`Outlines.state`), the one whose walls have come
    closest; None without soft particles."""
    return min(outlines, key=lambda o: o.gap) if outlines else None


def closed_cavity(outlines, h_min: float) -> Outline | None:
    """Of the outlines ``outlines`` (:meth:`Outlines.state`), the one whose walls have come
    closest, if they are closer than ``h_min`` (µm, the master's smallest element), else
    None. Such a cavity has as good as closed: the mesh no longer resolves what lies
    between its walls, and without :class:`CavityContact` nothing keeps them apart, so
    where the cavity folds is left to the path, and the signal with it
    (docs/verification.md §5b: one such cell, without the step error bound, gave P2P
    0.097 and 0.121 at two fallback densities)."""
    o = most_closed(outlines)
    return o if o is not None and o.gap < h_min else None


def closed_cavity_warning(outlines, h_min: float, contact: float = 0.0) -> str | None:
    """What a user is told of a :func:`closed_cavity` at the end of a run, or None;
    ``contact`` is the clearance δ (µm) of the cavity contact (theory §10.6), 0 without it."""
    o = closed_cavity(outlines, h_min)
    if o is None:
        return None
    if contact > 0:
        return (f"the cavity of particle {o.index} has closed: its outline encloses {o.area_ratio:.3g} of its "
                f"area, and its walls are {o.gap:.3g} µm apart near ({o.where[0]:.3g}, {o.where[1]:.3g}) µm, "
                f"less than the master's smallest element ({h_min:.3g} µm). The cavity contact "
                f"(solver.cavity_contact, theory §10.6) holds them about {contact:.3g} µm apart and lets them "
                f"slide on each other without friction")
    return (f"the cavity of particle {o.index} has as good as closed: its outline encloses {o.area_ratio:.3g} "
            f"of its area, and its walls are {o.gap:.3g} µm apart near ({o.where[0]:.3g}, {o.where[1]:.3g}) µm, "
            f"less than the master's smallest element ({h_min:.3g} µm). The model has no contact between "
            f"those walls, so where the cavity folds, and with it the signal, may depend on the path (one "
            f"such cell gave P2P 0.097 and 0.121 at two fallback densities, and its cavity folded through "
            f"itself with the dynamic steps resolved, docs/verification.md §5b). The linear void with a "
            f"volumetric barrier (solver.linear_void = 0.001, solver.cavity_barrier = 30; theory §10.3, §10.5) "
            f"gives the closing cavity a response of its own: on that frictionless cell it kept the walls "
            f"0.86 µm apart and completed three passes, and they also complete the μ 0.5, G_s 0.5 MPa "
            f"counterpart (its cavity closed). "
            f"The cavity contact (solver.cavity_contact = 0.25 with those two, theory §10.6) is the contact "
            f"between the walls itself")


#: points on each outline of the cavity contact (theory §10.6): the reference spacing
#: 2πr/N stays well below the clearance δ, so the walls' point sums are smooth integrals
N_CONTACT_POINTS = 512


class CavityContact:
    """Frictionless contact between the walls of soft particles' cavities (theory §10.6).

    The outline points x_k of :class:`Outlines` (N_CONTACT_POINTS per particle) are
    linear in the master's control-point displacements. Two points k, l of one outline
    that face each other across the cavity (each on the inner side of the other, their
    deformed outward normals opposed, n_k · n_l < 0) and lie at least ``min_turn`` of a
    turn apart on the reference circle form a pair; a pair closer than the clearance δ
    is pushed apart by

        Ψ_c = Σ_pairs ½ ε w φ(n_k · n_l) ⟨δ − |x_k − x_l|⟩²,   w = s² / δ,

    s = 2πr/N the reference spacing, so that Ψ_c is the double integral ½ ∫∫ ε ⟨δ − d⟩²
    ds dt / δ over the two walls, and φ (:func:`_facing_weight`) rises smoothly from 0
    to 1 as the normals turn to face each other. The term is exactly zero while the
    walls stay δ apart, so a cavity that does not close has the same equations.
    """

    def __init__(self, circles, mesh, indices, dof0: int, eps: float, delta: float,
                 n_points: int = N_CONTACT_POINTS, min_turn: float = 1.0 / 32):
        self.outlines = Outlines(circles, mesh, indices, n_points)
        self.eps, self.delta = float(eps), float(delta)
        self.n_points = n_points
        self._apart = np.triu(_separation(n_points) >= max(1, int(round(min_turn * n_points))), 1)  # k < l
        #: the master's control points that some outline point depends on, sorted
        self.cps = np.unique(np.concatenate([cp.ravel() for cp in self.outlines.cp]))
        #: full dofs of those control points: (x, y) of each, in the order of ``cps``
        self.dofs = (dof0 + 2 * self.cps[:, None] + np.arange(2)).ravel()
        self._local = [np.searchsorted(self.cps, cp) for cp in self.outlines.cp]  # (N, n_loc)
        self._s = [2 * np.pi * r / n_points for r in self.outlines.r]
        self._maps = [None] * len(self.outlines.indices)
        self.n_active = 0  # pairs in contact at the last evaluation
        self.closest = np.inf  # µm, their smallest distance

    def pairs(self, j: int, x: np.ndarray):
        """(k, l), k < l, of the candidate pairs of outline ``j`` at deformed points ``x``
        (N, 2): closer than δ, facing each other across the cavity (each on the inner side
        of the other, their normals more than a quarter turn apart)."""
        kl = cKDTree(x).query_pairs(self.delta, output_type="ndarray")
        if kl.size == 0:
            return kl[:, 0], kl[:, 1]
        k, l = kl.min(axis=1), kl.max(axis=1)
        t = np.roll(x, -1, axis=0) - np.roll(x, 1, axis=0)
        n = np.stack([t[:, 1], -t[:, 0]], axis=1)  # outward: the reference circle runs anticlockwise
        r = x[l] - x[k]
        # where a wall creases into the cavity, the points either side of the crease
        # face each other through the matrix, which the bulk keeps apart
        keep = (self._apart[k, l] & (np.sum(n[k] * n[l], axis=1) < 0.0)
                & (np.sum(r * n[k], axis=1) < 0.0) & (np.sum(r * n[l], axis=1) > 0.0))
        order = np.lexsort((l[keep], k[keep]))
        return k[keep][order], l[keep][order]

    def evaluate(self, u_cp: np.ndarray, want_matrix: bool = True):
        """(f, K, energy) of Ψ_c at the master's control-point displacements ``u_cp``
        (n_cp, 2): f (len(dofs),) on :attr:`dofs`, K dense (len(dofs),)² or None.

        A pair's energy ½ ε w φ(c) g² depends on r = x_k − x_l and on the tangents
        a = x_{k+1} − x_{k−1}, b = x_{l+1} − x_{l−1} (through c = â·b̂ = n_k·n_l), all
        linear in the points; the forces and Hessian blocks on the points are mapped to
        the control points by x = X + B u, f = Bᵀ f_x and K = Bᵀ K_x B."""
        n_d = len(self.dofs)
        f = np.zeros(n_d)
        K = np.zeros((n_d, n_d)) if want_matrix else None
        energy, self.n_active, self.closest = 0.0, 0, np.inf
        N = self.n_points
        for j in range(len(self.outlines.indices)):
            x = self.outlines.points(j, u_cp)
            k, l = self.pairs(j, x)
            if k.size == 0:
                continue
            # the six points a pair's energy depends on: k, l, k+1, k−1, l+1, l−1
            pts = np.stack([k, l, (k + 1) % N, (k - 1) % N, (l + 1) % N, (l - 1) % N], axis=1)
            r, a, b = x[k] - x[l], x[pts[:, 2]] - x[pts[:, 3]], x[pts[:, 4]] - x[pts[:, 5]]
            d = np.sqrt(np.sum(r * r, axis=1))
            la, lb = np.sqrt(np.sum(a * a, axis=1)), np.sqrt(np.sum(b * b, axis=1))
            nv, ah, bh = r / d[:, None], a / la[:, None], b / lb[:, None]
            c = np.sum(ah * bh, axis=1)
            phi, dphi, ddphi = _facing_weight(c)
            g = self.delta - d
            ew = self.eps * self._s[j] ** 2 / self.delta
            e_pair = 0.5 * ew * phi * g * g
            if not np.any(e_pair > 0):
                continue
            energy += float(np.sum(e_pair))
            self.n_active += int(np.count_nonzero(phi > 0))
            self.closest = min(self.closest, float(d[phi > 0].min()))
            va, vb = bh - c[:, None] * ah, ah - c[:, None] * bh
            ca, cb = va / la[:, None], vb / lb[:, None]  # ∂c/∂a, ∂c/∂b
            half = 0.5 * ew * g * g
            # gradient in y = (r, a, b)
            gy = np.concatenate([(-ew * phi * g)[:, None] * nv, (half * dphi)[:, None] * ca,
                                 (half * dphi)[:, None] * cb], axis=1)  # (P, 6)
            gz = gy @ _PAIR_MAP  # (P, 12)
            zi = (2 * pts[:, :, None] + np.arange(2)).reshape(len(k), 12)  # rows of f_x
            fx = np.bincount(zi.ravel(), weights=gz.ravel(), minlength=2 * N)
            B = self._map(j)
            f += B.T @ fx
            if want_matrix:
                I2 = np.eye(2)
                nn = _outer(nv, nv)
                Hrr = (ew * phi)[:, None, None] * (nn - (g / d)[:, None, None] * (I2 - nn))
                Hra = (-ew * dphi * g)[:, None, None] * _outer(nv, ca)
                Hrb = (-ew * dphi * g)[:, None, None] * _outer(nv, cb)
                caa = -(_outer(ah, va) + _outer(va, ah)
                        + c[:, None, None] * (I2 - _outer(ah, ah))) / (la * la)[:, None, None]
                cbb = -(_outer(bh, vb) + _outer(vb, bh)
                        + c[:, None, None] * (I2 - _outer(bh, bh))) / (lb * lb)[:, None, None]
                cab = ((I2 - _outer(bh, bh)) - _outer(ah, vb)) / (la * lb)[:, None, None]
                Haa = half[:, None, None] * (ddphi[:, None, None] * _outer(ca, ca)
                                              + dphi[:, None, None] * caa)
                Hbb = half[:, None, None] * (ddphi[:, None, None] * _outer(cb, cb)
                                              + dphi[:, None, None] * cbb)
                Hab = half[:, None, None] * (ddphi[:, None, None] * _outer(ca, cb)
                                              + dphi[:, None, None] * cab)
                Hy = np.zeros((len(k), 6, 6))
                Hy[:, 0:2, 0:2], Hy[:, 2:4, 2:4], Hy[:, 4:6, 4:6] = Hrr, Haa, Hbb
                Hy[:, 0:2, 2:4], Hy[:, 0:2, 4:6], Hy[:, 2:4, 4:6] = Hra, Hrb, Hab
                Hy[:, 2:4, 0:2], Hy[:, 4:6, 0:2], Hy[:, 4:6, 2:4] = (Hra.transpose(0, 2, 1), Hrb.transpose(0, 2, 1),
                                                                     Hab.transpose(0, 2, 1))
                Hz = np.einsum("ya,pyb,bz->paz", _PAIR_MAP, Hy, _PAIR_MAP)  # (P, 12, 12)
                rows = np.broadcast_to(zi[:, :, None], Hz.shape).ravel()
                cols = np.broadcast_to(zi[:, None, :], Hz.shape).ravel()
                Kx = sp.csr_matrix((Hz.ravel(), (rows, cols)), shape=(2 * N, 2 * N))
                K += (B.T @ Kx @ B).toarray()
        return f, K, energy

    def _map(self, j: int):
        """The sparse map B (2N, len(dofs)) of outline ``j``: x − X = B u on :attr:`dofs`."""
        if self._maps[j] is None:
            N, W, loc = self.n_points, self.outlines.w[j], self._local[j]
            n_loc = W.shape[1]
            rows = (2 * np.arange(N)[:, None, None] + np.arange(2)[None, None, :]).repeat(n_loc, 1)
            cols = 2 * loc[:, :, None] + np.arange(2)[None, None, :]
            vals = np.broadcast_to(W[:, :, None], rows.shape)
            self._maps[j] = sp.csr_matrix((vals.ravel(), (rows.ravel(), cols.ravel())),
                                          shape=(2 * N, len(self.dofs)))
        return self._maps[j]


#: y = (r, a, b) of a pair from its six points' coordinates z (x_k, x_l, x_k+1, x_k−1,
#: x_l+1, x_l−1): r = x_k − x_l, a = x_k+1 − x_k−1, b = x_l+1 − x_l−1
_PAIR_MAP = np.kron(np.array([[1.0, -1, 0, 0, 0, 0], [0, 0, 1, -1, 0, 0], [0, 0, 0, 0, 1, -1]]), np.eye(2))


def _outer(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P, 2, 2): the outer products of rows of ``a`` and ``b``."""
    return a[:, :, None] * b[:, None, :]


#: c below which a pair counts in full: normals more than 120° apart
FULL_FACING = -0.5


def _facing_weight(c: np.ndarray):
    """(φ, φ', φ'') of the pairs' weight in c = n_k · n_l: 1 for c ≤ FULL_FACING, 0 for
    c ≥ 0, a C¹ smoothstep between, so that a pair enters as its normals turn to face."""
    t = np.clip(c / FULL_FACING, 0.0, 1.0)
    inside = (t > 0) & (t < 1)
    dt = np.where(inside, 1.0 / FULL_FACING, 0.0)
    return t * t * (3 - 2 * t), 6 * t * (1 - t) * dt, 6 * (1 - 2 * t) * dt * dt

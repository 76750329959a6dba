"""Mortar-type augmented Lagrangian frictional contact (docs/theory.md §5).

Integration side: the master's contact surface (finely meshed, soft); each master
quadrature point is projected *vertically* onto the smooth deformed slave surface
(unique while the slave surface stays a graph; over a fold, the topmost root). The constraint function is the
vertical gap g = a_y − c_y(ζ) whose gradient is normal to the slave surface, so the
multiplier force is normal (theory eq. 5.2). Constraints are mortar-weighted per
master surface control point A (theory eq. 5.3):

    g_A = (1/m_A) ∫ N_A g dΓ₀,   s_A = (1/m_A) ∫ N_A (ζ − ζ_n) dΓ₀,   m_A = ∫ N_A dΓ₀

and enforced by the augmented Lagrangian (Uzawa) method:

    λ_A = ⟨λ̄_A − ε_N g_A⟩₊,
    t_A = t̄_A + ε_T s_A (stick)  or  μ λ_A κ_A sign(·) (slip),  κ_A = (1/m_A)∫N_A |c'|²/c'_x

(κ converts the vertical-gap multiplier and the ζ-slip conjugate into physical
normal pressure and shear, so that |t| ≤ μ p holds in physical tractions, eq. 5.5).
The slave surface is periodic: ζ is unwrapped, so a master point carries its number
of passed periods with it (large sliding over the slave's periodic images).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import BodyMesh
from .spline import gauss_points


def friction_law(t_tr, limit, active, delta=0.0):
    """Coulomb's law on the trial tractions, with the stick–slip corner rounded over
    |t_tr| ∈ [(1 − δ), (1 + δ)] · limit (theory eq. 5.5b).

    Returns (t, stick, ∂t/∂t_tr, ∂t/∂limit). With y = |t_tr|/limit, t = limit · sign(t_tr) · H(y),
    H(y) = y (stick, y ≤ 1 − δ), 1 (slip, y ≥ 1 + δ), and y − (y − 1 + δ)²/(4δ) between:
    C¹, so Newton does not cycle between a node's stick and slip states. δ = 0 is the
    exact law. Outside the rounded band the values are those of the exact law, bit for bit.
    """
    ok = active & (limit > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.where(ok, np.abs(t_tr) / np.where(ok, limit, 1.0), 0.0)
    sgn = np.sign(t_tr)
    stick = active & (np.abs(t_tr) <= limit) if delta == 0 else ok & (y <= 1.0 - delta)
    slip = ok & ~stick & (y >= 1.0 + delta)
    t = np.where(stick, t_tr, np.where(slip, limit * sgn, 0.0))
    d_tr = stick.astype(float)
    d_lim = np.where(slip, sgn, 0.0)
    if delta > 0:
        band = ok & ~stick & ~slip
        if band.any():
            z = y[band] - (1.0 - delta)
            H, dH = y[band] - z * z / (4.0 * delta), 1.0 - z / (2.0 * delta)
            t[band] = limit[band] * sgn[band] * H
            d_tr[band] = dH
            d_lim[band] = sgn[band] * (H - y[band] * dH)
    return t, stick, d_tr, d_lim


def normal_gap_hessian(ZZ, Z, e, D, kc, g, il2):
    """H_g = ∇²g of the normal gap per point, theory eq. 5.9c: (n, L, L) from Z = ∇ζ and
    e = ν·∇c' (n, L), ZZ = Z⊗Z, D, κ_c = ν·c'', g and 1/|c'|² (as (n, 1, 1))."""
    return il2 * (-(D * kc)[:, None, None] * ZZ - D[:, None, None] * (Z[:, :, None] * e[:, None, :]
                  + e[:, :, None] * Z[:, None, :]) + g[:, None, None] * e[:, :, None] * e[:, None, :])


@dataclass
class ContactState:
    """Per-node multipliers and per-point history; all arrays owned by the solver."""

    lam_bar: np.ndarray  # (n_A,) normal multiplier estimates (MPa)
    t_bar: np.ndarray  # (n_A,) tangential multiplier estimates (MPa·µm)
    zeta_n: np.ndarray  # (n_q,) slave coordinate of each master point, last converged step
    zeta: np.ndarray  # (n_q,) current slave coordinate (warm start of the projection)
    #: (n_A,) per-node factor of ε_N, from the last converged step (theory eq. 5.4b);
    #: None: 1 everywhere
    eps_scale: np.ndarray | None = None
    #: (active, stick, sign) held fixed while Newton would otherwise cycle between
    #: contact states (theory §7.2); None: states follow from the trial values
    frozen: tuple | None = None

    def copy(self) -> ContactState:
        scale = None if self.eps_scale is None else self.eps_scale.copy()
        return ContactState(*(a.copy() for a in (self.lam_bar, self.t_bar, self.zeta_n, self.zeta)), scale)


@dataclass
class ContactEval:
    """Output of :meth:`Contact.evaluate` in the contact dof space (n_c dofs)."""

    f: np.ndarray  # (n_c,) contact forces
    K: np.ndarray | None  # (n_c, n_c) consistent tangent
    lam: np.ndarray  # (n_A,) normal multipliers
    t: np.ndarray  # (n_A,) tangential multipliers
    g: np.ndarray  # (n_A,) weighted gaps (µm)
    s: np.ndarray  # (n_A,) weighted ζ-slips since the last step
    kappa: np.ndarray  # (n_A,)
    active: np.ndarray  # (n_A,) bool
    stick: np.ndarray  # (n_A,) bool
    m: np.ndarray  # (n_A,) mortar weights m_A (µm)
    #: with the matrix: nodal gradients (n_A, n_c) of g_A, s_A, κ_A, of the friction
    #: direction Σ W Y, and ∂t_A/∂u, for the semi-smooth Newton (theory §7.9)
    grads: dict | None = None
    #: (n_q,) the gap at each contact point and its x (µm): the mortar constraints act on
    #: the weighted gaps g_A, these show what happens between them (theory §5.2)
    point_gap: np.ndarray | None = None
    point_x: np.ndarray | None = None
    #: (n_A,) ε_N of each node in this evaluation (MPa/µm), and the mortar average of
    #: cos²θ, θ the slave surface's inclination at the points (theory eq. 5.4b)
    eps: np.ndarray | None = None
    cos2: np.ndarray | None = None
    #: the piercing guard (theory §5.11): points it pushes, and its energy (µJ/m)
    n_guarded: int = 0
    guard_energy: float = 0.0

    @property
    def deepest(self) -> tuple[float, float]:
        """(depth in µm, x in µm) of the contact point deepest in the slave; depth ≤ 0
        where no point is inside, (0, nan) without points."""
        if self.point_gap is None or self.point_gap.size == 0:
            return 0.0, float("nan")
        i = int(np.argmin(self.point_gap))
        return -float(self.point_gap[i]), float(self.point_x[i])

    @property
    def dissipation(self) -> float:
        """Frictional work of the step Σ_A m_A t_A s_A (N/m·µm), theory eq. 5.8."""
        return float(np.sum(self.m * self.t * self.s))

    @property
    def contact_fraction(self) -> float:
        return float(np.sum(self.m * self.active) / np.sum(self.m))


class Contact:
    """Contact between the master's bottom surface and the slave's top surface.

    ``dof0_slave``, ``dof0_master`` are the offsets of each body's dofs in the full
    displacement vector. ``cdofs`` (n_c,) lists the full dofs of the contact space:
    first the master surface (2 per control point), then the slave surface.
    """

    def __init__(self, master: BodyMesh, slave: BodyMesh, dof0_master: int, dof0_slave: int,
                 n_points: int, mu: float, eps_n: float, eps_t: float, smoothing: float = 0.0,
                 penalty_gap: str = "vertical", projection: str = "vertical", guard: float = 0.0,
                 reach: float = 0.0):
        self.master, self.slave = master, slave
        self.mu, self.eps_n, self.eps_t = mu, eps_n, eps_t
        #: "normal": ε_N scaled per node by cos²θ of the last converged step, a uniform
        #: stiffness on the normal gap; "vertical": ε_N on the vertical gap (eq. 5.4b)
        self.penalty_gap = penalty_gap
        #: "vertical": ζ with c_x(ζ) = a_x and the vertical gap (theory §5.1–5.2);
        #: "normal": the closest point, (a − c)·c' = 0, and the normal gap (§5.9)
        self.projection = projection
        self.smoothing = smoothing  # δ of friction_law
        self.W = master.map.width
        p = master.bx.degree
        xq, wq, eq = gauss_points(master.bx.n_elements, n_points)
        self.xi = xq
        self.Nm, self.im = master.bx.eval(xq, 0, eq)  # (n_q, p+1)
        self.A0 = master.map.surface(xq)
        dA = master.map.surface(xq, 1)
        self.w = wq * np.hypot(dA[:, 0], dA[:, 1])  # reference arc length weights (µm)
        self.n_A = master.bx.n_functions
        self.m = np.zeros(self.n_A)
        np.add.at(self.m, self.im, self.w[:, None] * self.Nm)
        self.Wq = self.w[:, None] * self.Nm / self.m[self.im]  # W_qA on (q, a)
        ms, ss = master.surface_row, slave.surface_row
        self.n_ms, self.n_ss = len(ms), len(ss)
        cd = np.empty(2 * (self.n_ms + self.n_ss), np.int64)
        cd[0 : 2 * self.n_ms : 2] = dof0_master + 2 * ms
        cd[1 : 2 * self.n_ms : 2] = dof0_master + 2 * ms + 1
        cd[2 * self.n_ms :: 2] = dof0_slave + 2 * ss
        cd[2 * self.n_ms + 1 :: 2] = dof0_slave + 2 * ss + 1
        self.cdofs = cd
        self.n_c = len(cd)
        self.p1 = p + 1
        self.ps1 = slave.bx.degree + 1
        #: µm, the master's smallest reference element size (width or height)
        self.h_min = min(self.W / master.bx.n_elements, master.map.height / master.by.n_elements)
        #: µm, δ of the piercing guard (theory §5.11): a pointwise penalty ½ ε_N ⟨−g − δ⟩²
        #: on contact points deeper than δ in the slave; 0: off. ``guard`` is δ in h_min
        self.guard_depth = guard * self.h_min
        #: µm, g_r of theory §5.12: a point more than g_r above the slave carries a share
        #: ω(g) of its node's pressure and slip, 1 at g_r to 0 at 2 g_r; 0: off.
        #: ``reach`` is g_r in h_min
        self.reach_gap = reach * self.h_min
        #: master points whose closest point jumped between parts of the slave since the
        #: stepper last cleared it (:meth:`_record_jumps`), and how many jumps in all
        self.jumps: dict[int, list] = {}
        self.n_jumps = 0
        #: the points that jumped since the last converged step → their distance from the
        #: new foot at the latest jump (µm); :meth:`take_step_jumps` counts and clears it
        self.step_jumps: dict[int, float] = {}

    # ------------------------------------------------------------------ state
    #: the smallest factor of ε_N (theory eq. 5.4b): a node over a vertical flank keeps
    #: a thousandth of the penalty
    min_eps_scale = 1e-3

    def initial_state(self) -> ContactState:
        z = self.A0[:, 0] / self.W
        st = ContactState(np.zeros(self.n_A), np.zeros(self.n_A), z.copy(), z.copy())
        if self.projection == "normal":  # the closest points of the undeformed surfaces
            self._project_normal(self.A0, np.zeros((self.slave.bx.n_functions, 2)), st.zeta)
            st.zeta_n[:] = st.zeta
        if self.scales_penalty:
            c1 = self.slave.map.surface(z, 1)  # the undeformed slave under each point
            st.eps_scale = self.penalty_scale(self._nodal(c1[:, 0] ** 2 / (c1[:, 0] ** 2 + c1[:, 1] ** 2)))
        return st

    def _nodal(self, v):
        """Σ_q W_qA v_q per node A (np.bincount: much faster than np.add.at)."""
        return np.bincount(self.im.ravel(), weights=(self.Wq * v[:, None]).ravel(), minlength=self.n_A)

    @property
    def scales_penalty(self) -> bool:
        """ε_N is scaled per node (theory eq. 5.4b): the penalty on the normal gap while
        the gap itself is vertical."""
        return self.penalty_gap == "normal" and self.projection == "vertical"

    def penalty_scale(self, cos2) -> np.ndarray:
        """ε_N's per-node factors from the nodal cos²θ (ContactEval.cos2), eq. 5.4b."""
        return np.maximum(cos2, self.min_eps_scale)

    def commit(self, state: ContactState, cos2):
        """A converged step: its slave coordinates become the last step's, and ε_N's
        per-node factor is set from ``cos2`` (ContactEval.cos2) where it is scaled."""
        state.zeta_n[:] = state.zeta
        if self.scales_penalty:
            state.eps_scale = self.penalty_scale(cos2)

    def jumps_that_matter(self, dist, active) -> list[int]:
        """The points of ``dist`` (point → its distance from the slave, µm) that belong
        to a node ``active`` (a boolean per node) and, with a reach (theory eq. 5.12),
        lie within 2 g_r of the slave: the jumps that move the residual."""
        near = 2.0 * self.reach_gap if self.reach_gap > 0 else np.inf
        return [q for q, d in dist.items() if active[self.im[q]].any() and d < near]

    def take_step_jumps(self, active) -> int:
        """How many points that matter (:meth:`jumps_that_matter`, ``active`` the nodes of
        the step's converged state) jumped in the attempts since the last converged step;
        starts the count of the next step."""
        n = len(self.jumps_that_matter(self.step_jumps, active)) if self.step_jumps else 0
        self.step_jumps.clear()
        return n

    # ------------------------------------------------------------ kinematics
    def _surface_dofs(self, u):
        uc = u[self.cdofs]
        um = uc[: 2 * self.n_ms].reshape(-1, 2)
        us = uc[2 * self.n_ms :].reshape(-1, 2)
        return um, us

    def _slave_curve(self, zeta, us, upto=2):
        """c(ζ) and derivatives (list of (n_q, 2)), basis values and indices."""
        k = np.floor(zeta)
        frac = zeta - k
        bx = self.slave.bx
        e = bx.element_of(frac)
        out, basis = [], []
        idx = None
        for nu in range(upto + 1):
            M, idx = bx.eval(frac, nu, e)
            c = self.slave.map.surface(frac, nu) + np.einsum("qb,qbk->qk", M, us[idx])
            if nu == 0:
                c[:, 0] += k * self.W
            out.append(c)
            basis.append(M)
        return out, basis, idx

    #: samples per slave element of the search for folds and topmost roots (theory §5.1)
    fold_samples = 16

    def project(self, u, state: ContactState, tol=1e-13, maxit=50):
        """Vertical projection: ζ with c_x(ζ) = a_x for every master point (in place).

        Where the deformed slave surface folds over (c'_x ≤ 0 somewhere: an overhang),
        c_x(ζ) = a_x has several roots over the fold and every point takes the topmost
        one, the surface seen from above (theory §5.1).
        """
        um, us = self._surface_dofs(u)
        a = self.A0 + np.einsum("qa,qak->qk", self.Nm, um[self.im])
        zeta = state.zeta
        if self.projection == "normal":
            self._project_normal(a, us, zeta, tol, maxit)
            return a, um, us
        grid = self._sampled_curve(us)
        if grid is None:  # a graph: Newton, warm-started
            z = zeta.copy()
            for _ in range(maxit):
                (c, c1), _, _ = self._slave_curve(z, us, upto=1)
                if np.any(c1[:, 0] <= 0):  # a fold between the samples
                    grid = self._sampled_curve(us, force=True)
                    break
                dz = (c[:, 0] - a[:, 0]) / c1[:, 0]
                z -= dz
                if np.max(np.abs(dz)) < tol:
                    zeta[:] = z
                    return a, um, us
            else:
                raise FloatingPointError("vertical projection onto the slave did not converge")
        zeta[:] = self._topmost(a[:, 0], us, grid, tol)
        (c, c1), _, _ = self._slave_curve(zeta, us, upto=1)
        if np.any(c1[:, 0] <= 0):  # only exactly on a fold's edge
            raise FloatingPointError("slave surface folded (c'_x ≤ 0) under a master point")
        return a, um, us

    def _project_normal(self, a, us, zeta, tol=1e-13, maxit=50):
        """Closest points (theory §5.9), in place: ζ with F = (a − c(ζ))·c'(ζ) = 0.

        Newton, ζ ← ζ + F/D with D = |c'|² − (a − c)·c'' (> 0 at a minimum of the
        distance), warm-started from ``zeta``. Far from the slave the closest point is a
        local one that the warm start may keep after another part of the slave has come
        nearer (a point over a valley tracks one flank while it nears the other): a point
        farther from its closest point than from the nearest sampled slave point (16 per
        element) has not found the nearest part of the slave, and restarts from that
        sample, as does a point where Newton meets D ≤ 0 (beyond a centre of curvature)
        or does not converge.
        """
        z_warm = zeta.copy()
        failed = self._newton_normal(a, us, zeta, tol, maxit)
        bad = failed.copy()
        z, cx, cy = self._sampled_curve(us, force=True)
        k = np.floor(a[:, 0] / self.W)
        xr = a[:, 0] - k * self.W
        d2 = (cx[None, :] - xr[:, None]) ** 2 + (cy[None, :] - a[:, 1][:, None]) ** 2
        j = np.argmin(d2, axis=1)
        (ct,), _, _ = self._slave_curve(zeta, us, upto=0)
        dist = np.hypot(*(a - ct).T)
        bad |= dist > np.sqrt(d2[np.arange(len(j)), j]) + 1e-12
        if bad.any():
            zb = k[bad] + z[j[bad]]
            if self._newton_normal(a[bad], us, zb, tol, maxit).any():
                raise FloatingPointError("closest-point projection onto the slave did not converge")
            # where the foot was: the local closest point the warm start kept, or the warm
            # start itself where Newton lost it there
            z_was = np.where(failed[bad], z_warm[bad], zeta[bad])
            self._record_jumps(np.flatnonzero(bad), a[bad], us, z_was, zb)
            zeta[bad] = zb

    def _reach(self, g):
        """(ψ(g), ω(g) = ψ'(g), ω'(g)) per point, theory eq. 5.12: ψ = g up to g_r, then
        g − (g − g_r)²/(2 g_r) up to 2 g_r, and 3 g_r/2 beyond (C¹, ω from 1 to 0)."""
        gr = self.reach_gap
        band = (g > gr) & (g < 2.0 * gr)
        beyond = g >= 2.0 * gr
        e = g - gr
        psi = np.where(band, g - e * e / (2.0 * gr), np.where(beyond, 1.5 * gr, g))
        om = np.where(band, 1.0 - e / gr, np.where(beyond, 0.0, 1.0))
        dom = np.where(band, -1.0 / gr, 0.0)
        return psi, om, dom

    def _record_jumps(self, points, a, us, z_old, z_new):
        """Keep the points whose closest point jumped to another part of the slave (theory
        §5.12) in :attr:`jumps`: point → [count, and at its first jump: the distance
        between the two feet (µm), the x of the new foot (µm) and the point's distance from
        it (µm)]. A jump moves the foot more than half a slave element along the slave
        while the point's distance from its foot changes by less than a tenth of the
        feet's separation: the two parts were nearly as far, and a small motion of the
        point switched between them. A point whose foot moved far because the point did
        (a long step, Newton's warm start lost) is nearer the new foot by about the
        separation, and is not a jump."""
        far = np.abs(z_new - z_old) > 0.5 / self.slave.bx.n_elements
        if not far.any():
            return
        points, a = points[far], a[far]
        (c_old,), _, _ = self._slave_curve(z_old[far], us, upto=0)
        (c_new,), _, _ = self._slave_curve(z_new[far], us, upto=0)
        dx = (c_new[:, 0] - c_old[:, 0] + 0.5 * self.W) % self.W - 0.5 * self.W  # periodic
        apart = np.hypot(dx, c_new[:, 1] - c_old[:, 1])
        dist = np.hypot(*(a - c_new).T)
        was = np.hypot(*(a - c_old).T)
        switch = was - dist < 0.1 * apart
        if not switch.any():
            return
        self.n_jumps += int(switch.sum())
        for q, sep, x, d in zip(points[switch], apart[switch], c_new[switch, 0], dist[switch]):
            # the first jump of a point is the one nearest the converged state it left (later
            # iterates of a failing attempt may have wandered far)
            rec = self.jumps.setdefault(int(q), [0, float(sep), float(x % self.W), float(d)])
            rec[0] += 1
            self.step_jumps[int(q)] = float(d)

    def _newton_normal(self, a, us, zeta, tol, maxit):
        """Newton of :meth:`_project_normal` on all points (in place); True where it failed.

        Each point leaves the iteration once its update is below ``tol`` (or D ≤ 0): the
        warm-started points converge in two or three iterations, and only the few that
        moved far go on (the slave curve is evaluated at those alone)."""
        bad = np.zeros(len(zeta), bool)
        idx = np.arange(len(zeta))  # the points still iterating
        for _ in range(maxit):
            (c, c1, c2), _, _ = self._slave_curve(zeta[idx], us, upto=2)
            r = a[idx] - c
            F = np.sum(r * c1, axis=1)
            D = np.sum(c1 * c1, axis=1) - np.sum(r * c2, axis=1)
            fail = D <= 0
            bad[idx[fail]] = True
            dz = np.where(fail, 0.0, np.clip(F / np.where(fail, 1.0, D), -0.1, 0.1))
            zeta[idx] += dz
            idx = idx[~fail & (np.abs(dz) >= tol)]
            if idx.size == 0:
                return bad
        bad[idx] = True
        return bad

    def _samples(self, us):
        """ζ ∈ [0, 1) at :attr:`fold_samples` per slave element, with c and c' there."""
        n = self.fold_samples * self.slave.bx.n_elements
        s = (np.arange(n) + 0.5) / n
        (c, c1), _, _ = self._slave_curve(s, us, upto=1)
        return s, c, c1

    def _sampled_curve(self, us, force=False):
        """(ζ, c_x, c_y) of the deformed slave sampled over [−1, 2), or None when
        c'_x > 0 at every sample (no fold found) and not ``force``.

        First a bound that needs no sampling: on the uniform periodic basis
        c'_x = W + Σ_b n (u_b − u_{b−1}) B_{b,p−1}(ζ) ≥ W + n min_b (u_b − u_{b−1})
        (the derivative's control values; convex hull), so where that is positive
        there is no fold.
        """
        if not force:
            ux = us[:, 0]
            if self.W + self.slave.bx.n_elements * np.min(ux - np.roll(ux, 1)) > 0:
                return None
        s, c, c1 = self._samples(us)
        if not force and np.all(c1[:, 0] > 0):
            return None
        z = np.concatenate([s - 1.0, s, s + 1.0])
        cx = np.concatenate([c[:, 0] - self.W, c[:, 0], c[:, 0] + self.W])
        cy = np.tile(c[:, 1], 3)
        return z, cx, cy

    def overhangs(self, u) -> list[tuple[float, float]]:
        """The x-ranges (µm, in [0, W) at their start) over which the deformed slave
        surface overhangs (c'_x ≤ 0 at the samples of :meth:`project`): where c_x(ζ) = x
        has several roots."""
        _, us = self._surface_dofs(u)
        _, c, c1 = self._samples(us)
        n = len(c)
        fold = c1[:, 0] <= 0
        if not fold.any():
            return []
        if fold.all():
            return [(0.0, self.W)]
        k = int(np.argmin(fold))  # start the scan on a sample that is no fold
        order = np.roll(np.arange(n), -k)
        cx = c[order, 0] + np.where(order < k, self.W, 0.0)  # unwrapped along the scan
        out, run = [], []
        for i, f in enumerate([*fold[order], False]):  # a last no-fold closes a final run
            if f:
                run.append(i)
            elif run:
                lo, hi = cx[run[-1]], cx[run[0]]  # c_x falls along the run
                out.append((lo % self.W, lo % self.W + (hi - lo)))
                run = []
        return out

    def _topmost(self, x, us, grid, tol):
        """The topmost root ζ of c_x(ζ) = x for every x (µm, unwrapped): bracketed on the
        sampled curve (crossings where c_x increases; the visible side has c'_x > 0),
        the highest bracket picked and bisected to ``tol``."""
        z, cx, cy = grid
        k = np.floor(x / self.W)
        xr = x - k * self.W  # in [0, W): its roots lie in the sampled [−1, 2)
        f = cx[None, :] - xr[:, None]
        up = (f[:, :-1] < 0) & (f[:, 1:] >= 0)
        if not np.all(up.any(axis=1)):
            raise FloatingPointError("vertical projection onto the slave found no root")
        # the height of each bracket's root, interpolated; the highest bracket wins
        t = -f[:, :-1] / np.where(up, f[:, 1:] - f[:, :-1], 1.0)
        h = np.where(up, cy[None, :-1] + t * (cy[None, 1:] - cy[None, :-1]), -np.inf)
        j = np.argmax(h, axis=1)
        lo, hi = z[j].copy(), z[j + 1].copy()
        while np.max(hi - lo) > tol:
            mid = 0.5 * (lo + hi)
            (c,), _, _ = self._slave_curve(mid, us, upto=0)
            below = c[:, 0] < xr
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
        return k + 0.5 * (lo + hi)

    # ------------------------------------------------------------ evaluation
    def evaluate(self, u, state: ContactState, want_matrix=True) -> ContactEval:
        a, _, us = self.project(u, state)
        zeta = state.zeta
        (c, c1, c2), (M, M1, _), idx = self._slave_curve(zeta, us, upto=2)
        nq, p1, ps1 = len(zeta), self.p1, self.ps1
        L = 2 * (p1 + ps1)
        # local dof layout: [master a (x,y) ..., slave b (x,y) ...]
        ldof = np.empty((nq, L), np.int64)
        ldof[:, 0 : 2 * p1 : 2] = 2 * self.im
        ldof[:, 1 : 2 * p1 : 2] = 2 * self.im + 1
        ldof[:, 2 * p1 :: 2] = 2 * self.n_ms + 2 * idx
        ldof[:, 2 * p1 + 1 :: 2] = 2 * self.n_ms + 2 * idx + 1

        def vec(master_x=None, master_y=None, slave_x=None, slave_y=None):
            v = np.zeros((nq, L))
            if master_x is not None:
                v[:, 0 : 2 * p1 : 2] = master_x
            if master_y is not None:
                v[:, 1 : 2 * p1 : 2] = master_y
            if slave_x is not None:
                v[:, 2 * p1 :: 2] = slave_x
            if slave_y is not None:
                v[:, 2 * p1 + 1 :: 2] = slave_y
            return v

        dax_m_dcx = vec(master_x=self.Nm, slave_x=-M)  # ∇(a_x − c_x^u)
        day_m_dcy = vec(master_y=self.Nm, slave_y=-M)  # ∇(a_y − c_y^u)
        dc1x = vec(slave_x=M1)  # ∇ c'_x^u
        dc1y = vec(slave_y=M1)  # ∇ c'_y^u
        cx1, cy1 = c1[:, 0], c1[:, 1]
        cx2, cy2 = c2[:, 0], c2[:, 1]
        l2 = cx1**2 + cy1**2
        normal = self.projection == "normal"
        if normal:  # theory §5.9: the closest point and the normal gap
            l = np.sqrt(l2)
            nx, ny = -cy1 / l, cx1 / l  # unit outward normal of the slave
            rx, ry = a[:, 0] - c[:, 0], a[:, 1] - c[:, 1]
            gq = nx * rx + ny * ry
            kc = nx * cx2 + ny * cy2  # ν·c''
            D = l2 - gq * kc
            Z = (cx1[:, None] * dax_m_dcx + cy1[:, None] * day_m_dcy
                 + rx[:, None] * dc1x + ry[:, None] * dc1y) / D[:, None]
            dg = nx[:, None] * dax_m_dcx + ny[:, None] * day_m_dcy
            kq = l
        else:
            fp = cy1 / cx1  # slope of the deformed slave surface
            # eq. 5.6: ζ, g and their first and second derivatives per point
            Z = dax_m_dcx / cx1[:, None]
            gq = a[:, 1] - c[:, 1]
            dg = day_m_dcy - fp[:, None] * dax_m_dcx
            kq = l2 / cx1
        # ∇c' along the point's motion on the slave, and c'·∇c' (= ½ ∇|c'|²)
        Dcx1 = cx2[:, None] * Z + dc1x
        Dcy1 = cy2[:, None] * Z + dc1y
        cDc = cx1[:, None] * Dcx1 + cy1[:, None] * Dcy1
        if normal:  # κ = |c'|
            dk = cDc / l[:, None]
        else:  # κ = |c'|²/c'_x
            dk = 2.0 * cDc / cx1[:, None] - (l2 / cx1**2)[:, None] * Dcx1
        # friction acts along the slave tangent τ = c'/|c'|: its virtual slip (in ζ
        # units) is Y·δu = c'·(δa − δc)/|c'|², equal to δζ on the contact manifold
        # but without a normal component off it (eq. 5.6b)
        Y = (cx1[:, None] * dax_m_dcx + cy1[:, None] * day_m_dcy) / l2[:, None]

        # nodal (mortar) quantities
        Wq, nA = self.Wq, self.n_A
        nodal = self._nodal
        slip = zeta - state.zeta_n
        reach = self._reach(gq) if self.reach_gap > 0.0 else None
        if reach is None:  # every point carries its whole share
            g_eff, s_eff, dg_raw, Y_raw, Z_s = gq, slip, dg, Y, Z
        else:
            # theory §5.12: the point's gap enters as ψ(g), its slip as ω(g)·(ζ − ζ_n) and
            # its friction direction as ω Y, ω = ψ'(g)
            psi, om, dom = reach
            dg_raw, Y_raw = dg, Y
            g_eff, s_eff = psi, om * slip
            Z_s = om[:, None] * Z + (slip * dom)[:, None] * dg
            dg, Y = om[:, None] * dg, om[:, None] * Y
        g_A, s_A, k_A = nodal(g_eff), nodal(s_eff), nodal(kq)

        eps_A = self.eps_n * (1.0 if state.eps_scale is None else state.eps_scale) * np.ones(nA)
        lam_tr = state.lam_bar - eps_A * g_A
        t_tr = state.t_bar + self.eps_t * s_A
        if state.frozen is None:
            active = lam_tr > 0
            lam = np.where(active, lam_tr, 0.0)
            limit = self.mu * lam * k_A
            t, stick, d_tr, d_lim = friction_law(t_tr, limit, active, self.smoothing)
        else:
            active, stick, sgn = state.frozen
            lam = np.where(active, lam_tr, 0.0)
            limit = self.mu * lam * k_A
            slip = active & ~stick
            t = np.where(stick, t_tr, np.where(slip, limit * sgn, 0.0))
            d_tr, d_lim = stick.astype(float), np.where(slip, sgn, 0.0)

        # force: Σ_A m_A (−λ_A ∇g_A + t_A ∇s_A) = Σ_q w_q (−λ(q) ∇g_q + t(q) ∇ζ_q)
        lam_q = np.sum(self.Nm * lam[self.im], axis=1)
        t_q = np.sum(self.Nm * t[self.im], axis=1)
        # theory §5.11: a point deeper than δ is pushed out by its own penalty, a
        # pointwise pressure λ_g = ε_N ⟨−g − δ⟩ next to the mortar's λ(q)
        guarded = np.flatnonzero(gq < -self.guard_depth) if self.guard_depth > 0.0 else np.empty(0, np.int64)
        depth = -gq[guarded] - self.guard_depth
        lam_q[guarded] += self.eps_n * depth
        guard_energy = 0.5 * self.eps_n * float(np.sum(self.w[guarded] * depth * depth))
        f = np.bincount(ldof.ravel(), weights=(self.w[:, None] * (-lam_q[:, None] * dg + t_q[:, None] * Y)).ravel(),
                        minlength=self.n_c)
        K = grads = None
        if want_matrix:
            n_c = self.n_c
            # dense nodal gradients (n_A, n_c)
            gidx = (self.im[:, :, None] * n_c + ldof[:, None, :]).ravel()

            def nodal_grad(dq):
                w = (Wq[:, :, None] * dq[:, None, :]).ravel()
                return np.bincount(gidx, weights=w, minlength=nA * n_c).reshape(nA, n_c)

            Gg, Gs, Gk, GY = nodal_grad(dg), nodal_grad(Z_s), nodal_grad(dk), nodal_grad(Y)
            Glam = -eps_A[:, None] * Gg * active[:, None]
            # ∂t = (∂t/∂t_tr) ε_T ∇s + (∂t/∂limit) μ (κ ∇λ + λ ∇κ)
            Gt = d_tr[:, None] * (self.eps_t * Gs) + d_lim[:, None] * (self.mu * (k_A[:, None] * Glam + lam[:, None] * Gk))
            mcol = self.m[:, None]
            K = -(Gg * mcol).T @ Glam + (GY * mcol).T @ Gt
            # curvature terms Σ_q w_q (−λ(q) ∇²g_q + t(q) ∇²ζ_q), eq. 5.7
            ZZ = Z[:, :, None] * Z[:, None, :]
            il2 = 1.0 / l2[:, None, None]
            if normal:  # theory eq. 5.9c
                e = nx[:, None] * dc1x + ny[:, None] * dc1y
                H_g = normal_gap_hessian(ZZ, Z, e, D, kc, gq, il2)
            else:
                Cp = -fp[:, None] * dc1x + dc1y
                kg = (cy2 * cx1 - cy1 * cx2) / cx1
                H_g = -kg[:, None, None] * ZZ - Z[:, :, None] * Cp[:, None, :] - Cp[:, :, None] * Z[:, None, :]
            # ∇Y (eq. 5.7b)
            cdc = cx1[:, None] * dc1x + cy1[:, None] * dc1y
            H_y = il2 * (dax_m_dcx[:, :, None] * Dcx1[:, None, :] + day_m_dcy[:, :, None] * Dcy1[:, None, :]
                         - cdc[:, :, None] * Z[:, None, :] - 2.0 * Y_raw[:, :, None] * cDc[:, None, :])
            if reach is not None:  # ∇²ψ = ω H_g + ω' ∇g⊗∇g and ∇(ωY) = ω ∇Y + ω' Y⊗∇g
                ddg = dom[:, None, None] * dg_raw[:, None, :]
                H_g = om[:, None, None] * H_g + dg_raw[:, :, None] * ddg
                H_y = om[:, None, None] * H_y + Y_raw[:, :, None] * ddg
            Hq = self.w[:, None, None] * (-lam_q[:, None, None] * H_g + t_q[:, None, None] * H_y)
            if guarded.size:  # the guard's ε_N w ∇g ⊗ ∇g (its λ_g H_g is in Hq)
                dgg = dg_raw[guarded]
                Hq[guarded] += (self.eps_n * self.w[guarded])[:, None, None] * dgg[:, :, None] * dgg[:, None, :]
            hidx = (ldof[:, :, None] * n_c + ldof[:, None, :]).ravel()
            K += np.bincount(hidx, weights=Hq.ravel(), minlength=n_c * n_c).reshape(n_c, n_c)
            grads = {"g": Gg, "s": Gs, "k": Gk, "Y": GY, "t": Gt, "dt_dtr": d_tr, "dt_dlim": d_lim}
        cos2 = np.ones(nA) if normal else nodal(cx1**2 / l2)
        return ContactEval(f, K, lam, t, g_A, s_A, k_A, active, stick, self.m, grads, gq, a[:, 0],
                           eps_A, cos2, guarded.size, guard_energy)

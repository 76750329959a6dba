"""Newton's method, augmented Lagrangian (Uzawa) loop and step control (docs/theory.md §7).

Every load step either converges — inner Newton to ``solver.newton_tol`` and outer
augmentations to ``solver.aug_tol`` — or is cut back; nothing is accepted silently.
A step that cannot be passed even at the minimum step raises :class:`SolverFailure`,
and the caller keeps the history up to the last converged step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .config import base_step
from .linsolve import LinearSolver
from .model import Evaluation, Model
from .spline import periodic_shift


#: det F below which a failure message calls the last converged state near inversion
#: (theory §7.10): 90 % of the volume gone. At the 2 MPa end of SPEC §5's pressures the
#: default cell's matrix reaches 0.47 under the slave's peak (0.365 beside an MR = 8
#: particle); a near-void particle closing goes below it
NEAR_INVERSION = 0.1
#: a converged state whose contact points penetrate the slave deeper than this fraction
#: of the master's smallest element is rejected (theory §7.4): the mortar constraints
#: hold the weighted gaps, and where the master's surface elements are stretched far
#: enough, the slave's peak passes between the points. Measured in valid states: up to
#: 0.300 h (over its whole run) where the homogeneous default cell's surface leaves the
#: slave's flank with a sharp bend; 0.09 h on the default cell with the MR 8 particle
#: just before it was pierced, after which two points were 0.54 µm = 40 h deep
PIERCING = 1.0


class SolverFailure(RuntimeError):
    """A step could not be converged; ``reason`` says why and where."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class _Invalid(Exception):
    """A trial state is not admissible (inverted element, NaN, folded slave)."""


@dataclass
class NewtonOutcome:
    q: np.ndarray
    ev: Evaluation | None
    iterations: int
    residuals: list
    converged: bool
    reason: str = ""
    #: False: converged with held contact states that the free ones do not confirm
    #: (theory §7.2); the augmentations go on from it, and a step that ends on it is
    #: counted (``n_unconfirmed_steps``)
    consistent: bool = True


def _check(ev: Evaluation):
    if ev.jmin <= 0:
        raise _Invalid(f"element inversion (min det F = {ev.jmin:.3g})")
    if not np.all(np.isfinite(ev.R)):
        raise _Invalid("NaN in the residual")


def _pattern_matrix(data, indices, indptr) -> sp.csr_matrix:
    """The square CSR matrix of ``data`` in the model's reduced pattern."""
    n = len(indptr) - 1
    return sp.csr_matrix((data, indices, indptr), shape=(n, n))


@dataclass
class Inertia:
    """Newmark step for the scaled-density regularization (docs/theory.md §7.8).

    With the step's time increment ``dt`` and the last converged (q_n, v_n, a_n),
    the acceleration is a function of the unknown q (eq. 7.6):

        a(q) = (q − q_n − dt v_n) / (β dt²) − (1/(2β) − 1) a_n,

    which adds M a(q) to the residual and M/(β dt²) to the tangent. γ = 0.7,
    β = (γ + ½)²/4 = 0.36: unconditionally stable, with spectral radius
    ρ∞ = (3/2 − γ)/(γ + ½) = 2/3 for ω dt ≫ 1, so the ringing a snap excites dies out
    within a few steps instead of
    polluting the friction signal; motions slow against dt are left nearly undamped
    (damping ratio ≈ (γ − ½) ω dt / 2). A snap that the steps must resolve (ω dt < 1)
    therefore rings; the damping force c M (v − v_ref) of eq. 7.6b, with v_ref the
    velocity of rigid sliding, settles it: M a + c M (v − v_ref) is added to the
    residual and (1 + c γ dt) M/(β dt²) to the tangent, with c capped at 1/dt.
    """

    mass: np.ndarray  # M in the model's reduced CSR pattern (data array)
    indices: np.ndarray
    indptr: np.ndarray
    dt: float  # µs
    q_n: np.ndarray
    v_n: np.ndarray
    a_n: np.ndarray
    gamma: float = 0.7
    #: c (1/µs) and v_ref of the damping force c M (v − v_ref) (eq. 7.6b); 0: undamped
    damping: float = 0.0
    v_ref: np.ndarray | None = None

    @property
    def beta(self) -> float:
        return 0.25 * (self.gamma + 0.5) ** 2

    def accel(self, q):
        b, dt = self.beta, self.dt
        return (q - self.q_n - dt * self.v_n) / (b * dt * dt) - (0.5 / b - 1.0) * self.a_n

    def velocity(self, a):
        return self.v_n + self.dt * ((1.0 - self.gamma) * self.a_n + self.gamma * a)

    def local_error(self, q) -> np.ndarray:
        """Zienkiewicz–Xie estimate of the step's local displacement error (eq. 7.6c),
        (β − 1/6) dt² (a(q) − a_n): the leading term of the error of one step from an
        exact state, (β − 1/6) dt³ da/dt."""
        return (self.beta - 1.0 / 6.0) * self.dt * self.dt * (self.accel(q) - self.a_n)

    def __post_init__(self):
        self._M = _pattern_matrix(self.mass, self.indices, self.indptr)

    @property
    def c(self) -> float:
        """The damping coefficient of this step: ``damping``, capped at 1/dt (eq. 7.6b).

        Only motions the step resolves need it; for ω dt ≫ 1 the scheme's own dissipation
        takes over, and a damping with c dt ≫ 1 would make v alternate from step to step."""
        return min(self.damping, 1.0 / self.dt)

    def add(self, ev, q):
        a = self.accel(q)
        f = a
        c = self.c
        if c > 0:
            f = a + c * (self.velocity(a) - self.v_ref)
        ev.R += self._M @ f
        if ev.K is not None:
            # d a/d q = 1/(β Δt²), d v/d q = γ/(β Δt)
            k = 1.0 + c * self.gamma * self.dt
            ev.K.data += self.mass * (k / (self.beta * self.dt * self.dt))


@dataclass
class Relaxation:
    """Pseudo-time step of a snap relaxation (docs/theory.md §7.11, eq. 7.11a).

    A viscous pull towards the last pseudo-time state q_n with the mass matrix as metric:
    s M (q − q_n) is added to the residual and s M to the tangent. The pull vanishes at
    a rest point of the flow, which is therefore an equilibrium of the quasi-static
    problem itself.
    """

    mass: np.ndarray  # M at unit density, in the model's reduced CSR pattern (data array)
    indices: np.ndarray
    indptr: np.ndarray
    shift: float  # s, MPa/µm² per unit internal density: the inverse pseudo-time step
    q_n: np.ndarray

    def __post_init__(self):
        self._M = _pattern_matrix(self.mass, self.indices, self.indptr)

    def pull(self, q) -> np.ndarray:
        return self.shift * (self._M @ (q - self.q_n))

    def add(self, ev, q):
        ev.R += self.pull(q)
        if ev.K is not None:
            ev.K.data += self.shift * self.mass


@dataclass
class Newton:
    """Newton's method with a backtracking safeguard on a :class:`Model`."""

    model: Model
    tol: float
    max_iter: int
    force_scale: float  # N/m, p̄·W: residuals are measured relative to it
    linear: LinearSolver = field(default_factory=LinearSolver)
    max_backtrack: int = 6
    stall_after: int = 11  # iterations after which a residual above stall_residual gives up (theory §7.8)
    stall_residual: float = 1e-3
    timings: dict = field(default_factory=lambda: {"solve": 0.0})
    inertia: Inertia | None = None  # set by the stepper for a dynamic step
    #: µm, the largest nodal Newton correction (None: unlimited); set per step by the stepper
    max_correction: float | None = None
    #: MPa, Levenberg–Marquardt shift of K per unit relative residual (theory eq. 7.1c);
    #: None: off; set per step by the stepper
    damping: float | None = None

    @property
    def hold_states(self) -> bool:
        """Hold the contact states where Newton cycles (theory §7.2): with the exact law
        only; a rounded stick–slip corner (``solver.slip_smoothing`` > 0) removes the cycling."""
        return self.model.contact.smoothing == 0

    def _eval(self, q, U, p, cs, want_matrix=True):
        try:
            with np.errstate(all="ignore"):
                ev = self.model.evaluate(q, U, p, cs, want_matrix)
        except FloatingPointError as err:  # projection failures
            raise _Invalid(str(err)) from None
        if self.inertia is not None:
            self.inertia.add(ev, q)
        _check(ev)
        return ev

    def _fix(self, ev: Evaluation, v_fixed: bool):
        """Displacement control of V: its row and column become the identity."""
        if not v_fixed:
            return
        k = self.model.v_dof
        ev.R[k] = 0.0
        if ev.K is not None:
            ev.K.data[self.model.v_slots] = 0.0
            ev.K.data[self.model.diag_slots[k]] = 1.0

    def _limit(self, dq):
        """Scale a correction down to :attr:`max_correction` (in place; theory §7.1, eq. 7.1b).

        In full slip the tangent is nearly singular in the mode that moves the master's
        material along its own deformed shape; from the transported predictor the Newton
        correction is then many elements long along it and inverts elements, where
        short steps converge.
        """
        if self.max_correction is None:
            return
        s = float(np.max(np.abs(dq)))
        if s > self.max_correction:
            dq *= self.max_correction / s
            self.timings["n_limited"] = self.timings.get("n_limited", 0) + 1

    def _shifted(self, K, r):
        """K + τ I with τ = damping · r (theory eq. 7.1c), or K itself when off.

        The shift is proportional to the relative residual r, so it vanishes at the
        solution (the fixed point is unchanged and convergence stays superlinear) but
        bounds the update along nearly singular modes far from it.
        """
        if not self.damping:
            return K
        A = K.copy()
        A.data[self.model.diag_slots] += self.damping * r
        return A

    def linear_solve(self, linear, A, b):
        """A solve of ``linear``, timed and counted in :attr:`timings`."""
        t0 = time.perf_counter()
        na, nr = linear.n_analyses, linear.n_reanalysed
        x = linear.solve(A, b)
        t = self.timings
        t["solve"] += time.perf_counter() - t0
        t["n_solves"] = t.get("n_solves", 0) + 1
        t["n_analyses"] = t.get("n_analyses", 0) + linear.n_analyses - na
        t["n_reanalysed"] = t.get("n_reanalysed", 0) + linear.n_reanalysed - nr
        return x

    def _evaluate(self, q, U, p, cs, v_fixed, want_matrix=True):
        """Admissible evaluation with V control applied, and its relative residual."""
        ev = self._eval(q, U, p, cs, want_matrix)
        self._fix(ev, v_fixed)
        return ev, float(np.max(np.abs(ev.R))) / self.force_scale

    def _release(self, q, ev, U, p, cs, v_fixed, res):
        """Check a solution reached with held contact states against the free ones (theory §7.2).

        Held states make Newton converge, but to the solution of *those* states; it is
        the step's solution only if the free states at that point agree, i.e. its
        residual stays below the tolerance once they are released. Returns the free
        evaluation and its relative residual (appended to ``res`` when it is above the
        tolerance, since Newton then goes on from there).
        """
        cs.frozen = None
        ev, r = self._evaluate(q, U, p, cs, v_fixed)
        self.timings["n_released"] = self.timings.get("n_released", 0) + 1
        if r > self.tol:
            self.timings["n_rejected_holds"] = self.timings.get("n_rejected_holds", 0) + 1
            res.append(r)
        return ev, r

    def solve(self, q0, U, p, cs, v_fixed=False) -> NewtonOutcome:
        q = q0.copy()
        zeta0 = cs.zeta.copy()
        try:
            ev, r = self._evaluate(q, U, p, cs, v_fixed)
        except _Invalid as err:
            cs.zeta[:] = zeta0
            return NewtonOutcome(q, None, 0, [], False, f"invalid predictor: {err}")
        res = [r]
        cs.frozen = None
        held = None  # (q, evaluation, zeta) of the last held solution the free states rejected

        def unconfirmed(it, reason):
            """The outcome when Newton goes no further: the last held solution the free
            states rejected, if any (the augmentations go on from it), else a failure."""
            cs.frozen = None
            if held is None:
                return NewtonOutcome(q, ev, it, res, False, reason)
            q_h, ev_h, zeta_h = held
            cs.zeta[:] = zeta_h
            return NewtonOutcome(q_h, ev_h, it, res, True, consistent=False)

        def confirmed():
            """True when no states are held or the free ones confirm the solution;
            otherwise the held solution is kept and Newton goes on with the free states."""
            nonlocal ev, held
            if cs.frozen is None:
                return True
            held_ev, zeta_h = ev, cs.zeta.copy()
            ev, r = self._release(q, ev, U, p, cs, v_fixed, res)
            if r <= self.tol:
                return True
            held = (q.copy(), held_ev, zeta_h)
            return False

        if r <= self.tol:  # the predictor solves the step (no states are held yet)
            return NewtonOutcome(q, ev, 0, res, True)
        for it in range(1, self.max_iter + 1):
            if self.hold_states and cs.frozen is None and len(res) >= 4 and res[-1] > 0.25 * res[-3]:
                # no progress over two iterations: Newton cycles between contact
                # states; hold them fixed so that it converges (theory §7.2)
                c = ev.contact
                cs.frozen = (c.active.copy(), c.stick.copy(), np.sign(c.t))
            dq = -self.linear_solve(self.linear, self._shifted(ev.K, res[-1]), ev.R)
            if not np.all(np.isfinite(dq)):
                return NewtonOutcome(q, ev, it, res, False, "singular tangent (NaN in the Newton update)")
            self._limit(dq)
            alpha, reason = 1.0, ""
            zeta_keep = cs.zeta.copy()
            best = None  # (residual, alpha, evaluation, zeta) of the best admissible trial
            for _ in range(self.max_backtrack):
                try:
                    trial, r = self._evaluate(q + alpha * dq, U, p, cs, v_fixed, want_matrix=alpha == 1.0)
                    if best is None or r < best[0]:
                        best = (r, alpha, trial, cs.zeta.copy())
                    if r < res[-1] or r <= self.tol:  # plain decrease: active-set cycling
                        break
                except _Invalid as err:  # inadmissible state: shorten the step
                    reason = str(err)
                cs.zeta[:] = zeta_keep
                alpha *= 0.5
            if best is None:
                cs.zeta[:] = zeta_keep
                cs.frozen = None
                return NewtonOutcome(q, ev, it, res, False, reason)
            r, alpha, ev, zeta = best
            if ev.K is not None:  # the full step: its tangent is already there
                cs.zeta[:] = zeta
            else:
                cs.zeta[:] = zeta_keep
                ev, r = self._evaluate(q + alpha * dq, U, p, cs, v_fixed)
            q = q + alpha * dq
            res.append(r)
            if res[-1] <= self.tol:
                if confirmed():
                    return NewtonOutcome(q, ev, it, res, True)
            if it >= self.stall_after and res[-1] > self.stall_residual:
                # from a good predictor Newton is quadratic within a few iterations; still
                # far off here means the contact states cycle: a smaller step is cheaper
                cs.frozen = None
                return NewtonOutcome(q, ev, it, res, False,
                                     f"Newton stagnates (active-set cycling): relative residual "
                                     f"{res[-1]:.2e} after {it} iterations")
        return unconfirmed(self.max_iter, f"Newton did not converge in {self.max_iter} iterations "
                                          f"(relative residual {res[-1]:.2e} > {self.tol:.0e})")


@dataclass
class StepOutcome:
    q: np.ndarray
    ev: Evaluation | None
    iterations: int
    converged: bool
    reason: str
    residuals: list
    #: not converged, but every Newton solve was: q is in equilibrium with the last
    #: multipliers, only these did not settle (Uzawa's augmentations stalled)
    in_equilibrium: bool = False


#: augmentations before a stall may be foreseen, and the window its rate is taken over
STALL_AFTER, STALL_WINDOW = 9, 3
#: augmentations of the first Uzawa attempt of a sliding step after one the polish solved,
#: before the polish takes over (theory §7.9)
POLISH_EARLY = 3


def multiplier_changes(contact, lam_bar, t_bar, p_ref: float, W: float):
    """Per node, the change of the normal and of the tangential multiplier over one
    augmentation, relative as eq. 7.2 measures it (by p̄ and by p̄·W): the pair of arrays
    whose largest entry decides whether the augmentations have converged."""
    return np.abs(contact.lam - lam_bar) / p_ref, np.abs(contact.t - t_bar) / (p_ref * W)


def solve_step(newton: Newton, q0, U, p, cs, aug_tol, max_aug, p_ref, v_fixed=False,
               foresee_stall=False) -> StepOutcome:
    """Augmented Lagrangian step: Newton with fixed multipliers, then update them (Uzawa).

    Converged when no multiplier changes by more than ``aug_tol`` (relative to p̄, resp.
    p̄·W for the tangential one) between two augmentations.

    ``foresee_stall``: where a polish would follow a stall (theory §7.9), the loop stops
    as stalled once the rate of the last :data:`STALL_WINDOW` changes, kept up, would
    need more than twice ``max_aug`` augmentations in all to reach ``aug_tol``.
    """
    total, hist, changes = 0, [], []
    q = q0
    W = newton.model.W
    omega, d_prev, slow = 1.0, np.inf, 0
    for k in range(max_aug):
        nr = newton.solve(q, U, p, cs, v_fixed)
        total += nr.iterations
        hist.append(nr.residuals)
        if not nr.converged:
            return StepOutcome(q, nr.ev, total, False, nr.reason, hist)
        q = nr.q
        c = nr.ev.contact
        dl, dt = multiplier_changes(c, cs.lam_bar, cs.t_bar, p_ref, W)
        d = max(np.max(dl), np.max(dt))
        converged = d <= aug_tol
        if converged and not nr.consistent:  # ends on held states (theory §7.2): counted
            newton.timings["n_unconfirmed_steps"] = newton.timings.get("n_unconfirmed_steps", 0) + 1
        if not converged and k + 1 >= 10 and d > 100 * aug_tol:
            return StepOutcome(q, nr.ev, total, False,
                               f"augmentations cycle (multiplier change {d:.2e} after {k + 1})", hist, True)
        if not converged and d > 0.5 * d_prev:
            if d > d_prev or omega == 1.0:
                # the update stalls (a node switching state each augmentation): relax it
                omega, slow = max(0.5 * omega, 1.0 / 16), 0
            else:
                # relaxed and converging, but slowly: the relaxation may be stronger than
                # the stall that called for it, so relax less after two such (theory §7.3)
                slow += 1
                if slow == 2:
                    omega, slow = min(2.0 * omega, 1.0), 0
        else:
            slow = 0
        d_prev = d
        w = 1.0 if converged else omega
        # a solution with held contact states may leave a node marginally outside
        # the admissible set: project back (the next augmentation re-checks it)
        cs.lam_bar[:] = np.maximum(cs.lam_bar + w * (c.lam - cs.lam_bar), 0.0)
        lim = newton.model.contact.mu * cs.lam_bar * c.kappa
        cs.t_bar[:] = np.clip(cs.t_bar + w * (c.t - cs.t_bar), -lim, lim)
        if converged:
            return StepOutcome(q, nr.ev, total, True, "", hist)
        changes.append(d)
        if foresee_stall and k + 1 >= STALL_AFTER:
            rate = (d / changes[-1 - STALL_WINDOW]) ** (1.0 / STALL_WINDOW)
            if rate >= 1.0 or k + 1 + np.log(aug_tol / d) / np.log(rate) > 2 * max_aug:
                return StepOutcome(q, nr.ev, total, False,
                                   f"augmentations stall (multiplier change {d:.2e} after {k + 1}, falling "
                                   f"by {rate:.3g} per augmentation)", hist, True)
    return StepOutcome(q, nr.ev, total, False,
                       f"augmentations did not converge in {max_aug} (multiplier change "
                       f"{d:.2e} > {aug_tol:.0e})", hist, True)


class SemiSmooth:
    """Semi-smooth Newton on the augmented Lagrangian (Alart–Curnier, theory §7.9).

    The nodal multipliers λ_A, t_A are unknowns next to q, with the complementarity
    functions C_N = λ − ⟨λ − ε_N g⟩₊ and C_T = t − proj_{[−μλ̂κ, μλ̂κ]}(t + ε_T s), so one
    Newton loop replaces the Uzawa loop and its many augmentations. The contact force and
    its displacement tangent are those of :meth:`Contact.evaluate` with λ̄ = λ, t̄ = t.
    """

    def __init__(self, newton: Newton):
        self.newton = newton
        self.linear = LinearSolver()
        m = newton.model
        self.n, self.nA = m.n, m.contact.n_A
        ok = m.contact_eq >= 0
        self._ok = ok
        ceq = m.contact_eq[ok]
        # the bordered matrix's pattern is fixed: K's CSR pattern, then the dense borders
        n, nA, n_ok, A = self.n, self.nA, len(ceq), np.arange(self.nA)
        k_rows = np.repeat(np.arange(n), np.diff(m.indptr))
        self._rows = np.concatenate([k_rows, np.tile(ceq, nA), np.tile(ceq, nA), np.repeat(n + A, n_ok),
                                     np.repeat(n + nA + A, n_ok), n + A, n + nA + A, n + nA + A])
        self._cols = np.concatenate([m.indices, np.repeat(n + A, n_ok), np.repeat(n + nA + A, n_ok),
                                     np.tile(ceq, nA), np.tile(ceq, nA), n + A, n + A, n + nA + A])

    def _residual(self, ev, lam, t, p_ref, W):
        c = ev.contact
        CN, CT = lam - c.lam, t - c.t
        nw = self.newton
        r = max(float(np.max(np.abs(ev.R))) / nw.force_scale / nw.tol,
                float(np.max(np.abs(CN), initial=0.0)) / p_ref / self.aug_tol,
                float(np.max(np.abs(CT), initial=0.0)) / (p_ref * W) / self.aug_tol)
        return CN, CT, r

    def _jacobian(self, ev):
        c = ev.contact
        G = c.grads
        mu = self.newton.model.contact.mu
        act = c.active.astype(float)
        stick = G["dt_dtr"]  # ∂t̂/∂t̄: 1 on stick nodes (between 0 and 1 in the rounded band)
        ok, n, nA = self._ok, self.n, self.nA
        dsl = mu * c.kappa * G["dt_dlim"]  # ∂t̂/∂λ̄ (slip nodes and the rounded band)
        m = c.m
        B_lam = (m[:, None] * (-G["g"] * act[:, None] + G["Y"] * dsl[:, None]))[:, ok]  # (nA, n_ok)
        B_t = (m[:, None] * G["Y"] * stick[:, None])[:, ok]
        D_tu = -G["t"][:, ok]
        # constraint rows divided by the penalties (C_N,A/ε_N,A, C_T/ε_T): the same Newton
        # step, but entries of the size of the gap and slip gradients (∂C_N,A/∂u = ε_N,A ∇g_A
        # on active nodes), not 1e4–1e5 times larger
        sn, st = 1.0 / c.eps, 1.0 / self.newton.model.contact.eps_t
        D_lu_scaled = (G["g"] * act[:, None])[:, ok]
        data = [ev.K.data, B_lam.ravel(), B_t.ravel(), D_lu_scaled.ravel(), st * D_tu.ravel(), sn * (1.0 - act),
                -st * dsl, st * (1.0 - stick)]
        N = n + 2 * nA
        J = sp.csr_matrix((np.concatenate(data), (self._rows, self._cols)), shape=(N, N))
        J.sort_indices()
        return J

    def solve(self, q0, U, p, cs, aug_tol, p_ref, v_fixed=False, max_iter=None) -> StepOutcome:
        """Solve the step from ``q0`` in at most ``max_iter`` iterations (None: the
        Newton's ``max_iter``)."""
        nw = self.newton
        max_iter = max_iter or nw.max_iter
        self.aug_tol = aug_tol
        W = nw.model.W
        nA = self.nA
        q = q0.copy()
        cs.frozen = None
        zeta0 = cs.zeta.copy()
        try:
            ev, _ = nw._evaluate(q, U, p, cs, v_fixed)
        except _Invalid as err:
            cs.zeta[:] = zeta0
            return StepOutcome(q, None, 0, False, f"invalid predictor: {err}", [])
        lam, t = cs.lam_bar.copy(), cs.t_bar.copy()
        CN, CT, r = self._residual(ev, lam, t, p_ref, W)
        res = [r]
        for it in range(1, max_iter + 1):
            if r <= 1.0:
                return StepOutcome(q, ev, it - 1, True, "", [res])
            if it >= nw.stall_after and r > nw.stall_residual / nw.tol:
                break
            J = self._jacobian(ev)
            c = nw.model.contact
            dx = -nw.linear_solve(self.linear, J, np.concatenate([ev.R, CN / ev.contact.eps, CT / c.eps_t]))
            if not np.all(np.isfinite(dx)):
                return StepOutcome(q, ev, it, False, "singular tangent (NaN in the Newton update)", [res])
            dq, dl, dt = dx[: self.n], dx[self.n : self.n + nA], dx[self.n + nA :]
            alpha, reason, best = 1.0, "", None
            zeta_keep = cs.zeta.copy()
            for _ in range(nw.max_backtrack):
                cs.lam_bar[:] = lam + alpha * dl
                cs.t_bar[:] = t + alpha * dt
                try:
                    trial, _ = nw._evaluate(q + alpha * dq, U, p, cs, v_fixed, want_matrix=True)
                    tr = self._residual(trial, cs.lam_bar, cs.t_bar, p_ref, W)
                    if best is None or tr[2] < best[0][2]:
                        best = (tr, alpha, trial, cs.zeta.copy())
                    if tr[2] < r:
                        break
                except _Invalid as err:
                    reason = str(err)
                cs.zeta[:] = zeta_keep
                alpha *= 0.5
            if best is None:
                cs.zeta[:] = zeta_keep
                cs.lam_bar[:], cs.t_bar[:] = lam, t
                return StepOutcome(q, ev, it, False, reason, [res])
            (CN, CT, r), alpha, ev, zeta = best
            cs.zeta[:] = zeta
            q = q + alpha * dq
            lam, t = lam + alpha * dl, t + alpha * dt
            cs.lam_bar[:], cs.t_bar[:] = lam, t
            res.append(r)
        if r <= 1.0:
            return StepOutcome(q, ev, len(res) - 1, True, "", [res])
        return StepOutcome(q, ev, len(res) - 1, False,
                           f"semi-smooth Newton did not converge in {len(res) - 1} iterations "
                           f"(scaled residual {r:.2e} > 1)", [res])


#: the most converged steps the slide's step control waits before it doubles the step
MAX_PATIENCE = 16
#: a restart of the slide's step control (a fallback, the guard's last resort, the retry
#: of a stopped run) begins from this many minimum quasi-static steps
RESTART_STEPS = 16
#: ramp steps' time a ramp that fell back on inertia may hold p̄ to settle (Stepper._settle)
SETTLE_STEPS = 8


def step_length(U: float, dU: float, U_end: float, base: float, offset: float,
                min_step: float) -> tuple[float, bool]:
    """Length (µm, > 0) of the next sliding step from ``U`` towards ``U_end``, and whether
    it ends on a grid point: ``dU``, but never past ``U_end`` nor past the next grid point
    U = j·base − ``offset`` (theory §7.4). After a cut-back the steps land on the element
    grid again, where the transported predictor is exact (the offset: the master's knots
    follow its particle, theory §10).

    No step is shorter than ``min_step`` (the current mode's minimum) for want of room, and
    none leaves a sliver shorter than that before the grid point or the end: a grid point
    closer ahead is stepped over, and a step that would stop short of one (or of the end)
    by less goes on to it (which puts a slide that drifted off the grid back on it). The
    slide drifts off the grid points (by 10⁻⁹ base in 1.5 passes of study 8e), and a
    fallback's restart starts steps that are no whole fractions of the base step; study
    8e's MR 10² case stopped 10⁻⁹ base short of a grid point, where the dynamic step
    clipped to that sliver failed in every attempt and its cut-back fell below the minimum
    (docs/verification.md §5b)."""
    to_end = abs(U_end - U)
    sgn = 1.0 if U_end >= U else -1.0
    j = sgn * (U + offset) / base
    to_grid = (np.floor(j + max(1e-9, min_step / base)) + 1.0 - j) * base
    step = min(dU, to_end, to_grid)
    for room in (to_grid, to_end):
        if 0.0 < room - step < min_step:
            step = room
    step = min(step, to_end)
    return step, to_grid - step < 1e-9 * base


@dataclass
class SlideLoop:
    """The step control of :meth:`Stepper.slide`, kept between steps (and in a checkpoint)."""

    base: float  # µm, the base step (theory eq. 7.2b)
    dU: float  # µm, the next step
    streak: int = 0  # converged steps since the last growth of dU
    #: converged steps needed before dU doubles: 2, doubled (up to MAX_PATIENCE) each time
    #: a doubled step fails, halved when one passes (theory §7.4)
    patience: int = 2
    grown: bool = False  # dU was doubled and has not been tried unclipped since
    reset: bool = False  # dU was reset to the base step on the grid and not tried since
    release_at: float | None = None  # U beyond which a fallback returns to quasi-static
    recent: list = field(default_factory=list)  # U of the last converged steps, to detect a crawl
    #: U of the nearest target ahead that a dynamic step failed to reach in every attempt,
    #: until the slide gets there: a step to it again is retried as a probe (theory §7.4)
    wall: float | None = None

    def restart_growth(self):
        """Forget how the step grew and where it failed (a fallback, its release, the
        guard's restart): patience back to 2, no doubling pending, no wall."""
        self.patience, self.grown, self.wall = 2, False, None


class Stepper:
    """Drives a :class:`Model` through approach, pressure ramp and sliding.

    Holds the state (q, contact state, slide U, pressure p) and the per-step history.
    Each phase either completes or raises :class:`SolverFailure`; the history up to
    the last converged step stays in :attr:`history`.
    """

    def __init__(self, model: Model, cfg, on_step=None):
        self.cfg = cfg
        s = cfg.solver
        self.p_bar = cfg.loading.pressure
        self.W = cfg.cell.width
        self.newton = Newton(model, s.newton_tol, s.max_newton, self.p_bar * self.W,
                             timings={"solve": 0.0})
        self.q = np.zeros(model.n)
        self.cs = model.initial_state()
        self.U = 0.0
        self.p = 0.0
        self._prev = None  # (q, load parameter increment) of the previous step
        self._lead: str | None = None  # kind of predictor that solved the last sliding step
        #: contact solver that solved it (contact_solver "auto"); "polished": Uzawa, then the
        #: semi-smooth Newton from where its augmentations stalled
        self._lead_solver = "uzawa"
        self.history: dict[str, list] = {k: [] for k in (
            "time", "t_over_T", "slide", "normal_disp", "fx", "fy", "mfc", "newton_iterations",
            "contact_fraction", "pressure", "dissipation", "regularized", "relaxed", "sliding",
            "penetration", "projection_jumps", "guarded")}
        self.residuals: list = []  # Newton residual histories of the last step
        self.on_step = on_step
        self.direction = cfg.loading.direction
        self.velocity = cfg.loading.velocity
        self.fields: list = []
        # inertia regularization (theory §7.8): off, or on with the scaled density
        self.dynamic = False
        self._mass = None
        self.v = np.zeros(model.n)  # dq/dt, µm/µs
        self.a = np.zeros(model.n)
        self._inertia = None
        #: local error of the last converged dynamic step / the smallest element (eq. 7.6d),
        #: None where it was not estimated (quasi-static, or dynamics.error_tol = 0: off)
        self.time_error: float | None = None
        self._damping = 0.0  # c of eq. 7.6b, 1/µs
        self.fallbacks = 0  # how often the quasi-static ramp or slide fell back to inertia
        self._ssn = None
        self.crawl_steps = 40  # converged steps that must advance at least one base step
        #: the same in dynamic steps, which must resolve a snap: ~100 steps within a tenth
        #: of a base step on the default composite cell (docs/verification.md §6)
        self.crawl_steps_dynamic = 400
        self.stability = None  # stability.Stability of the last converged state, after a sliding failure
        self.compression = None  # model.Compression of the last converged state, after a failure
        self._unit_mass = None  # M at unit density, for snap relaxations (theory §7.11)
        self.relaxations: list[dict] = []  # one record per snap relaxation that passed
        self.loop: SlideLoop | None = None  # step control of the slide (a checkpoint keeps it)
        self.density: float | None = None  # kg/m³ of the inertia regularization, None: off
        #: slide of a relaxation in base steps (None: that of the failed step); a probe knob
        self.relax_jump: float | None = None
        #: U where the piercing guard was switched on as the last resort (theory §5.11),
        #: None where it was not
        self.guard_switched_at: float | None = None

    @property
    def model(self) -> Model:
        return self.newton.model

    @property
    def _h_min(self) -> float:
        """µm, the master's smallest reference element size (width or height)."""
        return self.model.contact.h_min

    def switch_model(self, model: Model):
        """Continue on another discretization of the same cell (e.g. traction top)."""
        u = self.model.expand(self.q, self.U)
        self.q = model.reduce(u)
        model.contact.n_jumps += self.model.contact.n_jumps  # the run's count goes on
        self.newton = Newton(model, self.newton.tol, self.newton.max_iter, self.newton.force_scale,
                             timings=self.newton.timings)
        self._prev = None
        self._lead, self._lead_solver = None, "uzawa"
        self.v, self.a = np.zeros(model.n), np.zeros(model.n)
        self._unit_mass = None
        if self.dynamic:
            self._mass = model.mass_data(self._density)

    def set_dynamic(self, density: float | None):
        """Switch the inertia regularization on (density in kg/m³) or off (None)."""
        from .units import density_to_internal

        self.dynamic = density is not None
        self.density = density
        if self.dynamic:
            self._density = density_to_internal(density)
            self._mass = self.model.mass_data(self._density)
            self._damping = self.damping_coefficient(self._density)

    def damping_coefficient(self, rho: float) -> float:
        """c (1/µs) of eq. 7.6b at the internal density ``rho``: c = 2 ζ ω₀, with
        ω₀ = (π/2) √(G_m/ρ) / H_m the fundamental shear mode of the master layer."""
        cfg = self.cfg
        omega0 = 0.5 * np.pi * np.sqrt(cfg.master.shear_modulus / rho) / cfg.master.height
        return 2.0 * cfg.dynamics.damping * omega0

    def _rigid_velocity(self) -> np.ndarray:
        """dq/dt of the master sliding rigidly at v̄ (the slave at rest): eq. 7.6b's v_ref."""
        m = self.model
        u = np.zeros(m.n_full)
        d0 = m.master.dof0
        u[d0 : d0 + m.master.n_dofs : 2] = self.direction * self.velocity
        return m.reduce(u)

    @property
    def _crawl_window(self) -> int:
        """Converged steps that must advance one base step in the current mode."""
        return self.crawl_steps_dynamic if self.dynamic else self.crawl_steps

    def _contact_solvers(self, sliding: bool) -> tuple[str, ...]:
        """The contact solvers a step tries, in order (theory §7.9). ``"auto"``: Uzawa from
        every predictor, then the semi-smooth Newton from the leading one, in sliding steps;
        the semi-smooth Newton first (from the leading predictor) after it solved the last
        sliding step."""
        cs = self.cfg.solver.contact_solver
        if cs != "auto":
            return (cs,)
        if not sliding:
            return ("uzawa",)
        # the one that solved the last sliding step goes first (like the predictors, §7.6)
        return ("semismooth", "uzawa") if self._lead_solver == "semismooth" else ("uzawa", "semismooth")

    def where(self) -> str:
        return f"U = {self.U:.5g} µm, V = {self.model.normal_disp(self.q):.5g} µm, p = {self.p:.4g} MPa"

    # ------------------------------------------------------------ one step
    def _attempt(self, q_pred, U, p, v_fixed, multipliers=None, contact_solver=None, max_iter=None,
                 foresee_stall=False, max_aug=None):
        """One solve of the step from ``q_pred`` on a copy of the contact state, with
        ``contact_solver`` (None: the first of :meth:`_contact_solvers`); ``max_iter``
        bounds a semi-smooth solve, ``foresee_stall`` (a polish follows a stall) lets
        Uzawa stop as stalled before its last augmentation (:func:`solve_step`), and
        ``max_aug`` replaces ``solver.max_augmentations``. A converged state the slave
        pierces is returned as a failure with that reason (theory §7.4) and counted in
        ``n_pierced``."""
        cs = self.cs.copy()
        if multipliers is not None:  # the predictor brings its own multiplier estimates
            cs.lam_bar[:], cs.t_bar[:] = multipliers
        s = self.cfg.solver
        # each attempt analyses its own first matrix (theory §7.7): the attempt does not
        # depend on what the run solved before, and a resumed run repeats the original
        self.newton.linear.reanalyse()
        if (contact_solver or self._contact_solvers(False)[0]) == "semismooth":
            if self._ssn is None or self._ssn.newton is not self.newton:
                self._ssn = SemiSmooth(self.newton)
            self._ssn.linear.reanalyse()
            out = self._ssn.solve(q_pred, U, p, cs, s.aug_tol, self.p_bar, v_fixed, max_iter=max_iter)
        else:
            out = solve_step(self.newton, q_pred, U, p, cs, s.aug_tol, max_aug or s.max_augmentations, self.p_bar,
                             v_fixed, foresee_stall)
        if out.converged and (pierced := self._pierced(out.ev)):
            t = self.newton.timings
            t["n_pierced"] = t.get("n_pierced", 0) + 1
            out = StepOutcome(out.q, out.ev, out.iterations, False, pierced, out.residuals)
        return out, cs

    def _commit(self, out: StepOutcome, cs, U, p, sliding, relaxed=False):
        ev = out.ev
        self.model.contact.commit(cs, ev.contact.cos2)
        dt = abs(U - self.U) / self.velocity
        if self._inertia is not None:
            self.a = self._inertia.accel(out.q)
            self.v = self._inertia.velocity(self.a)
        elif sliding and dt > 0:  # quasi-static: the path's rate, the state a fallback starts from
            self.v = (out.q - self.q) / dt
            self.a = np.zeros_like(self.a)
        self.cs = cs
        self.q = out.q
        self.U, self.p = U, p
        self.residuals = out.residuals
        h = self.history
        t = abs(U) / self.velocity
        h["time"].append(t)
        h["t_over_T"].append(abs(U) / self.W)
        h["slide"].append(U)
        h["normal_disp"].append(self.model.normal_disp(out.q))
        h["fx"].append(ev.fx)
        h["fy"].append(ev.fy)
        h["mfc"].append(self.direction * ev.fx / ev.fy if ev.fy > 0 else np.nan)
        h["newton_iterations"].append(out.iterations)
        h["contact_fraction"].append(ev.contact.contact_fraction)
        h["penetration"].append(max(0.0, ev.contact.deepest[0]))
        h["pressure"].append(p)
        h["dissipation"].append(ev.contact.dissipation)
        h["sliding"].append(sliding)
        h["regularized"].append(self._inertia is not None)
        h["relaxed"].append(relaxed)
        h["projection_jumps"].append(self.model.contact.take_step_jumps(cs.lam_bar > 0.0))
        h["guarded"].append(self.model.contact.guard_depth > 0.0)
        if self.cfg.solver.store_fields:
            self.fields.append(self.model.expand(out.q, U))
        if self.on_step is not None:
            self.on_step(self)

    def _rigid_shift(self, dU=0.0, dV=0.0):
        """q with the master translated rigidly by (dU, dV) — the sliding predictor."""
        m = self.model
        u = m.expand(self.q, self.U)
        d0 = m.master.dof0
        u[d0 : d0 + m.master.n_dofs : 2] += dU
        u[d0 + 1 : d0 + m.master.n_dofs : 2] += dV
        return m.reduce(u)

    def _transported(self, dU):
        """The sliding predictor of theory §7.6 eq. 7.3: the last state carried along by dU.

        In steady sliding over a fixed slave the deformed master is stationary while its
        material moves through it, u_{U+ΔU}(X) = u_U(X + ΔU e_x) + ΔU e_x, and the contact
        pressure and shear stay where they are in the slave's frame: the master's field
        and its nodal multipliers are shifted by ΔU along ξ, the slave's stay.
        """
        m = self.model
        mm = m.master.mesh
        S = periodic_shift(mm.bx, dU / self.W)
        u = m.expand(self.q, self.U)
        d0, nd = m.master.dof0, m.master.n_dofs
        um = np.einsum("ik,jkc->jic", S, u[d0 : d0 + nd].reshape(mm.n_eta, mm.n_xi, 2))
        um[..., 0] += dU
        u[d0 : d0 + nd] = um.ravel()
        return m.reduce(u), (np.maximum(S @ self.cs.lam_bar, 0.0), S @ self.cs.t_bar)

    def advance(self, U, p, sliding, v_fixed=None, probe=False, dt=None):
        """One step to (U, p); returns the outcome, state committed only on success.

        ``probe``: the step is a trial of a longer step (a doubling, theory §7.4), which
        gets only the leading predictor and contact solver: where that fails the step is
        cut back at the cost of one solve instead of every predictor's. ``dt`` (µs): the
        time of a dynamic step that does not slide (the ramp's inertia fallback, theory
        §7.8); a sliding step's is its slide over v̄."""
        dU, dp = U - self.U, p - self.p
        preds = []  # (kind, q, multipliers); None: the last multipliers
        transported = sliding and dU != 0 and v_fixed is None
        if transported:
            preds.append(("transported", *self._transported(dU)))
        if v_fixed is not None:
            q = self._rigid_shift(dV=v_fixed - self.model.normal_disp(self.q))
            q[self.model.v_dof] = v_fixed
            preds.append(("rigid", q, None))
        else:
            key = dU if sliding else dp
            if self._prev is not None and self._prev[2] == sliding and self._prev[1] != 0:
                preds.append(("extrapolated", self.q + (self.q - self._prev[0]) * (key / self._prev[1]), None))
            preds.append(("last", self.q.copy(), None))  # only the top moves: right while the interface sticks
            if sliding:
                preds.append(("rigid", self._rigid_shift(dU=dU), None))  # right once it slips
        if sliding and self._lead is not None:
            # the kind that solved the last sliding step goes first (theory §7.6): the
            # transported state in slip, the extrapolated one while the interface sticks
            preds.sort(key=lambda pr: pr[0] != self._lead)
        out = None
        self._inertia = None
        if self.dynamic and ((sliding and dU != 0) or dt is not None):
            m = self.model
            # in the ramp the master is at rest but for its settling: v_ref = 0
            v_ref = None if self._damping <= 0 else (self._rigid_velocity() if sliding else np.zeros(m.n))
            self._inertia = Inertia(self._mass, m.indices, m.indptr, abs(dU) / self.velocity if dt is None else dt,
                                    self.q, self.v, self.a, damping=self._damping, v_ref=v_ref)
        self.newton.inertia = self._inertia
        # eq. 7.1b: a quarter element, and never more than half the slide of the step
        lim = min(self.cfg.solver.max_correction * self._h_min, 0.5 * abs(dU))
        # eq. 7.1c: the Levenberg–Marquardt shift in sliding steps, τ = c p̄ r
        c = self.cfg.solver.damping
        self.newton.damping = c * self.p_bar if sliding and c > 0 else None
        polish = None  # (kind, q, multipliers) where Uzawa's augmentations stalled
        try:
            solvers = self._contact_solvers(sliding)
            # a stall is polished where the semi-smooth Newton is one of the step's solvers
            # ("auto", sliding), in a probe too; not in "uzawa", the approach or the ramp
            may_polish = "semismooth" in solvers
            if probe:
                solvers, preds = solvers[:1], preds[:1]
            polish_from = None  # the predictor of the Uzawa attempt that stalled

            def plan():
                """(solver, kind, q, multipliers, budget) of each attempt, in order; read
                lazily, as where Uzawa stalls decides what follows"""
                polished = False
                for solver in solvers:
                    # Uzawa tries every predictor; the semi-smooth Newton, where it is one of
                    # two, only the one that leads (theory §7.9)
                    tries = preds[:1] if solver == "semismooth" and len(solvers) > 1 else preds
                    # the semi-smooth Newton after Uzawa gets a short budget (theory §7.9)
                    alternate = solver == "semismooth" and solvers[0] == "uzawa"
                    budget = self.cfg.solver.alternate_iterations if alternate else None
                    for kind, q_pred, mult in tries:
                        yield solver, kind, q_pred, mult, budget
                        if solver == "uzawa" and polish is not None and not polished:
                            # the first state where Uzawa's augmentations stalled is the best
                            # start there is: the semi-smooth Newton goes on from it at once,
                            # before Uzawa's other predictors (theory §7.9)
                            polished = True
                            yield "semismooth", *polish, self.cfg.solver.alternate_iterations

            for solver, kind, q_pred, mult, budget in plan():
                # the transported predictor is near the solution: its corrections are limited
                self.newton.max_correction = lim if kind == "transported" and lim > 0 else None
                # the first stall is polished: Uzawa need not spend its last augmentations on
                # it, and after a step the polish solved it hands over after a few (§7.9)
                foresee = solver == "uzawa" and may_polish and polish is None
                early = foresee and self._lead_solver == "polished"
                out, cs = self._attempt(q_pred, U, p, v_fixed is not None, mult, solver, budget,
                                        foresee_stall=foresee, max_aug=POLISH_EARLY if early else None)
                if out.converged and (late := self._time_error_exceeded(out)):
                    # every predictor converges to this state: the step is too long
                    return StepOutcome(out.q, out.ev, out.iterations, False, late, out.residuals)
                if out.converged:
                    q_old = self.q
                    self._commit(out, cs, U, p, sliding)
                    self._prev = (q_old, key if v_fixed is None else 0.0, sliding)
                    if sliding and kind == "polished":
                        # solved by Uzawa and the polish: the next step goes the same way,
                        # from the predictor whose augmentations stalled, and polishes early
                        self._lead, self._lead_solver = polish_from, "polished"
                    elif sliding:
                        self._lead, self._lead_solver = kind, solver
                    if solver == "semismooth":
                        t = self.newton.timings
                        t["n_semismooth_steps"] = t.get("n_semismooth_steps", 0) + 1
                    return out
                if solver == "uzawa" and may_polish and polish is None and out.in_equilibrium:
                    # only the multipliers did not settle: that state and its
                    # multipliers are the best start there is
                    polish = ("polished", out.q.copy(), (cs.lam_bar.copy(), cs.t_bar.copy()))
                    polish_from = kind
        finally:
            self.newton.inertia = None
            self.newton.damping = None
            self._inertia = None
        return out

    def _time_error_exceeded(self, out: StepOutcome) -> str:
        """The reason a converged dynamic step is rejected by its local error
        (``dynamics.error_tol``, eq. 7.6d), or "" where it is kept; the relative error is
        kept in ``time_error`` for the step control."""
        tol = self.cfg.dynamics.error_tol
        I = self._inertia
        if I is None or not tol:
            self.time_error = None
            return ""
        # the truncation error of the Newmark acceleration, e/(β dt²), is a force error
        # M e/(β dt²) in the step's equation; the displacement it moves, by the diagonal of
        # the step's tangent K + M/(β dt²): nearly e where inertia dominates the step,
        # far less where the stiffness does (a slide with negligible inertia)
        force = I._M @ I.local_error(out.q) / (I.beta * I.dt * I.dt)
        self.time_error = float(np.max(np.abs(force / out.ev.K.diagonal()))) / self._h_min
        if self.time_error <= tol:
            return ""
        t = self.newton.timings
        L = self.loop
        base = L.base if L is not None else self.base_step(self.cfg.loading.steps_per_pass)
        if 0.5 * I.dt * self.velocity < self.cfg.dynamics.min_step * base:
            # half the step would be below dynamics.min_step: a cut-back could only end the
            # run, so the step is kept (and counted) as the best the minimum step allows
            t["n_time_over_at_min_step"] = t.get("n_time_over_at_min_step", 0) + 1
            return ""
        t["n_time_rejected"] = t.get("n_time_rejected", 0) + 1
        return (f"local error of the dynamic step {self.time_error:.2g} × the smallest element "
                f"> dynamics.error_tol = {tol:g}")

    def _may_grow(self) -> bool:
        """May the step double: not in a dynamic step whose local error, ×8 for a doubled
        step (it is O(dt³)), would exceed ``dynamics.error_tol``."""
        tol = self.cfg.dynamics.error_tol
        return not self.dynamic or not tol or self.time_error is None or 8.0 * self.time_error <= tol

    def relax(self, U, p, max_pseudo: int = 200) -> bool:
        """Pass a snap at the fixed slide ``U`` by pseudo-transient continuation (theory §7.11).

        Each pseudo-time step solves R(q) + s M (q − q_n) = 0 from the last one, q_n,
        and commits its contact history (the slip of the snap happens along this path).
        The shift s starts at the tangent's scale, where Newton cannot fail, and drops by
        a factor f (4 at first) after every pseudo-step that converges; after one that
        does not, the flow goes on at the last level that converged with f square-rooted.
        Once the viscous pull is below 1e-3 of p̄W and smaller than at the pseudo-step
        before, the quasi-static step is tried from there; when it converges it is
        committed as the step at U, flagged ``relaxed``, with the frictional work of the
        pseudo-time path in its dissipation. Returns False, with the state as it was,
        when the relaxation does not reach an equilibrium in ``max_pseudo`` pseudo-steps.
        """
        m = self.model
        if self._unit_mass is None:
            self._unit_mass = m.mass_data(1.0)
        M = self._unit_mass
        q0, cs0 = self.q, self.cs
        dU = U - self.U
        preds = [self._transported(dU), (self._rigid_shift(dU=dU), None), (self.q.copy(), None)]
        try:
            ev = self.newton._eval(self.q, self.U, self.p, self.cs.copy())
        except _Invalid:
            return False
        s0 = float(np.mean(ev.K.data[m.diag_slots]) / np.mean(M[m.diag_slots]))
        s, s_ok, f, q_n = s0, None, 4.0, self.q
        r_pull = np.inf  # relative pull of the last pseudo-step
        t = self.newton.timings
        solves0 = t.get("n_solves", 0)
        rec = {"slide": float(U), "pseudo_steps": 0, "failed_pseudo_steps": 0,
               "friction_dissipation": 0.0, "viscous_dissipation": 0.0}
        done = None
        try:
            for _ in range(max_pseudo):
                flow = Relaxation(M, m.indices, m.indptr, s, q_n)
                self.newton.inertia = flow
                for q_pred, mult in preds:
                    out, cs = self._attempt(q_pred, U, p, False, mult)
                    if out.converged:
                        break
                if not out.converged:
                    rec["failed_pseudo_steps"] += 1
                    if s_ok is not None and s < s_ok:  # go on at the level that converged
                        s, f = s_ok, max(f ** 0.5, 1.05)
                    else:  # even that level fails now: back off upwards
                        s, s_ok, f = 4.0 * s, None, 2.0
                        if s > 1e3 * s0:
                            break
                    continue
                self.model.contact.commit(cs, out.ev.contact.cos2)
                self.cs = cs
                pull = flow.pull(out.q)
                rec["pseudo_steps"] += 1
                rec["friction_dissipation"] += float(out.ev.contact.dissipation)
                rec["viscous_dissipation"] += float(pull @ (out.q - q_n))
                q_n, preds = out.q, [(out.q, None)]
                r_pull, r_prev = float(np.max(np.abs(pull))) / self.newton.force_scale, r_pull
                if r_pull <= 1e-3 and r_pull < r_prev:  # small and settling: try the step itself
                    self.newton.inertia = None
                    out, cs = self._attempt(q_n, U, p, False)
                    if out.converged:
                        done = (out, cs)
                        break
                s_ok = s
                s /= f
                f = min(f * f, 4.0)
        finally:
            self.newton.inertia = None
        rec["solves"] = t.get("n_solves", 0) - solves0
        if done is None:
            self.q, self.cs = q0, cs0
            return False
        out, cs = done
        self._commit(out, cs, U, p, True, relaxed=True)
        self.history["dissipation"][-1] += rec["friction_dissipation"]
        # the path's rate is lost in the snap: the next fallback starts from rigid sliding
        self.v = self._rigid_velocity()
        self.a = np.zeros_like(self.a)
        self._prev, self._lead, self._lead_solver = None, None, "uzawa"
        self.relaxations.append(rec)
        return True

    # ------------------------------------------------------------ phases
    def approach(self):
        """Close the initial single-point contact under displacement control of V."""
        if self.model.v_dof is None:
            raise ValueError("the approach needs the rigid top")
        dv = 2e-3 * self.cfg.master.height
        V = 0.0
        for _ in range(60):
            V -= dv
            out = self.advance(0.0, 0.0, False, v_fixed=V)
            if not out.converged:
                dv *= 0.5
                V = self.model.normal_disp(self.q)
                if dv < 1e-8 * self.cfg.master.height:
                    raise SolverFailure(f"approach failed at {self.where()}: {out.reason}")
                continue
            if self.history["fy"][-1] > 1e-3 * self.p_bar * self.W:
                return
        raise SolverFailure(f"approach did not make contact down to V = {V:.3g} µm")

    def ramp(self, n_steps: int, progress=None):
        """Force-controlled pressure ramp to p̄ (geometric from the approach load).

        ``progress(p, cut)`` is called after every attempt with the pressure reached (MPa)
        and the size of the next increment as a fraction of a ramp step (below 1 while
        the ramp cuts back).

        Where a ramp step fails quasi-statically below the minimum increment and
        ``dynamics.fallback`` is on, the ramp goes on from the last converged state with
        inertia regularization (``dynamics.fallback_density``), each ramp step taking the
        time of one sliding base step, to its end; there the state is let settle at p̄
        until a quasi-static solve holds it, and the slide starts at rest (theory §7.8)."""
        p0 = max(self.history["fy"][-1] / self.W, 1e-6 * self.p_bar)
        self.p = p0
        self._prev = None
        targets = p0 * (self.p_bar / p0) ** (np.arange(1, n_steps + 1) / n_steps) if p0 < self.p_bar \
            else np.full(1, self.p_bar)
        for p in targets:
            self._load_to(self.U, float(p), sliding=False, progress=progress)
        if self.dynamic:
            self._settle(progress)

    def equilibrate(self):
        """Re-solve the current load (after a change of model)."""
        out = self.advance(self.U, self.p, False)
        if not out.converged:
            raise SolverFailure(f"could not equilibrate at {self.where()}: {out.reason}")

    @property
    def _ramp_step_time(self) -> float:
        """µs, the time of one ramp step under inertia: that of one sliding base step."""
        return self.base_step(self.cfg.loading.steps_per_pass) / self.velocity

    def _settle(self, progress=None):
        """After a ramp that fell back on inertia: hold p̄, one ramp step's time at a
        time (up to ``SETTLE_STEPS``), until a quasi-static solve from the state holds
        it; then the bodies are at rest and the inertia is off."""
        for _ in range(SETTLE_STEPS):
            self.set_dynamic(None)
            self._prev = None  # the only predictor at a held load: the state itself
            out = self.advance(self.U, self.p, False)
            if out.converged:
                self.v, self.a = np.zeros_like(self.v), np.zeros_like(self.a)
                return
            self.set_dynamic(self.cfg.dynamics.fallback_density)
            self._load_to(self.U, self.p, sliding=False, progress=progress)
        raise SolverFailure(f"the pressure ramp reached p̄ with inertia regularization, but its state "
                            f"did not settle: after {SETTLE_STEPS} ramp steps' time at {self.where()} "
                            f"a quasi-static solve still fails: {out.reason}{self._compression_clause()}")

    def _load_to(self, U, p, sliding, progress=None):
        """Reach (U, p) from the current state, cutting the increment when a step fails
        (``progress``: as in :meth:`ramp`). Under inertia (the ramp's fallback) each
        increment takes its fraction of a ramp step's time; a quasi-static ramp step cut
        below ``solver.min_step`` falls back on inertia where ``dynamics.fallback`` is on."""
        U0, p0 = self.U, self.p
        frac, dfrac = 0.0, 1.0
        self.model.contact.jumps.clear()
        dyn = self.cfg.dynamics
        min_frac = self.cfg.solver.min_step
        passed = 0  # dynamic steps passed in this ramp step
        while frac < 1.0 - 1e-12:
            dfrac = min(dfrac, 1.0 - frac)
            f = frac + dfrac
            # (a quasi-static increment is the call it always was)
            timed = {"dt": dfrac * self._ramp_step_time} if self.dynamic else {}
            out = self.advance(U0 + f * (U - U0), p0 + f * (p - p0), sliding, **timed)
            if out.converged:
                frac = f
                if self._may_grow():
                    dfrac *= 2.0
                passed += self.dynamic
                if passed > self.crawl_steps_dynamic and frac < 1.0 - 1e-12:
                    raise SolverFailure(f"stalled with inertia regularization in the pressure ramp at "
                                        f"{self.where()}: {self.crawl_steps_dynamic} converged steps did not "
                                        f"pass one ramp step{self._compression_clause()}")
            else:
                dfrac *= 0.5
                if dfrac < (dyn.min_step if self.dynamic else min_frac):
                    if not sliding and dyn.fallback and not self.dynamic:
                        # on with inertia from the last converged state, at rest
                        self.set_dynamic(dyn.fallback_density)
                        self.fallbacks += 1
                        self.v, self.a = np.zeros_like(self.v), np.zeros_like(self.a)
                        dfrac = RESTART_STEPS * min_frac
                        continue
                    how = " with inertia regularization" if self.dynamic else ""
                    raise SolverFailure(f"step cut below the minimum{how} at {self.where()}: {out.reason}"
                                        f"{self._compression_clause()}{self._jump_clause()}")
            if progress is not None:
                progress(self.p, min(dfrac, 1.0))

    def base_step(self, steps_per_pass: int) -> float:
        """µm, the sliding base step (theory §7.4 eq. 7.2b): the longest step not longer than
        W / ``steps_per_pass`` that is a whole number of the master's elements across,
        or a whole fraction of one.

        The master's horizontal knots are uniform, so a slide by whole elements maps its
        mesh onto itself: the transported predictor (eq. 7.3) is then an exact
        relabelling of the last state, with no projection error, and in steady sliding
        of a homogeneous master it solves the next step as it stands.
        """
        return base_step(self.W, self.model.master.mesh.bx.n_elements, steps_per_pass)

    def slide(self, distance: float, steps_per_pass: int, progress=None, loop: SlideLoop | None = None,
              checkpoint=None):
        """Slide the top by ``distance`` (signed) at constant pressure, with step control.

        Where even the minimum step fails quasi-statically, the snap is first relaxed at
        the slide of that step (``dynamics.relax``, theory §7.11). Where that fails too
        and ``dynamics.fallback`` is on, the slide goes on with inertia regularization
        from the last converged state (``dynamics.fallback_density``) for
        ``dynamics.fallback_hold`` passes, then tries quasi-static again (theory §7.8). A
        given ``dynamics.density`` is used throughout.

        ``progress(d)`` is called with the passes ``d`` slid after every converged step,
        and with 0 after a failed one (so that a display of :attr:`loop` stays current
        while the step is cut back).

        The step control lives in :attr:`loop` (a :class:`SlideLoop`), so that a
        checkpoint can hold it and a resumed slide goes on exactly where it stopped
        (``loop``: the restored state; None starts at the base step). ``checkpoint`` is
        called before every step, where state, history and step control agree.
        """
        dyn = self.cfg.dynamics
        base = self.base_step(steps_per_pass)
        if loop is None or loop.base != base:
            loop = SlideLoop(base=base, dU=base, release_at=None if loop is None else loop.release_at,
                             recent=[] if loop is None else loop.recent)
        self.loop = L = loop
        U_end = self.U + distance
        sgn = np.sign(distance)
        min_qs = self.cfg.solver.min_step * base
        min_dyn = dyn.min_step * base  # a snap's dynamic steps resolve its growth time
        grid_offset = self.model.master.mesh.map.shift
        jumps = self.model.contact.jumps
        jumps.clear()
        while sgn * (U_end - self.U) > 1e-12 * self.W:
            if checkpoint is not None:
                checkpoint()
            step, on_grid = step_length(self.U, L.dU, U_end, base, grid_offset,
                                        min_dyn if self.dynamic else min_qs)
            U_prev = self.U
            # a doubled step tried unclipped is a probe (a clipped one is no test of it),
            # and so is the base step tried again on the grid; under inertia a doubling
            # tries every predictor (theory §7.4)
            probe = (L.grown or L.reset) and step >= L.dU * (1 - 1e-9) and not self.dynamic
            target = self.U + sgn * step
            # a dynamic step to a target that failed in every attempt from farther back gets
            # the leading solver from the leading predictor (and the polish where Uzawa
            # stalls) only (theory §7.4)
            retry = self.dynamic and L.wall is not None and abs(target - L.wall) <= 1e-9 * base
            L.reset = False
            out = self.advance(target, self.p, True, probe=probe or retry)
            crawl = False
            if out.converged:
                if L.wall is not None and sgn * (self.U - L.wall) >= -1e-9 * base:
                    L.wall = None
                if progress is not None:
                    progress(abs(self.U - U_prev) / self.W)
                if step >= 0.5 * base:  # a healthy step: the projection jumps so far are passed
                    jumps.clear()
                if L.grown and step >= L.dU * (1 - 1e-9):  # the doubled step passed: grow sooner
                    L.patience, L.grown = max(2, L.patience // 2), False
                if step >= base * (1 - 1e-9):  # back at the base step: the hard stretch is over
                    L.patience = 2
                L.streak += 1
                if L.streak >= L.patience and L.dU < base and self._may_grow():
                    L.dU = min(2 * L.dU, base)
                    L.streak, L.grown = 0, True
                if not self.dynamic and L.dU < base and on_grid:
                    # on the grid the transported predictor is exact in steady sliding:
                    # try the whole base step again (theory §7.4), as a probe
                    L.dU, L.streak, L.grown, L.reset = base, 0, False, True
                if L.release_at is not None and sgn * (self.U - L.release_at) >= 0:
                    self.set_dynamic(None)
                    L.release_at = None
                    L.recent.clear()
                    L.restart_growth()
                if not self._may_grow():
                    # a step kept short by its local error (dynamics.error_tol) resolves
                    # the motion; it is no sign of a crawl
                    continue
                L.recent.append(self.U)
                if len(L.recent) > self._crawl_window:
                    L.recent.pop(0)
                    # converging, but so slowly that the run would never end: treated as
                    # a failure of the current mode (a near-jump the steps cannot follow)
                    crawl = abs(L.recent[-1] - L.recent[0]) < base
                if not crawl:
                    continue
                L.dU = 0.0
            else:
                if self.dynamic and (L.wall is None or sgn * (target - L.wall) < 0):
                    L.wall = target
                if L.grown:  # the doubled step failed: wait longer before the next doubling
                    L.patience = min(2 * L.patience, MAX_PATIENCE)
                L.streak, L.grown = 0, False
                L.dU = 0.5 * step
                if progress is not None:  # nothing slid, but the step control changed
                    progress(0.0)
            min_step = min_dyn if self.dynamic else min_qs
            if L.dU >= min_step:
                continue
            if dyn.relax and not self.dynamic and not crawl:
                # a snap: pass it at the slide of the step that failed (theory §7.11);
                # the relaxed step counts towards the crawl test like any other
                U_prev = self.U
                jump = self.relax_jump * base if self.relax_jump else max(step, min_step)
                if self.relax(self.U + sgn * jump, self.p):
                    if progress is not None:
                        progress(abs(self.U - U_prev) / self.W)
                    L.recent.append(self.U)
                    L.dU, L.streak = base, 0
                    continue
            L.recent.clear()
            if dyn.fallback and not self.dynamic:
                self._fall_back(L, sgn, min_qs)
                if progress is not None:
                    progress(0.0)
                continue
            if self._switch_guard():
                # the last resort (theory §5.11): on from the last converged state, in the
                # mode of a fresh fallback where there is one (a given density stays)
                if dyn.fallback and dyn.density is None:
                    self._fall_back(L, sgn, min_qs)
                else:
                    L.dU = RESTART_STEPS * min_qs if self.dynamic else base
                    L.restart_growth()
                if progress is not None:
                    progress(0.0)
                continue
            how = " with inertia regularization" if self.dynamic else ""
            where = f"at step {len(self.history['time'])}, {self.where()}"
            why = (self._compression_clause() + self._overhang_clause() + self._jump_clause()
                   + self._stability_clause(min_step) + self._guard_clause())
            if crawl:
                raise SolverFailure(f"stalled{how} {where}: {self._crawl_window} converged steps advanced "
                                    f"less than one base step ({base:.3g} µm){why}")
            raise SolverFailure(f"step cut below the minimum ({min_step:.2e} µm){how} {where}: {out.reason}{why}")

    def _fall_back(self, L: SlideLoop, sgn: float, min_qs: float):
        """Go on with inertia regularization from the last converged state for
        ``dynamics.fallback_hold`` passes (theory §7.8), from 16 minimum quasi-static
        steps; a fallback under way has its hold renewed from here."""
        dyn = self.cfg.dynamics
        if not self.dynamic:
            self.set_dynamic(dyn.fallback_density)
            self.fallbacks += 1
        L.release_at = self.U + sgn * dyn.fallback_hold * self.W
        L.dU = RESTART_STEPS * min_qs
        L.restart_growth()

    def _switch_guard(self) -> bool:
        """Switch the piercing guard on as the last resort before a sliding run stops
        (``solver.piercing_guard_fallback``, theory §5.11): where it is off and the last
        converged state has a contact point deeper than its δ, the only states the guard
        changes. True where it was switched on."""
        ct, g = self.model.contact, self.cfg.solver.piercing_guard_fallback
        if g <= 0.0 or ct.guard_depth > 0.0 or not self.history["penetration"]:
            return False
        if not self.history["penetration"][-1] > g * ct.h_min:
            return False
        ct.guard_depth = g * ct.h_min
        self.guard_switched_at = self.U
        return True

    def _guard_clause(self) -> str:
        """'; <the guard was switched on at …>' where it was, as the last resort, or ''."""
        if self.guard_switched_at is None:
            return ""
        return (f"; the piercing guard (δ = {self.model.contact.guard_depth:.3g} µm, "
                f"solver.piercing_guard_fallback) was switched on at U = {self.guard_switched_at:.5g} µm")

    def _pierced(self, ev: Evaluation) -> str:
        """Why a converged ``ev`` is no solution: the slave pierces the master's surface
        between its contact points (:data:`PIERCING`); '' where it does not."""
        (depth, x), h = ev.contact.deepest, self._h_min
        if not depth > PIERCING * h:
            return ""
        return (f"the slave pierces the master's contact surface between its contact points: a point "
                f"{depth:.3g} µm deep at x = {x % self.W:.4g} µm (limit {PIERCING:g} of the smallest "
                f"master element, {PIERCING * h:.3g} µm) while the weighted gaps hold; the master's surface "
                "elements are stretched further than its contact points resolve")

    def _compression_clause(self) -> str:
        """'; <near inversion at …>' where the last converged state has a quadrature point
        with det F below :data:`NEAR_INVERSION` (theory §7.10), or ''; kept in :attr:`compression`."""
        c = self.compression = self.model.compression(self.q, self.U)
        if not c.det_f < NEAR_INVERSION:
            return ""
        why = "; the last converged state is near inversion: " + c.describe()
        cc = self.model.cavity_contact
        if c.part == "particle" and self.model.master.KLq.size and cc is not None:  # theory §10.6
            n_pairs, closest = self.model.cavity_contact_state(self.q, self.U)
            why += (f": the cavity is closing; the linear void (solver.linear_void) lets its points invert, and "
                    f"the cavity contact (solver.cavity_contact, theory §10.6) holds its walls {cc.delta:.3g} µm "
                    f"apart ({n_pairs} pairs of facing points in contact"
                    + (f", the closest {closest:.3g} µm apart)" if n_pairs else ")"))
        elif c.part == "particle" and self.model.master.KLq.size:  # the linear void, theory §10.5
            why += (": the cavity is closing; the linear void (solver.linear_void) lets its points invert, so "
                    "nothing but the volumetric barrier (solver.cavity_barrier, theory §10.3) keeps its walls "
                    "from passing through each other" + (", and here they have" if c.det_f < 0 else "")
                    + " (solver.cavity_contact, theory §10.6, is the contact between them)")
        elif c.part == "particle":
            why += (": the particle is collapsing, as a near-void does under this pressure: its material "
                    "folds, and the model has no contact between the walls of a closing cavity (a "
                    "volumetric barrier with a little strain gradient, solver.cavity_barrier = 30 and "
                    "solver.gradient_regularization = 0.01, carries some such cells on, at a cost in "
                    "physics: theory §10.2–10.3; so does the barrier over a void whose share is linear, "
                    "solver.linear_void = 0.001 with solver.cavity_barrier = 30, without the strain "
                    "gradient: theory §10.5; and solver.cavity_contact = 0.25 with those two keeps the walls "
                    "from passing through each other: theory §10.6)")
        outlines = self.model.outline_state(self.q, self.U) if c.part == "particle" else []
        if outlines:  # how far the cavity has closed (theory §10.4)
            why += "; " + min(outlines, key=lambda o: o.area_ratio).describe()
        return why

    def _jump_clause(self) -> str:
        """'; <closest points jumped between parts of the slave>' where, in the attempts
        since the last healthy step, master points of nodes active in the last converged
        state had their closest point jump to another part of the slave (theory §5.12),
        or ''."""
        ct = self.model.contact
        if not ct.jumps:
            return ""
        # with a reach (theory eq. 5.12) only the points within 2 g_r of the slave matter
        pts = ct.jumps_that_matter({q: rec[3] for q, rec in ct.jumps.items()}, self.cs.lam_bar > 0.0)
        if not pts:
            return ""
        q = max(pts, key=lambda k: ct.jumps[k][0])
        n, apart, x, dist = ct.jumps[q]
        hint = ""
        if ct.reach_gap == 0:  # the points a reach of 0.1 h_min would take out: beyond 2 g_r
            out = sum(ct.jumps[k][3] > 0.2 * ct.h_min for k in pts)
            if out == 1 and len(pts) == 1:
                hint = ("; solver.contact_reach = 0.1 takes it out of the residual, as it lies more than "
                        "0.2 h_min above the slave")
            elif out == len(pts):
                hint = (f"; solver.contact_reach = 0.1 takes all {out} out of the residual, as they lie more "
                        "than 0.2 h_min above the slave")
            elif out:
                hint = (f"; solver.contact_reach = 0.1 would take {out} of them out of the residual (those "
                        "more than 0.2 h_min above the slave), not the others")
        return (f"; in the attempts the closest point on the slave of {len(pts)} contact point(s) of active "
                f"nodes jumped between parts of the slave, the most often ({n} times) at x = {x:.4g} µm, "
                f"{dist:.2g} µm from the slave, between feet {apart:.2g} µm apart (across a valley): the "
                "normal along which its node's pressure acts and its slip jump with it, so the residual is "
                f"discontinuous there and Newton may not settle (theory §5.12{hint})")

    def _overhang_clause(self) -> str:
        """'; <the slave overhangs under the contact>' where, in the last converged state,
        active contact nodes have points over an overhang of the slave surface (theory
        §5.1) and the projection is vertical, or ''."""
        m = self.model
        ct = m.contact
        if ct.projection != "vertical":  # the closest-point projection follows an overhang
            return ""
        try:
            ranges = ct.overhangs(m.expand(self.q, self.U))
            if not ranges:
                return ""
            ev = m.evaluate(self.q, self.U, self.p, self.cs.copy(), False).contact
        except FloatingPointError:
            return ""
        x = ev.point_x % self.W
        over = np.zeros(len(x), bool)
        for lo, hi in ranges:
            over |= ((x - lo) % self.W) <= hi - lo
        nodes = np.unique(ct.im[over])
        nodes = nodes[ev.active[nodes]]
        if nodes.size == 0:
            return ""
        where = ", ".join(f"x = {lo:.4g}–{hi:.4g} µm" for lo, hi in ranges)
        return (f"; the slave surface overhangs ({where}: a slave flank leaned over) under "
                f"{nodes.size} active contact node(s): the vertical gap jumps at the overhang's edge, "
                "which the vertical projection onto the slave cannot resolve (theory §5.1; "
                "`solver.projection = \"normal\"` follows it, §5.9)")

    def _stability_clause(self, min_step: float) -> str:
        """'; <snap or numerical failure>' for a sliding failure (theory §7.10), or ''.

        The lowest modes of the last converged state, as it stands and in full slip, with
        the mass of the regularization's density; kept in :attr:`stability`. A diagnosis
        that cannot be made (ARPACK, an unusable tangent) leaves the message as it is.
        """
        from .stability import sliding_stability

        dyn = self.cfg.dynamics
        try:
            self.stability = sliding_stability(self.model, self.q, self.U, self.p, self.cs,
                                               dyn.density or dyn.fallback_density, self.direction)
        except (FloatingPointError, RuntimeError, ValueError, np.linalg.LinAlgError):
            self.stability = None
        if self.stability is None:
            return ""
        return "; " + self.stability.describe(min_step / self.velocity)

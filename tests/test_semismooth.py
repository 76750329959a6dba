"""Semi-smooth Newton on the augmented Lagrangian (theory §7.9): Jacobian and solution."""

import numpy as np
import pytest
from conftest import GENTLE, cell

from tribocell.model import Model
from tribocell.simulate import simulate
import tribocell.solver as solver_module
from tribocell.solver import SemiSmooth, Stepper


@pytest.fixture(scope="module")
def sliding_state():
    """The gentle cell a third of a pass into sliding: inactive, stick and slip nodes."""
    cfg = cell(GENTLE, interface__mu=0.3, loading__pressure=0.1).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    st.slide(0.3 * cfg.cell.width, cfg.loading.steps_per_pass)
    return cfg, st


def _F(ssn, st, x, U):
    """The semi-smooth residual [R; C_N/ε_N; C_T/ε_T] at x = (q, λ, t), and the evaluation."""
    n, nA = ssn.n, ssn.nA
    cs = st.cs.copy()
    cs.lam_bar[:], cs.t_bar[:] = x[n : n + nA], x[n + nA :]
    ev, _ = st.newton._evaluate(x[:n], U, st.p, cs, False)
    c = ev.contact
    k = st.model.contact  # the Jacobian's constraint rows are C_N/ε_N and C_T/ε_T
    return np.concatenate([ev.R, (cs.lam_bar - c.lam) / k.eps_n, (cs.t_bar - c.t) / k.eps_t]), ev


@pytest.mark.parametrize("smoothing", [None, 0.5])
def test_bordered_jacobian_matches_finite_differences(sliding_state, smoothing, monkeypatch):
    """``smoothing`` 0.5: a stick–slip corner rounded so widely (theory eq. 5.5b) that
    active nodes lie in the band, where ∂t/∂t̄ and ∂t/∂λ̄ blend stick and slip."""
    cfg, st = sliding_state
    if smoothing is not None:
        monkeypatch.setattr(st.model.contact, "smoothing", smoothing)
    ssn = SemiSmooth(st.newton)
    ssn.aug_tol = cfg.solver.aug_tol
    U = st.U + 0.2 * cfg.cell.width / cfg.loading.steps_per_pass  # off equilibrium, states mixed
    # converged stick nodes may sit right at the slip limit (a kink a finite difference
    # would straddle): move those multipliers away from the limit
    contact = st.model.contact
    cs = st.cs.copy()
    ev, _ = st.newton._evaluate(st.q, U, st.p, cs, True)
    c = ev.contact
    margin = np.abs(cs.t_bar + contact.eps_t * c.s) - contact.mu * c.lam * c.kappa
    near = c.active & (np.abs(margin) < 1e-2 * np.abs(c.t).max())
    away = np.where(margin > 0, 1.0, -1.0)  # slip nodes further out, stick nodes further in
    cs.t_bar[near] += (away * np.sign(cs.t_bar))[near] * 2e-2 * np.abs(c.t).max()
    x0 = np.concatenate([st.q, cs.lam_bar, cs.t_bar])
    ev, _ = st.newton._evaluate(st.q, U, st.p, cs, True)
    c = ev.contact
    assert c.active.any() and (~c.active).any()
    if smoothing is None:
        assert c.stick.any() and (c.active & ~c.stick).any()
    else:
        d = c.grads["dt_dtr"]
        assert np.sum((d > 0.05) & (d < 0.95)) >= 2, d
    J = ssn._jacobian(ev).toarray()
    rng = np.random.default_rng(3)
    n, nA = ssn.n, ssn.nA
    ceq = st.model.contact_eq[st.model.contact_eq >= 0]
    cols = np.concatenate([rng.choice(ceq, 12, replace=False), rng.choice(n, 4, replace=False),
                           n + np.flatnonzero(c.active), n + nA + np.flatnonzero(c.active)])
    scale = np.abs(J).max()
    for j in cols:
        # small h: with ε_T ≈ 1e5 a stick node is close to its slip limit in u
        h = 1e-9 if j < n else 1e-9 * max(1.0, abs(x0[j]))
        e = np.zeros_like(x0)
        e[j] = h
        fp, _ = _F(ssn, st, x0 + e, U)
        fm, _ = _F(ssn, st, x0 - e, U)
        fd = (fp - fm) / (2 * h)
        assert np.max(np.abs(fd - J[:, j])) < 1e-5 * scale, f"column {j}"


def test_semismooth_and_uzawa_reach_the_same_signal():
    base = cell(GENTLE, loading__passes=0.5)
    uz = simulate(base.with_overrides({"solver.contact_solver": "uzawa"}))
    ss = simulate(base.with_overrides({"solver.contact_solver": "semismooth"}))
    assert uz.converged and ss.converged
    # both satisfy the constraints to aug_tol (1e-4 of p̄): the MFC agrees far better
    for t in (0.125, 0.25, 0.5):
        a = np.interp(t, uz["t_over_T"][uz.sliding], uz["mfc"][uz.sliding])
        b = np.interp(t, ss["t_over_T"][ss.sliding], ss["mfc"][ss.sliding])
        assert abs(a - b) < 1e-5, t


def test_auto_solves_with_the_semismooth_newton_where_uzawa_fails(monkeypatch):
    """``contact_solver = "auto"`` (theory §7.9): a sliding step whose Uzawa attempts all
    fail is solved by the semi-smooth Newton instead of being cut back, and the signal is
    that of plain Uzawa. Uzawa is crippled to one augmentation while it slides (the ramp
    needs more), so that its augmentations stall. A semi-smooth attempt after Uzawa's
    stops within ``solver.alternate_iterations``; the first one starts where Uzawa's
    augmentations stalled."""
    base = cell(GENTLE, loading__passes=0.5)
    plain = simulate(base.with_overrides({"solver.contact_solver": "uzawa"}))
    solve, attempts = SemiSmooth.solve, []
    uzawa = solver_module.solve_step

    def crippled(newton, q0, U, p, cs, aug_tol, max_aug, *a, **k):
        return uzawa(newton, q0, U, p, cs, aug_tol, 1 if U != 0 else max_aug, *a, **k)

    monkeypatch.setattr(solver_module, "solve_step", crippled)

    def spy(self, *a, max_iter=None, **k):
        out = solve(self, *a, max_iter=max_iter, **k)
        attempts.append((max_iter, out.iterations, out.converged))
        return out

    monkeypatch.setattr(SemiSmooth, "solve", spy)
    log, attempt = [], Stepper._attempt  # (solver, predictor, multipliers, outcome, its multipliers)

    def logged(self, q_pred, U, p, v_fixed, multipliers=None, contact_solver=None, max_iter=None, **kw):
        out, cs = attempt(self, q_pred, U, p, v_fixed, multipliers, contact_solver, max_iter, **kw)
        log.append((contact_solver, q_pred.copy(), multipliers, out, cs.lam_bar.copy(), cs.t_bar.copy()))
        return out, cs

    monkeypatch.setattr(Stepper, "_attempt", logged)
    auto = simulate(base.with_overrides({"solver.contact_solver": "auto", "solver.alternate_iterations": 6}))
    assert plain.converged and auto.converged
    # where the augmentations stalled, the semi-smooth Newton starts from that state and
    # those multipliers, and solves the step
    stalled = [a for a in log if a[0] == "uzawa" and a[3].reason.startswith("augmentations")]
    polished = [b for b in log if b[0] == "semismooth" and b[2] is not None
                and any(np.array_equal(b[1], a[3].q) and np.array_equal(b[2][0], a[4])
                        and np.array_equal(b[2][1], a[5]) for a in stalled)]
    assert stalled and polished and all(b[3].converged for b in polished)
    assert auto.timings.get("n_semismooth_steps", 0) > 0
    budgeted = [(n, ok) for m, n, ok in attempts if m is not None]
    assert budgeted and all(m == 6 for m, _, _ in attempts if m is not None)
    assert all(n <= 6 for n, _ in budgeted)
    assert "n_semismooth_steps" not in plain.timings
    # compared at the slides both runs stepped on, not interpolated (the MFC curves more
    # than 1e-5 between steps). While parts of the interface stick the MFC depends on the
    # step sequence (frictional history, 2.8e-5 here); in full slip it does not.
    ta, tb = np.round(plain["t_over_T"][plain.sliding], 9), np.round(auto["t_over_T"][auto.sliding], 9)
    common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    assert len(common) >= 4 and common[-1] == 0.5
    diff = np.abs(plain["mfc"][plain.sliding][ia] - auto["mfc"][auto.sliding][ib])
    assert np.max(diff) < 1e-4
    assert diff[-1] < 1e-8


def test_the_first_uzawa_stall_is_polished_at_once_and_leads_the_next_step(monkeypatch):
    """Where Uzawa's augmentations stall, the semi-smooth Newton goes on from that state
    at once, before Uzawa's other predictors; a step solved so is led next by Uzawa from
    the predictor that stalled, which hands over to the polish after POLISH_EARLY
    augmentations (theory §7.9). Every sliding Uzawa attempt that converges is turned
    into a stall (a failure in equilibrium, as when its augmentations stop short of
    aug_tol)."""
    base = cell(GENTLE, loading__passes=0.5)
    plain = simulate(base.with_overrides({"solver.contact_solver": "uzawa"}))
    uzawa = solver_module.solve_step

    def stalling(newton, q0, U, p, cs, *a, **k):
        out = uzawa(newton, q0, U, p, cs, *a, **k)
        if U != 0 and out.converged:
            out.converged, out.in_equilibrium, out.reason = False, True, "made to stall"
        return out

    monkeypatch.setattr(solver_module, "solve_step", stalling)
    log, attempt = [], Stepper._attempt  # (U, solver, predictor, multipliers, outcome, lead)

    def logged(self, q_pred, U, p, v_fixed, multipliers=None, contact_solver=None, max_iter=None, **kw):
        lead = (self._lead, self._lead_solver, kw.get("max_aug"), kw.get("foresee_stall"))
        out, cs = attempt(self, q_pred, U, p, v_fixed, multipliers, contact_solver, max_iter, **kw)
        if U != 0:
            log.append((U, contact_solver, q_pred.copy(), multipliers, out, lead))
        return out, cs

    monkeypatch.setattr(Stepper, "_attempt", logged)
    r = simulate(base.with_overrides({"solver.contact_solver": "auto"}))
    assert r.converged
    stalls = [i for i, a in enumerate(log) if a[1] == "uzawa" and a[4].in_equilibrium]
    assert len(stalls) >= 4
    assert log[stalls[0]][5][2] is None  # no step polished yet: the whole budget
    # the first Uzawa attempt of each step, whose stall the polish takes, may foresee it
    assert all(log[i][5][3] for i in stalls)
    for i in stalls:
        U, _, _, _, out, _ = log[i]
        # at once the semi-smooth Newton, from that state, and it solves the step
        U2, solver2, q2, mult2, out2, _ = log[i + 1]
        assert solver2 == "semismooth" and U2 == U and np.array_equal(q2, out.q) and mult2 is not None
        assert out2.converged
        if i + 2 < len(log):
            # the next step is led by Uzawa, from a predictor, not from the polished state,
            # with POLISH_EARLY augmentations before the polish takes over
            U3, solver3, _, _, out3, lead = log[i + 2]
            assert U3 != U and solver3 == "uzawa" and lead[1] == "polished"
            assert lead[0] in ("transported", "extrapolated", "last", "rigid")
            assert lead[2] == solver_module.POLISH_EARLY and len(out3.residuals) <= lead[2]
    # each step is polished from Uzawa's state: the signal is plain Uzawa's
    assert np.allclose(r["mfc"], plain["mfc"], rtol=0, atol=1e-8)


@pytest.mark.parametrize("contact_solver, in_ramp", [("uzawa", False), ("auto", True)])
def test_a_stall_is_polished_only_where_the_semi_smooth_newton_may_run(monkeypatch, contact_solver, in_ramp):
    """``"uzawa"`` is the augmentation loop alone, and approach and ramp steps use Uzawa
    only (theory §7.9): a stall there is a failure of the attempt, not a start for the
    semi-smooth Newton."""
    uzawa = solver_module.solve_step

    def stalling(newton, q0, U, p, cs, *a, **k):
        out = uzawa(newton, q0, U, p, cs, *a, **k)
        if (U == 0) == in_ramp and out.converged:
            out.converged, out.in_equilibrium, out.reason = False, True, "made to stall"
        return out

    monkeypatch.setattr(solver_module, "solve_step", stalling)
    solvers, foresee, attempt = [], [], Stepper._attempt

    def logged(self, q_pred, U, p, v_fixed, multipliers=None, contact_solver=None, max_iter=None, **kw):
        solvers.append(contact_solver)
        foresee.append(kw.get("foresee_stall", False) or kw.get("max_aug") is not None)
        return attempt(self, q_pred, U, p, v_fixed, multipliers, contact_solver, max_iter, **kw)

    monkeypatch.setattr(Stepper, "_attempt", logged)
    r = simulate(cell(GENTLE, loading__passes=0.25, solver__contact_solver=contact_solver,
                      dynamics__fallback=False, solver__piercing_guard_fallback=0.0))
    assert not r.converged and np.all(r["slide"] == 0)  # stopped at the first stalled step
    assert "semismooth" not in solvers and r.timings.get("n_semismooth_steps", 0) == 0
    assert not any(foresee)  # no polish to follow: Uzawa keeps its whole budget

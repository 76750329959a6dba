"""Robust stepping (issue 4): inertia fallback, provoked failures and their diagnostics."""

import re

import numpy as np
import pytest
from conftest import FLAT, GENTLE, NEAR_VOID, cell

from tribocell import solver as solver_mod
from tribocell.model import Model
from tribocell.signal import afc, p2p, steady_mask, summarize
from tribocell.simulate import simulate
from tribocell.store import read_result, summary_dict, write_result


def _sabotage(monkeypatch, what, start, stop=np.inf, only_quasi_static=False):
    """Make every evaluation with start ≤ U/W < stop fail as ``what`` (NaN or inversion)."""
    evaluate = Model.evaluate

    def bad(self, q, U, p, cs, want_matrix=True):
        ev = evaluate(self, q, U, p, cs, want_matrix)
        hit = start <= U / self.W < stop
        if hit and only_quasi_static and _dynamic_now[0]:
            hit = False
        if hit and what == "nan":
            ev.R[0] = np.nan
        elif hit:
            ev.jmin = -0.5
        return ev

    monkeypatch.setattr(Model, "evaluate", bad)


_dynamic_now = [False]


@pytest.fixture
def track_dynamic(monkeypatch):
    """Expose whether the current step runs with inertia (for quasi-static-only sabotage)."""
    solve = solver_mod.Newton.solve

    def solve_tracked(self, *a, **k):
        _dynamic_now[0] = self.inertia is not None
        return solve(self, *a, **k)

    monkeypatch.setattr(solver_mod.Newton, "solve", solve_tracked)
    yield
    _dynamic_now[0] = False


@pytest.mark.parametrize("what, message", [("nan", "NaN in the residual"),
                                           ("inversion", "element inversion")])
def test_provoked_failure_says_where_and_why_and_keeps_the_partial_result(monkeypatch, tmp_path, what, message):
    _sabotage(monkeypatch, what, start=0.5)
    cfg = cell(FLAT, dynamics__fallback=False)
    r = simulate(cfg)
    assert not r.converged
    assert "step cut below the minimum" in r.status and message in r.status
    assert "U = " in r.status and "V = " in r.status and "at step" in r.status
    slide = r["slide"][r.sliding]
    # everything before the sabotaged stretch is kept, nothing at or beyond it
    assert slide.max() < 0.5 * cfg.cell.width
    assert slide.max() > 0.5 * cfg.cell.width - cfg.cell.width / cfg.loading.steps_per_pass - 1e-12
    write_result(r, tmp_path)
    ds = read_result(tmp_path)
    assert ds.attrs["status"] == r.status
    assert ds.sizes["step"] == r.n_steps


def test_failure_that_inertia_cannot_pass_says_so(monkeypatch):
    _sabotage(monkeypatch, "nan", start=0.5)
    r = simulate(cell(FLAT))  # fallback on by default: tried, and fails too
    assert "with inertia regularization" in r.status and "NaN in the residual" in r.status
    assert r["slide"][r.sliding].max() < 0.5 * r.config.cell.width


def test_real_kernel_reports_inverted_elements():
    model = Model(cell(FLAT).resolve(), top="rigid")
    newton = solver_mod.Newton(model, 1e-8, 5, 1.0)
    cs = model.initial_state()
    u = np.zeros(model.n_full)
    assert newton._eval(model.reduce(u), 0.0, 0.0, cs).jmin > 0  # undeformed: admissible
    u[model.top_y] = -3 * model.cfg.master.height  # the top row pushed below the bottom
    with pytest.raises(solver_mod._Invalid, match="element inversion"):
        newton._eval(model.reduce(u), 0.0, 0.0, cs)


def test_compression_finds_the_smallest_det_f_in_closed_form():
    """A flat master compressed by u_y = c η (η = 0 at its contact surface, 1 at its top;
    linear in η, so in the spline space) has F_yy = 1 + c/H and det F = 1 + c/H at every
    point; the undeformed slave keeps det F = 1."""
    cfg = cell(FLAT).resolve()
    model = Model(cfg, top="rigid")
    by = model.master.mesh.by
    eta = np.linspace(0.0, 1.0, 4 * by.n_functions)
    coef = np.linalg.lstsq(by.dense(eta), eta, rcond=None)[0]  # Σ_b N_b(η) coef_b = η
    c = -0.6 * cfg.master.height
    u = np.zeros(model.n_full)
    d0, n_xi = model.master.dof0, model.master.mesh.n_xi
    u[d0 + 1 : d0 + model.master.n_dofs : 2] = c * np.repeat(coef, n_xi)
    comp = model.compression(model.reduce(u), 0.0)
    assert comp.part == "master"
    assert comp.det_f == pytest.approx(1 + c / cfg.master.height, rel=1e-9)
    assert comp.elsewhere == pytest.approx(1.0, abs=1e-12)


def test_contact_reports_the_gap_at_every_contact_point_in_closed_form():
    """Flat on flat, the master translated rigidly by (0.3 µm, −δ) from touching: every
    contact point is δ deep, at its reference x shifted by 0.3 µm."""
    cfg = cell(FLAT).resolve()
    model = Model(cfg, top="rigid")
    cs = model.initial_state()
    u = np.zeros(model.n_full)
    d0, nd = model.master.dof0, model.master.n_dofs
    delta = 0.01
    u[d0 : d0 + nd : 2] = 0.3
    u[d0 + 1 : d0 + nd : 2] = -delta
    ev = model.contact.evaluate(u, cs, want_matrix=False)
    np.testing.assert_allclose(ev.point_gap, -delta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.sort(ev.point_x - 0.3), np.sort(model.contact.A0[:, 0]), rtol=0, atol=1e-12)


def test_the_augmented_lagrangian_closes_the_gap_of_flat_on_flat_to_its_tolerance():
    """``penetration`` is the deepest contact point per step. Flat on flat, the
    multipliers converge to the pressure, and what is left of the gap is the last
    multiplier change over the penalty: at most aug_tol · p̄ / ε_N."""
    cfg = cell(FLAT).resolve()
    r = simulate(cfg)
    assert r.converged
    eps_n = Model(cfg, top="rigid").contact.eps_n
    bound = cfg.solver.aug_tol * cfg.loading.pressure / eps_n
    depth = r["penetration"][r.sliding]
    assert depth.max() <= bound, (depth.max(), bound)
    assert np.all(r["penetration"] >= 0)


def test_a_master_too_coarse_for_the_slave_peak_is_pierced_and_says_so(monkeypatch):
    """Three master elements across the steep default slave, one contact point each: the
    peak meets the master between the points' mortar supports, and the approach goes on
    pushing the master onto it with the weighted gaps all open (without the check it
    ends 'did not make contact' 0.072 µm deep). The limit is lowered to a quarter
    element (0.0375 µm), which this approach reaches; the converged states are then
    rejected, and the run stops with that reason."""
    monkeypatch.setattr(solver_mod, "PIERCING", 0.25)
    r = simulate(cell({}, **{"master.elements": [4, 3], "slave.elements": [4, 6], "solver.contact_points": 1,
                             "loading.passes": 0.5, "loading.ramp_steps": 4}))
    assert not r.converged and r.n_steps > 0
    assert r.status.startswith("approach failed") and "pierces the master's contact surface" in r.status, r.status
    depth = float(re.search(r"a point (\S+) µm deep", r.status).group(1))
    h = min(1.0 / 3, 0.6 / 4)
    assert 0.999 * 0.25 * h < depth < 1.5 * 0.25 * h  # (3 digits printed)
    assert r["penetration"].max() <= 0.25 * h  # no accepted step is deeper than the limit
    assert r.timings["n_pierced"] > 0


def test_a_collapsing_near_void_says_so():
    """A near-void particle (MR = 1e-4) close under the master's surface, pressed at
    p̄ = 2 MPa = 3.2 G_m: the cavity closes, its walls fold, and the ramp stops. The
    message says that the last converged state is near inversion in the particle, while
    the matrix around it stays far from inversion. (Quasi-statically: the ramp's
    inertia fallback carries this cell past the fold: test_ramp_fallback.py)"""
    r = simulate(cell(GENTLE, **NEAR_VOID, **{"dynamics.fallback": False}))
    assert not r.converged
    assert "near inversion" in r.status and "in a particle of the master" in r.status, r.status
    assert "closing cavity" in r.status and "folds" in r.status
    assert "solver.cavity_barrier" in r.status  # and what may carry the cell on
    assert "solver.linear_void" in r.status
    det_f, elsewhere = (float(x) for x in
                        re.search(r"det F = (\S+) .*elsewhere ≥ (\S+)\)", r.status).groups())
    assert det_f < solver_mod.NEAR_INVERSION < 0.5 < elsewhere
    comp = r.diagnostics["compression"]  # the numbers of the message, kept with the result
    assert comp.part == "particle" and comp.det_f == pytest.approx(det_f, rel=1e-2)
    # and how far the cavity has closed (theory §10.4): its outline's area and the
    # closest approach of its walls, against its diameter
    area, gap, diameter = (float(x) for x in re.search(
        r"outline of particle 0 encloses (\S+) of its area, and two of its points a quarter turn apart "
        r"are (\S+) µm apart \(its diameter: (\S+) µm\)", r.status).groups())
    assert 0 < area < 1 and 0 < gap < diameter / np.sqrt(2)  # closer than in the reference circle


def test_fallback_passes_a_quasi_static_failure_and_marks_its_steps(monkeypatch, track_dynamic):
    cfg = cell(FLAT, dynamics__fallback_hold=0.25)
    ref = simulate(cfg)
    assert ref.converged and ref["regularized"].sum() == 0
    _sabotage(monkeypatch, "nan", start=0.6, stop=0.7, only_quasi_static=True)
    r = simulate(cfg)
    assert r.converged, r.status
    reg = r["regularized"].astype(bool)
    U = r["slide"] / cfg.cell.width
    assert reg.any()
    # regularized from the failure point for fallback_hold passes, then quasi-static again
    assert U[reg].min() >= 0.6 - 1e-9 and U[reg].min() < 0.6 + 1 / cfg.loading.steps_per_pass
    assert U[reg].max() <= 0.6 + 0.25 + 1 / cfg.loading.steps_per_pass + 1e-9
    idx = np.flatnonzero(reg)
    assert np.all(np.diff(idx) == 1), reg  # one stretch, from the failure to the hold's end
    assert idx[-1] < len(reg) - 2 and U[idx[-1] + 1] > 0.85  # then quasi-static to the end
    # flat on flat: the regularized stretch still gives MFC = μ (density far below physical)
    s = summarize(r)
    assert s["afc"] == pytest.approx(cfg.interface.mu, rel=1e-6)
    assert summary_dict(r)["regularized_steps"] == reg.sum()


def test_the_ramp_falls_back_on_inertia_where_it_cannot_pass_a_pressure(monkeypatch, track_dynamic, capsys):
    """Every quasi-static solve at 0.1 < p < 0.5 MPa fails (as NaN): the force-controlled
    ramp cannot pass 0.1 MPa even with its cut-back, and stops there with the fallback
    off. With it on, the ramp goes on with inertia from its last converged state, to p̄,
    where the state settles into the quasi-static one; the slide is then quasi-static
    throughout and gives the unsabotaged run's signal (flat on flat: MFC = μ)."""
    cfg = cell(FLAT, loading__ramp_steps=4)
    ref = simulate(cfg)
    evaluate = Model.evaluate

    def bad(self, q, U, p, cs, want_matrix=True):
        ev = evaluate(self, q, U, p, cs, want_matrix)
        if 0.1 < p < 0.5 and not _dynamic_now[0]:
            ev.R[0] = np.nan
        return ev

    monkeypatch.setattr(Model, "evaluate", bad)
    stopped = simulate(cfg.with_overrides({"dynamics.fallback": False}))
    assert not stopped.converged and not stopped.sliding.any()
    assert stopped.status.startswith("step cut below the minimum at U = 0 µm") and "NaN" in stopped.status
    assert 0.09 < stopped["pressure"][-1] <= 0.1  # the partial ramp is kept, up to the wall

    r = simulate(cfg, progress=True)
    assert r.converged, r.status
    bar = [ln for ln in capsys.readouterr().err.replace("\r", "\n").splitlines() if "pressure ramp" in ln]
    assert any("inertia" in ln for ln in bar) and not any("inertia" in ln for ln in bar[:3])  # it says so
    ramp, reg = ~r.sliding, r["regularized"].astype(bool)
    p = r["pressure"]
    assert reg[ramp].any() and not reg[r.sliding].any()
    first = np.flatnonzero(reg)[0]
    assert p[first - 1] <= 0.1 < p[np.flatnonzero(reg)].max()  # from the wall on
    assert not reg[np.flatnonzero(ramp)[-1]]  # the settled state at p̄ is quasi-static
    assert p[np.flatnonzero(ramp)[-1]] == pytest.approx(cfg.loading.pressure)
    assert summary_dict(r)["regularized_steps"] == reg.sum()
    np.testing.assert_allclose(r["slide"][r.sliding], ref["slide"][ref.sliding], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r["mfc"][r.sliding], ref["mfc"][ref.sliding], rtol=0, atol=1e-8)
    assert summarize(r)["afc"] == pytest.approx(cfg.interface.mu, rel=1e-6)


def test_a_ramp_state_that_does_not_settle_stops_the_run_with_its_reason(monkeypatch, track_dynamic):
    """Every quasi-static solve above 0.1 MPa fails: the ramp reaches p̄ with inertia, but
    no quasi-static solve holds its state there, so after SETTLE_STEPS ramp steps' time
    held at p̄ the run stops, saying so, with the ramp's steps kept (the held ones too)."""
    cfg = cell(FLAT, loading__ramp_steps=4)
    evaluate = Model.evaluate

    def bad(self, q, U, p, cs, want_matrix=True):
        ev = evaluate(self, q, U, p, cs, want_matrix)
        if p > 0.1 and not _dynamic_now[0]:
            ev.R[0] = np.nan
        return ev

    monkeypatch.setattr(Model, "evaluate", bad)
    r = simulate(cfg)
    assert not r.converged and not r.sliding.any()
    assert r.status.startswith("the pressure ramp reached p̄ with inertia regularization, but its state did not "
                               f"settle: after {solver_mod.SETTLE_STEPS} ramp steps' time at U = 0 µm"), r.status
    assert "NaN" in r.status
    p, reg = r["pressure"], r["regularized"].astype(bool)
    held = reg & np.isclose(p, cfg.loading.pressure, rtol=1e-12, atol=0)
    assert held.sum() >= solver_mod.SETTLE_STEPS  # the held steps are kept, as dynamic ones
    assert reg[np.flatnonzero(p > 0.1)].all()  # nothing above the wall was solved quasi-statically


def test_tiny_density_reproduces_the_quasi_static_signal():
    base = cell(GENTLE, master__texture__rms=0.15,
                master__particle={"mr": 8.0, "shift": 2.7, "vf": 0.25})
    qs = simulate(base)
    dyn = simulate(base.with_overrides({"dynamics.density": 1e-7}))
    assert qs.converged and dyn.converged
    assert dyn["regularized"][dyn.sliding].all() and not qs["regularized"].any()
    # the step control may cut a step back in one run and not the other (measured: the
    # dynamic run took 2 more steps, which alone move the trapezoidal AFC by 3e-5), so
    # the two signals are compared at the slides both runs stopped at: pointwise, and
    # by the AFC and P2P of those common samples
    mask_q, mask_d = (steady_mask(r.steps["t_over_T"], r.sliding, base.loading.passes) for r in (qs, dyn))
    U_q, U_d = (np.round(r.steps["slide"], 10) for r in (qs, dyn))
    common = np.intersect1d(U_q[mask_q], U_d[mask_d])
    assert len(common) >= 0.9 * mask_q.sum()
    i_q, i_d = np.searchsorted(U_q, common), np.searchsorted(U_d, common)
    f_q, f_d = qs.steps["mfc"][i_q], dyn.steps["mfc"][i_d]
    np.testing.assert_allclose(f_d, f_q, atol=1e-8)
    t, every = qs.steps["t_over_T"][i_q], np.ones(len(common), bool)
    assert abs(afc(t, f_q, every) - afc(t, f_d, every)) < 1e-8
    assert abs(p2p(f_q, every, t) - p2p(f_d, every, t)) < 1e-5 * max(p2p(f_q, every, t), 1e-3)


def test_a_crawling_slide_falls_back_then_stops_with_its_reason(monkeypatch):
    # every step wider than 1/1000 of the base step fails: the slide converges, but crawls
    advance = solver_mod.Stepper.advance

    def narrow(self, U, p, sliding, v_fixed=None, probe=False):
        base = self.W / self.cfg.loading.steps_per_pass
        if sliding and abs(U - self.U) > base / 1000:
            return solver_mod.StepOutcome(self.q, None, 0, False, "sabotaged", [])
        return advance(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(solver_mod.Stepper, "advance", narrow)
    r = simulate(cell(FLAT))
    assert r.status.startswith("stalled with inertia regularization")
    # dynamic steps may take ten times as many to resolve a snap (theory §7.8)
    assert "400 converged steps advanced less than one base step" in r.status
    # the quasi-static crawl came first, then the regularized one: both are kept
    reg = r["regularized"][r.sliding].astype(bool)
    assert (~reg).sum() >= 40 and reg.sum() >= 400


def test_a_step_that_fails_at_the_minimum_is_relaxed_to_the_quasi_static_equilibrium(monkeypatch):
    # every quasi-static step across U* = 0.6 W fails, however short: only the relaxation
    # at fixed slide (theory §7.11), whose pseudo-steps are not sabotaged, can pass it
    cfg = cell(FLAT, dynamics__relax=True)
    W, mu = cfg.cell.width, cfg.interface.mu
    ref = simulate(cfg)
    U_star = 0.6 * W
    advance = solver_mod.Stepper.advance

    def blocked(self, U, p, sliding, v_fixed=None, probe=False):
        if sliding and self.U < U_star <= U:
            return solver_mod.StepOutcome(self.q, None, 0, False, "sabotaged", [])
        return advance(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(solver_mod.Stepper, "advance", blocked)
    r = simulate(cfg)
    assert r.converged, r.status
    relaxed = r["relaxed"].astype(bool)
    assert relaxed.sum() == 1 and r["regularized"].sum() == 0  # no inertia fallback needed
    k = int(np.flatnonzero(relaxed)[0])
    U_prev, U_k = r["slide"][k - 1], r["slide"][k]
    assert U_prev < U_star <= U_k
    # the relaxed step is the quasi-static equilibrium: flat on flat, MFC = μ and the
    # plate's V that of the unsabotaged run
    assert r["mfc"][k] == pytest.approx(mu, rel=1e-6)
    assert r["normal_disp"][k] == pytest.approx(ref["normal_disp"][ref.sliding][-1], rel=1e-6)
    # full slip over the step: the frictional work of the pseudo-time path is μ p̄ W ΔU
    fy = r["fy"][k]
    assert r["dissipation"][k] == pytest.approx(mu * fy * (U_k - U_prev), rel=1e-5)
    assert summary_dict(r)["relaxed_steps"] == 1
    assert r.diagnostics["relaxations"][0]["pseudo_steps"] >= 1
    assert summarize(r)["afc"] == pytest.approx(mu, rel=1e-6)



def _blocked_unguarded(monkeypatch, start):
    """Make every sliding step past ``start`` W fail while the piercing guard is off."""
    advance = solver_mod.Stepper.advance

    def blocked(self, U, p, sliding, v_fixed=None, probe=False):
        if sliding and U > start * self.W and self.model.contact.guard_depth == 0.0:
            return solver_mod.StepOutcome(self.q, None, 0, False, "sabotaged", [])
        return advance(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(solver_mod.Stepper, "advance", blocked)


def test_the_piercing_guard_is_switched_on_as_the_last_resort_and_marks_its_steps(monkeypatch):
    # the gentle cell's converged contact points lie 3.2e-4 h_min inside the slave: a
    # guard of δ = 1e-4 h_min acts on them, and is the only thing that passes U = 0.5 W
    cfg = cell(GENTLE, solver__piercing_guard_fallback=1e-4, dynamics__fallback_hold=0.25)
    ref = simulate(cfg)
    assert ref.converged and ref["guarded"].sum() == 0
    _blocked_unguarded(monkeypatch, 0.5)
    r = simulate(cfg)
    assert r.converged, r.status
    U = r["slide"] / cfg.cell.width
    guarded = r["guarded"].astype(bool)
    # off up to the failure, then on to the end, from the last converged state
    k = int(np.argmax(guarded))
    assert guarded[k:].all() and not guarded[:k].any()
    assert U[k - 1] <= 0.5 + 1e-12 and U[k] > 0.5
    assert U[k - 1] == pytest.approx(0.5, abs=1e-9)  # nothing before the failure was lost
    # the inertia fallback came first and failed too; the guard went on with inertia for
    # a fallback's hold, then quasi-static
    assert r["regularized"][k] and not r["regularized"][-1]
    assert summary_dict(r)["guarded_steps"] == guarded.sum()
    # the guard acts: at the end of the slide its deepest point is shallower than the
    # unguarded run's (by 0.6 % here, as the mortar's weighted gaps hold the rest), not past δ
    h = Model(cfg.resolve(), top="rigid").contact.h_min
    assert r["slide"][-1] == pytest.approx(ref["slide"][-1])
    assert 1e-4 * h < r["penetration"][-1] < (1 - 1e-3) * ref["penetration"][-1]


def test_the_last_resort_guard_is_not_switched_on_where_it_would_change_nothing(monkeypatch):
    # δ = 1e-2 h_min: no converged point is that deep, so the guard would change no state
    _blocked_unguarded(monkeypatch, 0.5)
    r = simulate(cell(GENTLE, solver__piercing_guard_fallback=1e-2))
    assert r.status.startswith("step cut below the minimum (") and "piercing guard" not in r.status
    assert r["guarded"].sum() == 0 and r["slide"].max() == pytest.approx(0.5 * r.config.cell.width)

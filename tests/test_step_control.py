"""The sliding step control of theory §7.4: cut-back, regrowth and its memory."""

from types import SimpleNamespace

import numpy as np
import pytest

from tests.conftest import GENTLE, cell
from tribocell.model import Model
from tribocell.solver import MAX_PATIENCE, Stepper, SolverFailure, step_length


def scripted(monkeypatch, longest, probes=None, shortest=0.0):
    """Replace the step's solve by one that passes every step up to ``longest(U)`` µm and
    fails every longer one (and every one shorter than ``shortest`` µm); returns the record
    of tried steps (length, passed). The ``probe`` flag of each tried step goes to
    ``probes``, where a list is given."""
    tried = []

    def advance(self, U, p, sliding, v_fixed=None, probe=False):
        step = abs(U - self.U)
        ok = shortest * (1 - 1e-9) <= step <= longest(self.U) * (1 + 1e-9)
        tried.append((step, ok))
        if probes is not None:
            probes.append(probe)
        if ok:
            self.U = U
        return SimpleNamespace(converged=ok, reason="" if ok else "scripted failure")

    monkeypatch.setattr(Stepper, "advance", advance)
    return tried


def in_bases(tried, probes, base):
    """(length / base, passed, probe) of every tried step."""
    return [(round(step / base, 9), ok, probe) for (step, ok), probe in zip(tried, probes, strict=True)]


@pytest.fixture
def stepper():
    cfg = cell(GENTLE).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.set_dynamic(1e-5)  # off the grid reset of quasi-static steps: only the regrowth acts
    return st


def test_a_doubling_that_keeps_failing_is_tried_ever_more_rarely(stepper, monkeypatch):
    """Where only a quarter base step passes, the plain rule (double after two successes)
    fails every third attempt; the memory waits 2, 4, 8, then MAX_PATIENCE successes."""
    base = stepper.base_step(stepper.cfg.loading.steps_per_pass)
    tried = scripted(monkeypatch, lambda U: 0.25 * base)
    stepper.slide(32 * base, stepper.cfg.loading.steps_per_pass)
    passed = [s for s, ok in tried if ok]
    failed = [s for s, ok in tried if not ok]
    assert stepper.U == pytest.approx(32 * base)
    np.testing.assert_allclose(passed, 0.25 * base)  # the slide itself is unchanged
    assert len(passed) == 128
    # the two cut-backs from the base step, then one failed doubling after 2, 4, 8, 16,
    # 16, ... successes (a doubling clipped at the grid point passes and is no test);
    # the plain rule fails once per two successes, 64 times
    assert len(failed) <= 2 + 3 + int(np.ceil((128 - 14) / MAX_PATIENCE))
    assert stepper.loop.patience == MAX_PATIENCE


def test_the_step_grows_back_once_longer_steps_pass_again(stepper, monkeypatch):
    """After a hard stretch has raised the patience, passed doublings lower it again, so
    the step is back at the base step soon after the hard stretch ends."""
    base = stepper.base_step(stepper.cfg.loading.steps_per_pass)
    tried = scripted(monkeypatch, lambda U: 0.25 * base if U < 16 * base else base)
    stepper.slide(32 * base, stepper.cfg.loading.steps_per_pass)
    assert stepper.U == pytest.approx(32 * base)
    assert tried[-1] == (pytest.approx(base), True)
    assert stepper.loop.dU == base and stepper.loop.patience == 2
    # back to the base step within MAX_PATIENCE + 8 + 4 (+ 2) short steps of the end of it
    k = next(i for i, (s, ok) in enumerate(tried) if ok and s == pytest.approx(base))
    short_after = sum(1 for s, ok in tried[:k] if ok and s < base and s > 0)
    assert short_after - 64 <= MAX_PATIENCE + 8 + 4 + 2


def test_a_grid_reset_is_a_probe(monkeypatch):
    """Quasi-static steps go back to the base step at every grid point; where only half a
    base step passes, that retry fails once per element. It is a probe: one solve each,
    not one per predictor (the first failure, of the steady base step, is no probe)."""
    cfg = cell(GENTLE).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    base = st.base_step(cfg.loading.steps_per_pass)
    probes = []
    record = scripted(monkeypatch, lambda U: 0.5 * base, probes)
    st.slide(32 * base, cfg.loading.steps_per_pass)
    tried = in_bases(record, probes, base)
    assert st.U == pytest.approx(32 * base) and not st.dynamic
    assert [t for t in tried if t[1]] == [(0.5, True, False)] * 64  # the slide is unchanged
    failed = [t for t in tried if not t[1]]
    assert len(failed) == 32  # the base step, once per element
    assert failed[0] == (1.0, False, False) and set(failed[1:]) == {(1.0, False, True)}


def test_a_grid_reset_after_one_failure_is_immediate(monkeypatch):
    """One hard step in steady sliding: cut back once, two half steps, and the next grid
    point already tries the base step again (and it passes)."""
    cfg = cell(GENTLE).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    base = st.base_step(cfg.loading.steps_per_pass)
    hard = (3 * base, 4 * base)
    tried = scripted(monkeypatch, lambda U: 0.5 * base if hard[0] - 1e-9 <= U < hard[1] - 1e-9 else base)
    st.slide(8 * base, cfg.loading.steps_per_pass)
    steps = [round(s / base, 9) for s, ok in tried]
    oks = [ok for s, ok in tried]
    assert steps == [1, 1, 1, 1, 0.5, 0.5, 1, 1, 1, 1] and oks.count(False) == 1
    assert st.loop.dU == base and st.loop.patience == 2


def test_a_probe_costs_one_solve_and_a_full_step_every_predictor(monkeypatch):
    """A quasi-static doubling is a probe: where its leading attempt fails it is cut back
    at once, whereas a step of a length that passed before tries every predictor and then
    the semi-smooth Newton (theory §7.4, §7.9). Under the inertia fallback a doubling
    tries them all: with probes there the gentle near-void corner μ 0.5, p̄ 2, G_s 0.5
    kept its dynamic steps short until it stalled at U = 0.817 µm (verification §5b)."""
    cfg = cell(GENTLE).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    calls = []

    def attempt(self, q_pred, U, p, v_fixed, multipliers=None, contact_solver=None, max_iter=None, **kw):
        calls.append(contact_solver)
        return SimpleNamespace(converged=False, in_equilibrium=False, reason="scripted"), None

    monkeypatch.setattr(Stepper, "_attempt", attempt)
    base = st.base_step(cfg.loading.steps_per_pass)
    assert not st.advance(st.U + base, st.p, True, probe=True).converged
    assert calls == ["uzawa"]
    calls.clear()
    assert not st.advance(st.U + base, st.p, True).converged
    assert calls.count("uzawa") >= 3 and calls[-1] == "semismooth"
    # in the slide: the failed doubling of the scripted stretch is a probe, quasi-statically
    # only
    for dynamic in (False, True):
        st = Stepper(Model(cfg, top="rigid"), cfg)
        probes = []
        record = scripted(monkeypatch, lambda U: 0.25 * base, probes)
        if dynamic:
            st.set_dynamic(1e-5)
        st.slide(4 * base, cfg.loading.steps_per_pass)
        tried = in_bases(record, probes, base)
        assert tried[:2] == [(1.0, False, False), (0.5, False, False)]  # cut-backs: full steps
        # a doubling follows a step that passed and was half as long (a cut-back follows
        # a failure; quasi-statically the base step is also tried again on the grid)
        doublings = [(s, ok, pr) for (s0, ok0, _), (s, ok, pr) in zip(tried[1:], tried[2:])
                     if ok0 and s == 2 * s0]
        assert doublings and all(pr != dynamic and not ok for s, ok, pr in doublings), (dynamic, tried)


def test_steps_held_short_by_the_error_control_are_no_crawl(monkeypatch):
    """With ``dynamics.error_tol`` a dynamic step doubles only while its local error, ×8,
    stays below the tolerance (theory §7.8); such steps resolve the motion, so a slide
    that needs a thousand of them per base step is no crawl (400 dynamic steps that
    advance less than one base step would otherwise stop it)."""
    tol = 1e-3
    cfg = cell(GENTLE, **{"dynamics.error_tol": tol}).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.set_dynamic(1e-5)
    base = st.base_step(cfg.loading.steps_per_pass)
    s_star = base / 1024  # the step whose local error is the tolerance (η ∝ step³)
    tried = []

    def advance(self, U, p, sliding, v_fixed=None, probe=False):
        step = abs(U - self.U)
        self.time_error = tol * (step / s_star) ** 3
        ok = self.time_error <= tol * (1 + 1e-9)
        tried.append((step, ok))
        if ok:
            self.U = U
        return SimpleNamespace(converged=ok, reason="" if ok else "local error")

    monkeypatch.setattr(Stepper, "advance", advance)
    st.slide(base, cfg.loading.steps_per_pass)
    assert st.U == pytest.approx(base)
    passed = [s for s, ok in tried if ok]
    assert max(passed) <= s_star * (1 + 1e-9)
    # cut back from the base step to s*, then held there: a doubling to 2 s* is never
    # tried, since 8 η(s*) > tol; the 1024 steps are far more than the crawl window
    assert all(s == pytest.approx(s_star) for s in passed)
    assert len(passed) == 1024 > st.crawl_steps_dynamic


def test_a_step_at_the_minimum_is_kept_whatever_its_local_error():
    """A dynamic step above ``dynamics.error_tol`` is cut back, unless half of it would be
    below ``dynamics.min_step``: then a cut-back could only end the run, so the step is
    kept and counted (``n_time_over_at_min_step``)."""
    import scipy.sparse as sp

    from tribocell.solver import Inertia, SlideLoop

    cfg = cell(GENTLE, **{"dynamics.error_tol": 1e-6}).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.set_dynamic(1e-5)
    base = st.base_step(cfg.loading.steps_per_pass)
    st.loop = SlideLoop(base=base, dU=base)
    m = st.model
    q = np.zeros(m.n)
    out = SimpleNamespace(q=q + 1e-3, ev=SimpleNamespace(K=sp.identity(m.n, format="csr")))
    reasons = {}
    for steps in (1.0, 1.5, 4.0):  # the step in units of the minimum step
        dt = steps * cfg.dynamics.min_step * base / st.velocity
        st._inertia = Inertia(st._mass, m.indices, m.indptr, dt, q, np.zeros(m.n), np.zeros(m.n))
        reasons[steps] = st._time_error_exceeded(out)
        assert st.time_error > 1e-6  # far above the tolerance each time
    assert reasons[1.0] == reasons[1.5] == ""
    assert "dynamics.error_tol" in reasons[4.0]
    t = st.newton.timings
    assert t["n_time_over_at_min_step"] == 2 and t["n_time_rejected"] == 1


def test_step_length_keeps_to_the_grid_and_leaves_no_sliver():
    """theory §7.4: the step ends at the next grid point j·base − s or at the end; it is
    never shorter than the minimum step for want of room, and leaves no sliver shorter
    than that before a grid point or the end."""
    b, m, s = 0.1, 1e-4, 0.03  # base, minimum step, knot offset (µm)
    # clipped to the grid point after a cut-back, and it lands there
    assert step_length(0.03, b, 1.0, b, 0.0, m) == (pytest.approx(0.07), True)
    assert step_length(0.0, 0.25 * b, 1.0, b, 0.0, m) == (pytest.approx(0.25 * b), False)
    # the grid follows the knots' offset: points at j·b − s
    assert step_length(0.0, b, 1.0, b, s, m) == (pytest.approx(b - s), True)
    # a grid point closer ahead than the minimum step is stepped over (the step is dU,
    # to 2b + 0.3 m here, where before it was the 0.3 m left)
    step, on = step_length(2 * b - 0.3 * m, 0.5 * b, 1.0, b, 0.0, m)
    assert step == pytest.approx(0.5 * b) and not on
    # ... and where dU would stop short of the next one by less, it goes on to it
    step, on = step_length(2 * b - 0.3 * m, b, 1.0, b, 0.0, m)
    assert step == pytest.approx(b + 0.3 * m) and on
    step, on = step_length(0.0, b - 0.5 * m, 1.0, b, 0.0, m)
    assert step == pytest.approx(b) and on
    # at the minimum step exactly, no stretch: a sliver of m is a legal step
    assert step_length(0.0, b - 2 * m, 1.0, b, 0.0, m)[0] == pytest.approx(b - 2 * m)
    # never past the end, and no sliver before it
    assert step_length(0.95, b, 1.0, b, 0.0, m)[0] == pytest.approx(0.05)
    assert step_length(1.0 - b - 0.5 * m, b, 1.0, b, 0.0, m)[0] == pytest.approx(b + 0.5 * m)
    # sliding to the left mirrors it
    assert step_length(-0.03, b, -1.0, b, 0.0, m) == (pytest.approx(0.07), True)
    step, on = step_length(-2 * b + 0.3 * m, 0.5 * b, -1.0, b, 0.0, m)
    assert step == pytest.approx(0.5 * b) and not on


def test_a_grid_point_closer_than_the_minimum_step_does_not_end_the_slide(stepper, monkeypatch):
    """A dynamic slide 0.3 minimum steps short of a grid point (after a fallback's
    restart its steps are no whole fractions of the base step), where steps below the
    minimum fail (as a 10⁻⁹-base dynamic step did in study 8e): clipped to the
    sliver, the step failed, its cut-back fell below the minimum and the slide stopped.
    It now steps over the grid point, lands on the next one and slides on."""
    base = stepper.base_step(stepper.cfg.loading.steps_per_pass)
    m = stepper.cfg.dynamics.min_step * base
    tried = scripted(monkeypatch, lambda U: 1.01 * base, shortest=m)
    stepper.U = 2 * base - 0.3 * m
    stepper.slide(4 * base - stepper.U, stepper.cfg.loading.steps_per_pass)
    assert stepper.U == pytest.approx(4 * base, abs=1e-12)
    assert [ok for _, ok in tried] == [True, True]
    assert tried[0][0] == pytest.approx(base + 0.3 * m) and tried[1][0] == pytest.approx(base)


def test_the_sliver_rule_is_what_the_slide_needed(stepper, monkeypatch):
    """The same slide with the grid point clipped to as before (on the grid only within
    10⁻⁹ base) stops: this is the failure the rule removes, not one the script cannot produce."""
    import tribocell.solver as solver

    base = stepper.base_step(stepper.cfg.loading.steps_per_pass)
    m = stepper.cfg.dynamics.min_step * base
    scripted(monkeypatch, lambda U: 1.01 * base, shortest=m)
    plain = solver.step_length
    monkeypatch.setattr(solver, "step_length", lambda U, dU, U_end, b, s, mn: plain(U, dU, U_end, b, s, 1e-9 * b))
    stepper.U = 2 * base - 0.3 * m
    with pytest.raises(SolverFailure, match="step cut below the minimum"):
        stepper.slide(4 * base - stepper.U, stepper.cfg.loading.steps_per_pass)


def test_a_dynamic_step_to_a_target_that_failed_is_retried_as_a_probe(stepper, monkeypatch):
    """Under inertia a step that failed in every attempt is cut in half, and after the
    half that passes the next step aims at the same target again: that retry gets the
    leading attempt only (a probe), and only while the slide has not reached it; a
    nearer failure moves the target (theory §7.4). In a crawl of the homogeneous μ 0.5
    corner 46 % of the time went to one target retried at six lengths (verification §5b)."""
    base = stepper.base_step(stepper.cfg.loading.steps_per_pass)
    probes = []
    record = scripted(monkeypatch, lambda U: 0.5 * base, probes)
    stepper.slide(2 * base, stepper.cfg.loading.steps_per_pass)
    assert stepper.U == pytest.approx(2 * base)
    assert in_bases(record, probes, base) == [
        (1.0, False, False), (0.5, True, False), (0.5, True, True),  # to 1 base, retried
        (1.0, False, False), (0.5, True, False), (0.5, True, True)]  # a new target: 2 base
    assert stepper.loop.wall is None
    probes.clear()
    record = scripted(monkeypatch, lambda U: 0.25 * base, probes)
    stepper.slide(base, stepper.cfg.loading.steps_per_pass)
    tried = in_bases(record, probes, base)
    # 1 base fails, then 0.5: the nearer target is the one retried
    assert tried[:4] == [(1.0, False, False), (0.5, False, False), (0.25, True, False), (0.25, True, True)]
    # the retried target (0.5 base) is reached: the doubled step to 1 base is tried in
    # full again, and its own retry is a probe
    assert tried[4:7] == [(0.5, False, False), (0.25, True, False), (0.25, True, True)]


def test_a_quasi_static_slide_keeps_its_retries_in_full(monkeypatch):
    """Quasi-statically the rule of the dynamic retries does not act: after a cut-back
    the half step to the failed target tries every predictor (what passes there is the
    grid reset's concern)."""
    cfg = cell(GENTLE).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    base = st.base_step(cfg.loading.steps_per_pass)
    probes = []
    record = scripted(monkeypatch, lambda U: 0.25 * base, probes)
    st.slide(base, cfg.loading.steps_per_pass)
    tried = in_bases(record, probes, base)
    assert not st.dynamic and st.loop.wall is None
    assert tried[:4] == [(1.0, False, False), (0.5, False, False), (0.25, True, False), (0.25, True, False)]

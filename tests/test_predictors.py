"""The transported sliding predictor (theory §7.6 eq. 7.3)."""

import numpy as np
import pytest

from tests.conftest import GENTLE, cell
from tribocell.model import Model
from tribocell.solver import Stepper


def test_transported_predictor_is_close_to_the_next_steady_state():
    """In steady sliding of a unilateral cell the carried-along state nearly solves the step.

    The deformed master is stationary in the slave's frame, so u(X) shifted by ΔU is the
    next solution up to the projection error; the rigid shift is off by the whole
    indentation pattern moving with the material.
    """
    # 16 master elements, 7 steps per pass: each step shifts by a fraction of an element
    cfg = cell(GENTLE, loading__steps_per_pass=7).resolve()
    model = Model(cfg, top="rigid")
    st = Stepper(model, cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    st.slide(cfg.cell.width, cfg.loading.steps_per_pass)  # past the transient
    dU = cfg.cell.width / cfg.loading.steps_per_pass
    q_t, (lam_t, _) = st._transported(dU)
    q_r = st._rigid_shift(dU=dU)
    out = st.advance(st.U + dU, st.p, True)
    assert out.converged
    err_t = np.max(np.abs(q_t - st.q))
    err_r = np.max(np.abs(q_r - st.q))
    assert err_t < 0.01 * err_r, (err_t, err_r)
    # and the carried-along multipliers are where the contact pressure is now
    lam = st.cs.lam_bar
    assert np.max(np.abs(lam_t - lam)) < 0.01 * np.max(lam)


def test_correction_limit_changes_the_path_not_the_solution():
    """Limiting the Newton corrections (theory eq. 7.1b) leaves every converged step as it is.

    With a limit of 2 % of an element almost every first update of a sliding step is
    shortened (counted), yet the friction signal at the same slides agrees with the
    unlimited solver to the solver tolerance.
    """
    from tribocell.simulate import simulate

    base = cell(GENTLE, loading__passes=0.5, solver__max_correction=0.0)
    free = simulate(base)
    tight = simulate(cell(GENTLE, loading__passes=0.5, solver__max_correction=0.02))
    assert free.converged and tight.converged
    assert tight.timings.get("n_limited", 0) >= 4
    assert "n_limited" not in free.timings
    U_f, U_t = free.steps["slide"], tight.steps["slide"]
    common = np.intersect1d(np.round(U_f, 12), np.round(U_t, 12))
    assert len(common) >= 4
    i_f = np.searchsorted(np.round(U_f, 12), common)
    i_t = np.searchsorted(np.round(U_t, 12), common)
    np.testing.assert_allclose(tight.steps["mfc"][i_t], free.steps["mfc"][i_f], atol=1e-6)
    np.testing.assert_allclose(tight.steps["normal_disp"][i_t], free.steps["normal_disp"][i_f], rtol=1e-6)


def test_levenberg_marquardt_shift_changes_the_path_not_the_solution():
    """The shift τ = c p̄ r of the sliding steps (theory eq. 7.1c) vanishes at the solution.

    A strong shift (c = 30) changes how Newton gets there (other iteration counts), not
    where: the friction signal at the same slides agrees with plain Newton to the solver
    tolerance.
    """
    from tribocell.simulate import simulate

    plain = simulate(cell(GENTLE, loading__passes=0.5, solver__damping=0.0))
    shifted = simulate(cell(GENTLE, loading__passes=0.5, solver__damping=30.0))
    assert plain.converged and shifted.converged
    U_p, U_s = np.round(plain.steps["slide"], 12), np.round(shifted.steps["slide"], 12)
    common = np.intersect1d(U_p[plain.sliding], U_s[shifted.sliding])
    assert len(common) >= 4
    i_p, i_s = np.searchsorted(U_p, common), np.searchsorted(U_s, common)
    its_p = plain.steps["newton_iterations"][i_p]
    its_s = shifted.steps["newton_iterations"][i_s]
    assert np.any(its_p != its_s)  # the shift acted on the iterations
    np.testing.assert_allclose(shifted.steps["mfc"][i_s], plain.steps["mfc"][i_p], atol=1e-6)
    np.testing.assert_allclose(shifted.steps["normal_disp"][i_s], plain.steps["normal_disp"][i_p], rtol=1e-6)


def test_sliding_steps_are_whole_master_elements_and_return_to_that_grid():
    """Eq. 7.2b: the base step is the longest whole number of master elements (or whole
    fraction of one) not longer than W / steps_per_pass; a cut-back halves the step, and
    the steps after it land on the grid U = j·ΔU₀ again, in either direction."""
    from types import SimpleNamespace

    cfg = cell(GENTLE).resolve()  # master 16 elements across
    st = Stepper(Model(cfg, top="rigid"), cfg)
    h = cfg.cell.width / 16
    for n, expected in ((4, 4 * h), (5, 3 * h), (8, 2 * h), (16, h), (17, h / 2), (40, h / 3)):
        assert st.base_step(n) == pytest.approx(expected, rel=1e-14), n
    base = 2 * h
    for sgn in (1.0, -1.0):
        tried, failed = [], []

        def advance(U, p, sliding, probe=False):
            tried.append(abs(U) / base)
            if np.isclose(tried[-1], 4.0) and not failed:  # the first try at 4 fails
                failed.append(U)
                return SimpleNamespace(converged=False, reason="provoked")
            st.U = U
            return SimpleNamespace(converged=True, reason="")

        st.U = sgn * 0.3 * base  # start off the grid
        st.advance = advance
        st.slide(sgn * 5 * base, 8)
        # to the grid, along it, the failed step halved, back on the grid, the clipped end
        np.testing.assert_allclose(tried, [1, 2, 3, 4, 3.5, 4, 5, 5.3], rtol=1e-12)


def test_the_predictor_that_solved_the_last_sliding_step_is_tried_first():
    """Theory §7.6: after the first sliding step, the kind of candidate that solved the
    previous sliding step is tried first — so through the stick phase a step no longer
    starts with a transported attempt that is bound to fail, while in slip it still does.

    Each attempt is marked as transported or not by the correction limit (eq. 7.1b), which
    only the transported candidate gets. With the exact Coulomb law: with the rounded
    corner (``solver.slip_smoothing``) the transported state solves the stick steps too.
    """
    cfg = cell(GENTLE, loading__passes=1.0, **{"solver.slip_smoothing": 0.0}).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    calls = []  # per sliding step tried: [(transported, converged), ...] in the order tried
    attempt, advance = st._attempt, st.advance

    def logged_attempt(*a, **k):
        out, cs = attempt(*a, **k)
        calls[-1].append((st.newton.max_correction is not None, out.converged))
        return out, cs

    def logged_advance(U, p, sliding, v_fixed=None, probe=False):
        calls.append([])
        return advance(U, p, sliding, v_fixed, probe)

    st._attempt, st.advance = logged_attempt, logged_advance
    st.slide(cfg.cell.width, cfg.loading.steps_per_pass)
    lead, checked = None, {True: 0, False: 0}
    for tried in calls:
        if lead is not None:
            assert tried[0][0] == lead, calls
            checked[lead] += 1
        if tried[-1][1]:
            lead = tried[-1][0]
    # the slide goes through both: sticking steps led by a stick predictor, slipping
    # steps led by the transported state
    assert checked[True] >= 3 and checked[False] >= 3, checked
    assert calls[-1] == [(True, True)]  # steady slip: solved by the transported state at once

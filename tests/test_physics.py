"""Physical facts of SPEC §6 that hold without particles, on small cells.

Each test runs the real solver (approach, pressure ramp, sliding) end to end.
"""

import numpy as np
import pytest

from conftest import FLAT, GENTLE, cell
from tribocell.signal import steady_mask, summarize
from tribocell.simulate import simulate


def _steady(r):
    s = r.steps
    return steady_mask(s["t_over_T"], r.sliding, r.config.loading.passes)


@pytest.fixture(scope="module")
def gentle():
    return simulate(cell(GENTLE))


@pytest.mark.parametrize("projection", ["vertical", "normal"])
def test_flat_on_flat_gives_mfc_equal_mu(projection):
    r = simulate(cell(FLAT, **{"interface.mu": 0.2, "solver.projection": projection}))
    assert r.converged, r.status
    mfc = r.steps["mfc"][_steady(r)]
    assert len(mfc) >= 3
    assert np.allclose(mfc, 0.2, atol=1e-8)


def test_a_traction_top_slides_from_its_re_equilibrated_ramp_and_gives_mfc_equal_mu():
    """``loading.top = "traction"``: the ramp runs with the rigid plate, then the model
    switches to the traction top and re-solves the load (``Stepper.equilibrate``) before
    it slides; flat on flat that is still MFC = μ."""
    r = simulate(cell(FLAT, **{"interface.mu": 0.2, "loading.top": "traction"}))
    assert r.converged, r.status
    mfc = r.steps["mfc"][_steady(r)]
    assert len(mfc) >= 3
    assert np.allclose(mfc, 0.2, atol=1e-8)


@pytest.mark.parametrize("projection", ["vertical", "normal"])
def test_frictionless_unilateral_gives_zero_mfc(projection):
    # 7 steps per pass: the slide is not a multiple of the element size, so this is
    # translation invariance up to discretization, not by coincidence of the mesh
    r = simulate(cell(GENTLE, **{"interface.mu": 0.0, "loading.steps_per_pass": 7, "solver.projection": projection}))
    assert r.converged, r.status
    assert np.max(np.abs(r.steps["mfc"][r.sliding])) < 1e-4


def test_frictionless_bilateral_has_zero_period_mean():
    r = simulate(cell(GENTLE, **{"interface.mu": 0.0, "master.texture.rms": 0.4,
                                 "loading.passes": 2.0, "loading.steps_per_pass": 12}))
    assert r.converged, r.status
    s = summarize(r)  # steady window = the second pass: exactly one period
    assert s["p2p"] > 0.05  # it does oscillate...
    assert abs(s["afc"]) < 0.02 * s["p2p"]  # ...about zero


def test_unilateral_signal_is_steady_and_above_mu(gentle):
    """Homogeneous master on a unilateral texture: translation invariance makes the
    steady MFC constant; finite deformation lifts it above μ."""
    assert gentle.converged, gentle.status
    s = summarize(gentle)
    assert s["p2p"] < 1e-6
    assert 0.1 < s["afc"] < 0.12


def test_small_deformation_limit_afc_tends_to_mu(gentle):
    mu = 0.1
    low = summarize(simulate(cell(GENTLE, **{"loading.pressure": 0.05})))["afc"]
    high = summarize(gentle)["afc"]
    assert abs(low - mu) < 0.1 * abs(high - mu)
    assert abs(low - mu) < 1e-3


def test_work_balance_macroscopic_work_equals_interface_dissipation(gentle):
    s = gentle.steps
    m = _steady(gentle)
    idx = np.flatnonzero(m)
    U, fx = s["slide"][idx], s["fx"][idx]
    work = np.trapezoid(fx, U) if hasattr(np, "trapezoid") else np.trapz(fx, U)
    dissipated = np.sum(s["dissipation"][idx[1:]])
    assert work > 0
    # the discrete dissipation Σ m t s uses the end-of-step metric κ: first order in
    # the step (W/8 here); measured 0.11 % at this step
    assert dissipated == pytest.approx(work, rel=5e-3)


def test_sliding_left_mirrors_sliding_right(gentle):
    left = simulate(cell(GENTLE, **{"loading.direction": -1}))
    assert left.converged, left.status
    a, b = gentle.steps["mfc"][gentle.sliding], left.steps["mfc"][left.sliding]
    assert len(a) == len(b)
    assert np.allclose(a, b, atol=1e-7)
    assert np.allclose(left.steps["slide"][left.sliding], -gentle.steps["slide"][gentle.sliding])


def test_penalty_change_leaves_afc_unchanged(gentle):
    other = simulate(cell(GENTLE, **{"solver.penalty": 300.0, "solver.penalty_tangent": 300.0}))
    assert other.converged, other.status
    assert summarize(other)["afc"] == pytest.approx(summarize(gentle)["afc"], rel=1e-5)


def test_the_penalty_on_the_vertical_gap_gives_the_same_afc():
    """Theory eq. 5.4b: with the vertical projection, ε_N scaled per node by cos²θ (the
    default) or not changes the penalty, not the augmented Lagrangian's solution."""
    scaled = simulate(cell(GENTLE, **{"solver.projection": "vertical"}))
    plain = simulate(cell(GENTLE, **{"solver.projection": "vertical", "solver.penalty_gap": "vertical"}))
    assert scaled.converged and plain.converged, (scaled.status, plain.status)
    assert summarize(plain)["afc"] == pytest.approx(summarize(scaled)["afc"], rel=1e-5)


#: the two projections' AFC on the gentle cell: measured 1.7e-5 apart (session 17)
REL_PROJECTION = 1e-4


def test_the_vertical_projection_gives_the_same_afc(gentle):
    """Theory §5.9: the normal gap and the vertical one vanish together, so the two
    projections (the closest point, the default, and straight down) differ only in how
    the mortar constraints weigh the gap between the contact points."""
    vertical = simulate(cell(GENTLE, **{"solver.projection": "vertical"}))
    assert vertical.converged, vertical.status
    assert summarize(vertical)["afc"] == pytest.approx(summarize(gentle)["afc"], rel=REL_PROJECTION)


def test_rounding_the_stick_slip_corner_leaves_afc_unchanged(gentle):
    """Theory eq. 5.5b: the rounded corner changes a converged state only at nodes
    within δ of the Coulomb limit that do not yet slip. The gentle cell's AFC with the
    exact law (δ = 0, states held), with the default δ = 1e-3 and with δ = 3e-2 agree
    (measured: to all 12 printed digits)."""
    exact = simulate(cell(GENTLE, **{"solver.slip_smoothing": 0.0}))
    wide = simulate(cell(GENTLE, **{"solver.slip_smoothing": 3e-2}))
    assert exact.converged and wide.converged
    ref = summarize(exact)["afc"]
    assert summarize(gentle)["afc"] == pytest.approx(ref, rel=1e-9)
    assert summarize(wide)["afc"] == pytest.approx(ref, rel=1e-9)


def test_afc_converges_under_master_mesh_refinement(gentle):
    """SPEC §6: AFC converges under mesh refinement. The master mesh halved twice around
    the CI mesh [8, 16] (slave and time steps fixed; the whole-element sliding steps are
    W/8 on all three): with degree-2 splines the change shrinks like h³ (measured
    4.75e-5 then 5.7e-6, ratio 0.12), so a ratio below 1/4 asks for at least second order."""
    afc = [summarize(simulate(cell(GENTLE, **{"master.elements": [4, 8]})))["afc"],
           summarize(gentle)["afc"]]
    fine = simulate(cell(GENTLE, **{"master.elements": [16, 32]}))
    assert fine.converged, fine.status
    afc.append(summarize(fine)["afc"])
    d1, d2 = abs(afc[1] - afc[0]), abs(afc[2] - afc[1])
    assert d1 > 0  # the coarse mesh does differ
    assert d2 < 0.25 * d1
    assert d2 < 1e-4 * afc[2]


def test_afc_and_p2p_converge_under_step_refinement():
    """SPEC §6: AFC and P2P converge under step refinement. The bilateral gentle cell
    (its MFC oscillates, so the steps sample a signal that varies) over two passes at 8,
    16 and 32 steps per pass, i.e. sliding steps of 2, 1 and ½ master elements. The
    trapezoidal AFC has a sampling error O(h²), so its change should shrink at least
    fourfold per halving (measured: 1.6e-5, then 9e-7); P2P's extremes are refined by
    eq. 8.2, but the stick–slip path is integrated in steps too, so it is asked to
    converge at least linearly (measured: 4.0e-5, then 1.4e-5)."""
    runs = [simulate(cell(GENTLE, **{"master.texture.rms": 0.04, "loading.passes": 2.0,
                                     "loading.steps_per_pass": n})) for n in (8, 16, 32)]
    assert all(r.converged for r in runs), [r.status for r in runs]
    assert [r.n_steps for r in runs] == sorted({r.n_steps for r in runs})  # the steps do get finer
    s = [summarize(r) for r in runs]
    # the last change, relative: measured 9e-6 (AFC) and 1.3e-3 (P2P)
    for key, ratio, rel in (("afc", 0.25, 1e-4), ("p2p", 0.5, 3e-3)):
        v = [x[key] for x in s]
        d1, d2 = abs(v[1] - v[0]), abs(v[2] - v[1])
        assert d1 > 0, key
        assert d2 < ratio * d1, (key, v)
        assert d2 < rel * abs(v[2]), (key, v)


@pytest.mark.parametrize("damping", [None, 1.0])
def test_newton_converges_quadratically(damping):
    """A sliding step solved to round-off: the order estimated from the last three
    residuals above round-off is about 2 (or better), also with the Levenberg–Marquardt
    shift of the sliding steps (theory eq. 7.1c), which vanishes with the residual."""
    from tribocell.model import Model
    from tribocell.solver import Stepper

    cfg = cell(GENTLE).resolve()
    st = Stepper(Model(cfg), cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    st.newton.tol = 1e-13
    st.newton.damping = None if damping is None else damping * cfg.loading.pressure
    out = st.newton.solve(st.q.copy(), st.U + 0.002, st.p, st.cs.copy())
    r = [x for x in out.residuals if x > 1e-13]  # round-off floor ≈ 2e-14
    assert len(r) >= 3, out.residuals
    order = np.log(r[-1] / r[-2]) / np.log(r[-2] / r[-3])
    assert order > 1.7, out.residuals


def test_converged_newton_solves_satisfy_the_free_contact_states(monkeypatch):
    """A Newton solve that held its contact states (theory §7.2) reports itself confirmed
    only if the residual with the states its solution gives is below the tolerance.

    Through the approach and pressure ramp of the gentle cell, where states are held
    often, every converged solve is re-evaluated with free states at its solution. The
    ones it returns as unconfirmed (held solutions the free states rejected, after
    ``max_newton`` iterations) must be the ones the free states do reject.
    """
    from tribocell.model import Model
    from tribocell.solver import Newton, Stepper

    cfg = cell(GENTLE, **{"solver.slip_smoothing": 0.0}).resolve()  # the exact law: states are held
    st = Stepper(Model(cfg), cfg)
    confirmed, unconfirmed = [], []
    solve = Newton.solve

    def checking(self, q0, U, p, cs, v_fixed=False):
        out = solve(self, q0, U, p, cs, v_fixed)
        if out.converged:
            assert cs.frozen is None
            _, r = self._evaluate(out.q, U, p, cs.copy(), v_fixed)
            (confirmed if out.consistent else unconfirmed).append(r / self.tol)
        return out

    monkeypatch.setattr(Newton, "solve", checking)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    assert len(confirmed) >= 10
    assert max(confirmed) <= 1.0, max(confirmed)
    assert all(r > 1.0 for r in unconfirmed)
    assert st.newton.timings.get("n_released", 0) >= 5  # states were held on the way

"""Consistent linearization: contact and full-model tangents against central
finite differences of the residual (docs/theory.md §5.6–5.7, §4)."""

import numpy as np
import pytest

from conftest import GENTLE, cell, contact_fd_tangent, model_fd_tangent
from tribocell.contact import Contact
from tribocell.geometry import BodyMap, build_mesh
from tribocell.model import Model
from tribocell.solver import Stepper
from tribocell.texture import FourierProfile


def _contact_pair(mu, smoothing=0.0, penalty_gap="vertical", projection="vertical"):
    W = 1.0
    hs = FourierProfile.sinusoid(0.3, W, True)
    hm = FourierProfile.sinusoid(0.04, W, False)
    slave = build_mesh(BodyMap(W, 0.6, hs, True), (4, 3), 2, 4)
    master = build_mesh(BodyMap(W, 0.6, hm, False, offset=hs.extremes()[1] - hm.extremes()[0]), (6, 9), 2, 3)
    n_s = 2 * slave.n_cp
    return (Contact(master, slave, n_s, 0, 4, mu, 50.0, 30.0, smoothing, penalty_gap, projection),
            n_s, n_s + 2 * master.n_cp)


@pytest.mark.parametrize("case", ["slip", "stick", "band", "normal", "closest-slip", "closest-stick"])
def test_contact_tangent_matches_finite_differences(case):
    """``band``: a stick–slip corner rounded so widely (δ = 0.5, theory eq. 5.5b) that the
    active nodes lie in the band, where the law blends stick and slip. ``normal``: slip,
    with ε_N scaled per node (theory eq. 5.4b) by the factors of the undeformed slave.
    ``closest-*``: the closest-point projection and the normal gap (theory §5.9)."""
    closest = case.startswith("closest")
    ct, n_s, n = _contact_pair(0.3, 0.5 if case == "band" else 0.0, "normal" if case == "normal" else "vertical",
                               "normal" if closest else "vertical")
    if closest:
        case = case.split("-")[1]
    rng = np.random.default_rng(1)
    u = 0.01 * rng.standard_normal(n)
    u[n_s::2] += 0.13  # slid by a fraction of a period
    st = ct.initial_state()
    if case == "normal":
        assert st.eps_scale.min() < 0.5 < st.eps_scale.max()  # the flanks' factors differ
    else:
        assert st.eps_scale is None
    st.lam_bar[:] = 0.1 * rng.random(ct.n_A)
    if case in ("slip", "band", "normal"):
        u[n_s + 1 :: 2] -= 0.05 if case == "slip" else 0.2
        st.t_bar[:] = 0.02 * rng.standard_normal(ct.n_A)
        st.zeta_n[:] = st.zeta + 0.02
    else:
        u[n_s + 1 :: 2] -= 0.25
        st.t_bar[:] = 2e-4 * rng.standard_normal(ct.n_A)
        st.zeta_n[:] = st.zeta + 1e-4 * rng.standard_normal(len(st.zeta))
    ev = ct.evaluate(u, st.copy())
    assert ev.active.any()
    d = ev.grads["dt_dtr"]
    if case in ("slip", "normal"):
        assert (ev.active & ~ev.stick).any()
    elif case == "stick":
        assert ev.stick.any()
    else:
        assert np.sum((d > 0.05) & (d < 0.95)) >= 2, d
    J = contact_fd_tangent(ct, u, st)
    assert np.max(np.abs(J - ev.K)) <= 1e-6 * np.max(np.abs(ev.K))


def _sliding_step():
    """A small gentle cell after its pressure ramp, and the rigidly slid state of its
    first sliding step: (cfg, model, stepper, U, q)."""
    cfg = cell(GENTLE, **{"slave.elements": [2, 3], "master.elements": [4, 6]}).resolve()
    model = Model(cfg)
    st = Stepper(model, cfg)
    st.approach()
    st.ramp(2)
    return cfg, model, st, st.U + 0.005, st._rigid_shift(dU=0.005)


def test_model_tangent_matches_finite_differences():
    """Bulk + contact + rigid plate, after the pressure ramp, in a sliding step."""
    cfg, model, st, U, q = _sliding_step()
    ev = model.evaluate(q, U, st.p, st.cs.copy())
    assert ev.contact.active.sum() >= 2
    K = ev.K.toarray()
    J = model_fd_tangent(model, q, U, st)
    assert np.max(np.abs(J - K)) <= 1e-6 * np.max(np.abs(K))


def test_a_reused_bulk_evaluation_equals_a_fresh_one():
    """Model.evaluate reuses the bulk when u repeats (theory §4): with new multipliers
    and after the caller has changed the returned arrays (as V control does), the
    evaluation at the same point must equal that of a fresh model, bit for bit."""
    cfg, model, st, U, q = _sliding_step()
    cs = st.cs.copy()  # each evaluation gets a copy: the projection updates ζ in place
    first = model.evaluate(q, U, st.p, cs.copy())
    first.K.data[:] = 0.0  # the caller owns what it got
    first.R[:] = 0.0
    cs.lam_bar[:] *= 1.5  # the next augmentation: same point, other multipliers
    cs.t_bar[:] += 1e-3
    n0 = model.timings["n_bulk_reused"]
    again = model.evaluate(q, U, st.p, cs.copy())
    residual_only = model.evaluate(q, U, st.p, cs.copy(), want_matrix=False)
    assert model.timings["n_bulk_reused"] == n0 + 2
    fresh = Model(cfg).evaluate(q, U, st.p, cs.copy())
    assert np.abs(fresh.R).max() > 0 and fresh.contact.active.any()
    np.testing.assert_array_equal(again.R, fresh.R)
    np.testing.assert_array_equal(again.K.data, fresh.K.data)
    np.testing.assert_array_equal(residual_only.R, Model(cfg).evaluate(q, U, st.p, cs.copy(), want_matrix=False).R)
    assert (again.energy, again.fx, again.fy) == (fresh.energy, fresh.fx, fresh.fy)
    # a residual-only evaluation does not serve a later one that wants the tangent
    q2 = q + 1e-4
    model.evaluate(q2, U, st.p, cs.copy(), want_matrix=False)
    n1 = model.timings["n_bulk_reused"]
    with_K = model.evaluate(q2, U, st.p, cs.copy())
    assert model.timings["n_bulk_reused"] == n1
    np.testing.assert_array_equal(with_K.K.data, Model(cfg).evaluate(q2, U, st.p, cs.copy()).K.data)


def test_rounded_friction_law_is_c1_bounded_and_exact_outside_its_band():
    """Theory eq. 5.5b: t = limit · sign · H(|t_tr|/limit), H rounded over [1 − δ, 1 + δ]."""
    from tribocell.contact import friction_law

    delta = 0.1
    limit = np.full(4001, 2.0)
    t_tr = np.linspace(-3 * 2.0, 3 * 2.0, 4001)
    active = np.ones(t_tr.size, bool)
    exact, stick0, _, _ = friction_law(t_tr, limit, active, 0.0)
    np.testing.assert_array_equal(exact, np.clip(t_tr, -2.0, 2.0))
    np.testing.assert_array_equal(stick0, np.abs(t_tr) <= 2.0)
    t, stick, d_tr, d_lim = friction_law(t_tr, limit, active, delta)
    y = np.abs(t_tr) / 2.0
    out = (y <= 1 - delta) | (y >= 1 + delta)
    np.testing.assert_array_equal(t[out], exact[out])  # bit for bit outside the band
    assert np.all(np.abs(t) <= limit) and np.all(np.diff(t) >= 0)  # within the cone, monotone
    corner = friction_law(np.array([2.0]), np.array([2.0]), active[:1], delta)[0]
    assert corner[0] == pytest.approx(2.0 * (1 - delta / 4), rel=1e-14)  # the largest change, at y = 1
    assert np.max(np.abs(t - exact)) <= 2.0 * delta / 4
    np.testing.assert_array_equal(stick, y <= 1 - delta)
    # the derivatives against central differences, across the band's edges too
    h = 1e-7
    for k in np.flatnonzero(np.abs(y - 1) < 1.5 * delta):
        tp = friction_law(t_tr[k : k + 1] + h, limit[k : k + 1], active[:1], delta)[0]
        tm = friction_law(t_tr[k : k + 1] - h, limit[k : k + 1], active[:1], delta)[0]
        assert abs((tp - tm)[0] / (2 * h) - d_tr[k]) < 1e-6
        lp = friction_law(t_tr[k : k + 1], limit[k : k + 1] + h, active[:1], delta)[0]
        lm = friction_law(t_tr[k : k + 1], limit[k : k + 1] - h, active[:1], delta)[0]
        assert abs((lp - lm)[0] / (2 * h) - d_lim[k]) < 1e-6
    # C¹: no jump of the slope at the band's edges
    assert np.max(np.abs(np.diff(d_tr))) < 0.02
    # inactive nodes and a zero limit (μ = 0) carry no traction
    t0 = friction_law(t_tr, limit, ~active, delta)[0]
    tz = friction_law(t_tr, 0 * limit, active, delta)[0]
    assert not np.any(t0) and not np.any(tz)


@pytest.mark.parametrize("case", ["slip", "stick"])
def test_contact_tangent_with_a_reach_matches_finite_differences(case):
    """``solver.contact_reach`` (theory eq. 5.12): with g_r set so that some points of
    active nodes lie in the band g_r < g < 2 g_r, where their share falls, and some
    beyond it, the closest-point contact's tangent still matches finite differences."""
    ct, n_s, n = _contact_pair(0.3, 0.0, "vertical", "normal")
    rng = np.random.default_rng(3)
    u = 0.01 * rng.standard_normal(n)
    u[n_s::2] += 0.13
    u[n_s + 1 :: 2] -= 0.05 if case == "slip" else 0.25
    st = ct.initial_state()
    st.lam_bar[:] = 0.1 * rng.random(ct.n_A)
    if case == "slip":
        st.t_bar[:] = 0.02 * rng.standard_normal(ct.n_A)
        st.zeta_n[:] = st.zeta + 0.02
    else:
        st.t_bar[:] = 2e-4 * rng.standard_normal(ct.n_A)
        st.zeta_n[:] = st.zeta + 1e-4 * rng.standard_normal(len(st.zeta))
    ev0 = ct.evaluate(u, st.copy(), False)
    g = ev0.point_gap
    ct.reach_gap = 0.4 * np.max(g[ev0.active[ct.im].any(axis=1)])  # the farthest beyond 2 g_r
    ev = ct.evaluate(u, st.copy())
    near_active = ev.active[ct.im].any(axis=1)
    band = (g > ct.reach_gap) & (g < 2 * ct.reach_gap)
    assert (band & near_active).sum() >= 2 and (near_active & (g >= 2 * ct.reach_gap)).any()
    if case == "slip":
        assert (ev.active & ~ev.stick).any()
    else:
        assert ev.stick.any()
    J = contact_fd_tangent(ct, u, st)
    assert np.max(np.abs(J - ev.K)) <= 1e-6 * np.max(np.abs(ev.K))

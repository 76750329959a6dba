"""Vertical projection onto a deformed slave surface that folds over (theory §5.1).

A stiff slave asperity dragged hard enough leans over, and its lee flank overhangs
(c'_x < 0 there) while the master has separated from it. The projection then takes the
topmost root, the surface seen from above; a fold under an open gap leaves the contact
forces as they are.
"""

from types import SimpleNamespace

import numpy as np

from conftest import contact_fd_tangent
from tribocell.contact import Contact
from tribocell.geometry import BodyMap, build_mesh
from tribocell.texture import FourierProfile

W = 1.0


def _pair():
    hs = FourierProfile.sinusoid(0.3, W, True)
    hm = FourierProfile.sinusoid(0.0, W, False)
    slave = build_mesh(BodyMap(W, 0.6, hs, True), (4, 12), 2, 4)
    master = build_mesh(BodyMap(W, 0.6, hm, False, offset=hs.extremes()[1] - hm.extremes()[0]), (6, 18), 2, 3)
    n_s = 2 * slave.n_cp
    return Contact(master, slave, n_s, 0, 4, 0.3, 50.0, 30.0), n_s, n_s + 2 * master.n_cp


def _fold_field(ct, amplitude, centre=0.0):
    """Slave surface x-displacements (per surface control point) ≈ −A sin(2πζ) e^{−(d/0.12)²},
    d the periodic distance to the valley at ζ = 0: a fold there when A is large enough,
    and the slave's surface over |d| > 0.3 (around its peak) exactly as it was."""
    s = np.linspace(0.0, 1.0, 400, endpoint=False)
    d = (s - centre + 0.5) % 1.0 - 0.5
    target = -amplitude * np.sin(2 * np.pi * d) * np.exp(-((d / 0.12) ** 2))
    B = ct.slave.bx.dense(s)
    # only the control points whose support lies within |d| < 0.3: the peak stays exactly
    local = np.array([np.all(np.abs(d[B[:, b] != 0]) < 0.3) for b in range(B.shape[1])])
    x = np.zeros(B.shape[1])
    x[local] = np.linalg.lstsq(B[:, local], target, rcond=None)[0]
    return x


def _state(amplitude, press=0.05, centre=0.0):
    ct, n_s, n = _pair()
    u = np.zeros(n)
    u[n_s + 1 :: 2] -= press  # the master pressed onto the slave's peak
    ss = ct.slave.surface_row
    u[2 * ss] = _fold_field(ct, amplitude, centre)
    return ct, u


def _slave_min_slope(ct, u, n=20000):
    _, us = ct._surface_dofs(u)
    (_, c1), _, _ = ct._slave_curve(np.arange(n) / n, us, upto=1)
    return c1[:, 0].min()


def _brute_topmost_gap(ct, u, a):
    """Vertical gap to the highest crossing of the densely sampled slave curve."""
    _, us = ct._surface_dofs(u)
    z = np.linspace(-1.0, 2.0, 300001)
    (c,), _, _ = ct._slave_curve(z, us, upto=0)
    gaps = []
    for ax, ay in a:
        xr = ax - np.floor(ax / W) * W
        f = c[:, 0] - xr
        j = np.nonzero((f[:-1] < 0) & (f[1:] >= 0))[0]
        t = -f[j] / (f[j + 1] - f[j])
        gaps.append(ay - np.max(c[j, 1] + t * (c[j + 1, 1] - c[j, 1])))
    return np.array(gaps)


def test_projection_over_a_fold_takes_the_topmost_root():
    ct, u = _state(0.2)
    assert _slave_min_slope(ct, u) < -0.05  # the slave surface overhangs near its valley
    st = ct.initial_state()
    ev = ct.evaluate(u, st)
    a, _, us = ct.project(u, st)
    (c, c1), _, _ = ct._slave_curve(st.zeta, us, upto=1)
    assert np.max(np.abs(c[:, 0] - a[:, 0])) < 1e-11
    assert np.all(c1[:, 0] > 0)  # the visible side
    g = a[:, 1] - c[:, 1]
    over = np.abs(((a[:, 0] + 0.5 * W) % W) - 0.5 * W) < 0.15  # the points over the valley
    assert over.sum() >= 8
    np.testing.assert_allclose(g[over], _brute_topmost_gap(ct, u, a[over]), atol=1e-7)
    assert ev.active.any() and np.all(g[over] > 0.5)


def test_a_fold_under_an_open_gap_leaves_the_contact_forces_unchanged():
    """The fold is local to the valley: the peak, where the master presses, is the same."""
    ct, u_fold = _state(0.2)
    _, u_flat = _state(0.0)
    assert _slave_min_slope(ct, u_flat) > 0.5
    ev_fold = ct.evaluate(u_fold, ct.initial_state())
    ev_flat = ct.evaluate(u_flat, ct.initial_state())
    assert ev_flat.active.sum() >= 2
    np.testing.assert_array_equal(ev_fold.active, ev_flat.active)
    scale = np.max(np.abs(ev_flat.f))
    assert np.max(np.abs(ev_fold.f - ev_flat.f)) <= 1e-10 * scale


def test_the_topmost_root_search_agrees_with_newton_on_a_graph():
    ct, u = _state(0.03)
    assert _slave_min_slope(ct, u) > 0.1  # still a graph
    st = ct.initial_state()
    a, _, us = ct.project(u, st)  # Newton
    z_search = ct._topmost(a[:, 0], us, ct._sampled_curve(us, force=True), 1e-13)
    assert np.max(np.abs(z_search - st.zeta)) < 1e-11


def test_contact_tangent_with_a_folded_slave_matches_finite_differences():
    ct, u = _state(0.2, press=0.02)
    st = ct.initial_state()
    st.lam_bar[:] = 0.05
    st.zeta_n[:] = st.zeta - 0.01
    ev = ct.evaluate(u, st.copy())
    assert ev.active.any()
    J = contact_fd_tangent(ct, u, st)
    assert np.isfinite(ev.K).all()
    assert np.max(np.abs(J - ev.K)) <= 1e-6 * np.max(np.abs(ev.K))


def test_overhangs_gives_the_x_range_of_the_fold():
    ct, u = _state(0.2)
    (lo, hi), = ct.overhangs(u)
    _, us = ct._surface_dofs(u)
    z = np.linspace(-0.5, 0.5, 200001)
    (c, c1), _, _ = ct._slave_curve(z, us, upto=1)
    fold = c1[:, 0] <= 0
    lo_ref, hi_ref = c[fold, 0].min() % W, c[fold, 0].max() % W
    h = 1.0 / (ct.fold_samples * ct.slave.bx.n_elements)  # the samples' spacing in ζ
    assert abs(lo - lo_ref) < h and abs(hi % W - hi_ref) < h and hi > lo
    _, u_flat = _state(0.03)
    assert ct.overhangs(u_flat) == []


def _leaned_state(amplitude=0.2, press=0.05):
    """The slave's peak (ζ = 0.5) pushed right by ≈ A e^{−(d/0.1)²}: its right flank
    overhangs, as a dragged asperity's lee flank does, under the pressed master."""
    ct, n_s, n = _pair()
    u = np.zeros(n)
    u[n_s + 1 :: 2] -= press
    s = np.linspace(0.0, 1.0, 400, endpoint=False)
    d = s - 0.5
    B = ct.slave.bx.dense(s)
    local = np.array([np.all(np.abs(d[B[:, b] != 0]) < 0.35) for b in range(B.shape[1])])
    x = np.zeros(B.shape[1])
    x[local] = np.linalg.lstsq(B[:, local], amplitude * np.exp(-((d / 0.1) ** 2)), rcond=None)[0]
    u[2 * ct.slave.surface_row] = x
    return ct, u


def test_a_failure_names_an_overhang_under_active_contact_nodes():
    """The stop message's clause (solver.Stepper._overhang_clause) on the contact alone:
    a leaned peak's overhang under the pressed master is named with its x-range; a fold
    at the valley, under an open gap, is not."""
    from tribocell.solver import Stepper

    def clause(ct, u):
        model = SimpleNamespace(contact=ct, expand=lambda q, U: q,
                                evaluate=lambda q, U, p, cs, want: SimpleNamespace(contact=ct.evaluate(q, cs, want)))
        st = SimpleNamespace(model=model, q=u, U=0.0, p=1.0, cs=ct.initial_state(), W=W)
        return Stepper._overhang_clause(st)

    ct, u = _leaned_state()
    (lo, hi), = ct.overhangs(u)
    assert 0.6 < lo < hi < 0.75  # right of the peak: its lee flank
    why = clause(ct, u)
    assert "overhangs" in why and f"x = {lo:.4g}–{hi:.4g} µm" in why and "active contact node" in why
    assert clause(*_state(0.2)) == ""
    ct.projection = "normal"  # the closest-point projection follows the overhang: no clause
    assert clause(ct, u) == ""


def test_projection_over_a_leaned_flank_takes_the_topmost_root():
    ct, u = _leaned_state()
    (lo, hi), = ct.overhangs(u)
    st = ct.initial_state()
    a, _, us = ct.project(u, st)
    (c, c1), _, _ = ct._slave_curve(st.zeta, us, upto=1)
    over = ((a[:, 0] % W) > lo) & ((a[:, 0] % W) < hi)
    assert over.sum() >= 3 and np.all(c1[over, 0] > 0)
    np.testing.assert_allclose((a[:, 1] - c[:, 1])[over], _brute_topmost_gap(ct, u, a[over]), atol=1e-7)


def test_the_no_fold_bound_holds_below_the_sampled_slope():
    """The sampling-free test of Contact._sampled_curve: W + n·min(Δu_x) ≤ min c'_x."""
    for amplitude in (0.0, 0.03, 0.1, 0.2):
        ct, u = _state(amplitude)
        _, us = ct._surface_dofs(u)
        ux = us[:, 0]
        bound = ct.W + ct.slave.bx.n_elements * np.min(ux - np.roll(ux, 1))
        slope = _slave_min_slope(ct, u)
        assert bound <= slope + 1e-12  # a lower bound of c'_x
        if bound > 0:
            assert ct._sampled_curve(us) is None
        if slope < 0:  # a fold: the bound cannot rule it out, the samples find it
            assert bound < 0 and ct._sampled_curve(us) is not None


def test_closest_points_stay_the_nearest_as_the_master_slides_over_the_valleys():
    """Theory §5.9: a point over a valley tracks one flank from its warm start while the
    other comes nearer; the projection must switch to the nearer one (the default cell's
    master seam, tracked on the far flank, went one element into the slave before)."""
    ct, n_s, n = _pair()
    ct.projection = "normal"
    st = ct.initial_state()
    u = np.zeros(n)
    _, us = ct._surface_dofs(u)
    z = np.linspace(-1.0, 2.0, 300001)
    (c,), _, _ = ct._slave_curve(z, us, upto=0)
    for step in range(1, 21):  # slide the master rigidly by 0.6 W, warm-starting each time
        u[n_s::2] = 0.03 * step
        a, _, us = ct.project(u, st)
    xr = a[:, 0] - np.floor(a[:, 0] / W) * W
    nearest = np.sqrt(np.min((c[None, :, 0] - xr[:, None]) ** 2 + (c[None, :, 1] - a[:, 1][:, None]) ** 2, axis=1))
    (cq,), _, _ = ct._slave_curve(st.zeta, us, upto=0)
    dist = np.hypot(*(a - cq).T)
    np.testing.assert_allclose(dist, nearest, atol=1e-4)
    assert nearest.max() > 0.3  # some points are far above a valley


def _valley_feet(ct, us, point, z_warm):
    """(ζ, foot, unit outward normal) of the closest-point projection of ``point`` from
    the warm start ``z_warm`` (Contact._project_normal, in place on a copy)."""
    z = np.array([z_warm], float)
    ct._project_normal(np.array([point], float), us, z)
    (c, c1), _, _ = ct._slave_curve(z, us, upto=1)
    nu = np.array([-c1[0, 1], c1[0, 0]]) / np.hypot(*c1[0])
    return z[0], c[0], nu


def test_a_point_crossing_a_valleys_axis_jumps_flanks_and_is_recorded():
    """Theory §5.12: above a valley's centre of curvature a point on its axis is as far
    from both flanks, so crossing the axis moves its closest point from one flank to
    the other. The distance stays continuous, the foot and the normal do not, and the
    jump is recorded (Contact.jumps, for the stop message), unlike a long move across
    the axis, whose distance changes with the foot; below the centre of
    curvature the foot is unique and moves continuously, and nothing is recorded."""
    ct, _, _ = _pair()
    ct.projection = "normal"
    us = np.zeros((ct.slave.bx.n_functions, 2))
    (c0, c1, c2), _, _ = ct._slave_curve(np.zeros(1), us, upto=2)
    radius = np.hypot(*c1[0]) ** 2 / c2[0, 1]  # at the valley's bottom c' is horizontal: R = |c'|²/c''_y
    bottom = c0[0]
    z = np.linspace(-0.5, 0.5, 200001)
    (cs_,), _, _ = ct._slave_curve(z, us, upto=0)

    def brute(point):
        return z[np.argmin(np.hypot(cs_[:, 0] - point[0], cs_[:, 1] - point[1]))]

    eps = 1e-4
    high = bottom[1] + 4.0 * radius  # above the centre of curvature: two feet
    left = (-eps, high)
    zl, fl, nl = _valley_feet(ct, us, left, brute(left))
    assert ct.jumps == {} and abs(zl - brute(left)) < 1e-4 and zl < -0.02
    right = (eps, high)
    zr, fr, nr = _valley_feet(ct, us, right, zl)  # warm-started on the left flank
    assert abs(zr - brute(right)) < 1e-4 and abs(zr + zl) < 1e-3  # the mirror foot
    (count, apart, x, dist), = ct.jumps.values()
    assert count == 1 and ct.n_jumps == 1
    zt = np.array([zl])  # the left flank's foot of the moved point, where it was tracked to
    assert not ct._newton_normal(np.array([right]), us, zt, 1e-13, 50).any()
    (ft,), _, _ = ct._slave_curve(zt, us, upto=0)
    np.testing.assert_allclose(apart, np.hypot(*(fr - ft[0])), rtol=1e-9)
    assert apart > 0.05 and abs(x - fr[0] % W) < 1e-12
    assert abs(dist - np.hypot(*(np.array(left) - fl))) < 1e-3  # the distance is continuous
    assert nl @ nr < np.cos(np.radians(30.0))  # the normal is not

    ct.jumps.clear()
    # a long move across the axis (a long step) also ends on the other flank, but nearer
    # the new foot by about the feet's separation: no switch between equidistant parts
    zf, _, _ = _valley_feet(ct, us, (-0.15, high), zl)
    zg, _, _ = _valley_feet(ct, us, (0.15, high), zf)
    assert zf < 0 < zg and abs(zg - zf) > 0.1 and ct.jumps == {}
    low = bottom[1] + 0.3 * radius  # below it: one foot, at the bottom
    zl, fl, _ = _valley_feet(ct, us, (-eps, low), 0.0)
    zr, fr, _ = _valley_feet(ct, us, (eps, low), zl)
    assert ct.jumps == {} and abs(zr - zl) < 1e-3 and np.hypot(*(fr - fl)) < 1e-3


def test_a_step_counts_the_points_of_active_nodes_whose_closest_point_jumped():
    """The per-step record (result.nc ``projection_jumps``): the points that jumped since
    the last converged step are counted when a node of theirs is active in the step's
    state, and within 2 g_r of the slave where a reach is on; taking the count starts
    the next step's from zero."""
    ct, _, _ = _pair()
    ct.projection = "normal"
    us = np.zeros((ct.slave.bx.n_functions, 2))
    eps, high = 1e-4, 0.25  # above the valley's centre of curvature (0.018 µm above its bottom)

    z_left, _, _ = _valley_feet(ct, us, (-eps, high), -0.1)  # its foot on the left flank
    ct.jumps.clear(), ct.step_jumps.clear()
    ct.n_jumps = 0

    def cross():  # point 0 crosses the valley's axis from its left foot: one jump
        _valley_feet(ct, us, (eps, high), z_left)

    active = np.zeros(ct.n_ms, bool)
    cross()
    (dist,) = ct.step_jumps.values()
    assert list(ct.step_jumps) == [0] and dist > 0.1
    assert ct.take_step_jumps(active) == 0 and ct.step_jumps == {}  # its nodes are not active
    cross()
    active[ct.im[0][-1]] = True
    assert ct.take_step_jumps(active) == 1
    assert ct.take_step_jumps(active) == 0  # the next step: nothing jumped in it
    cross()
    ct.reach_gap = 0.6 * dist  # the point lies within 2 g_r: it counts
    assert ct.take_step_jumps(active) == 1
    cross()
    ct.reach_gap = 0.4 * dist  # beyond 2 g_r it adds nothing to the residual
    assert ct.take_step_jumps(active) == 0
    assert ct.n_jumps == 4  # the run's total counts every jump


def test_a_failure_names_closest_points_that_jumped_under_active_nodes():
    """The stop message's clause (solver.Stepper._jump_clause): a recorded jump of a point
    of an active node is named with its place and size; one under inactive nodes is not."""
    from tribocell.solver import Stepper

    ct, _, _ = _pair()
    q = 40
    ct.jumps = {q: [7, 0.045, 0.9739, 0.016]}
    cs = ct.initial_state()
    st = SimpleNamespace(model=SimpleNamespace(contact=ct), cs=cs)
    assert Stepper._jump_clause(st) == ""  # no node is active
    cs.lam_bar[ct.im[q][0]] = 1.0
    why = Stepper._jump_clause(st)
    assert "(7 times) at x = 0.9739 µm" in why and "0.045 µm apart" in why and "§5.12" in why
    assert "solver.contact_reach = 0.1 takes it out" in why  # the option that takes such jumps out
    assert 0.2 * ct.h_min < 0.016  # ... as the point lies beyond 2 g_r of that reach
    near = q + 1  # a second point, of the same node, 0.1 h_min from the slave: a reach keeps it
    assert set(ct.im[near]) & set(ct.im[q])
    ct.jumps[near] = [2, 0.03, 0.97, 0.1 * ct.h_min]
    assert "would take 1 of them out of the residual" in Stepper._jump_clause(st)
    del ct.jumps[q]
    why = Stepper._jump_clause(st)
    assert "of 1 contact point(s)" in why and "contact_reach" not in why  # no reach helps it
    ct.jumps = {q: [7, 0.045, 0.9739, 0.016]}
    ct.reach_gap = 0.1  # µm: the point, 0.016 µm from the slave, is within 2 g_r
    why = Stepper._jump_clause(st)
    assert "(7 times)" in why and "contact_reach" not in why  # already on
    ct.reach_gap = 0.005  # the point lies beyond 2 g_r: its jump adds nothing to the residual
    assert Stepper._jump_clause(st) == ""


def test_a_reach_removes_the_jump_of_the_contact_force_at_a_valleys_axis():
    """Theory §5.12: a point of an active node crossing a valley's axis far above it
    turns its node's pressure from one flank's normal to the other's, and the contact
    force jumps: the tangent just left of the axis misses the force just right of it by
    the same amount however close to the axis the two are. With ``solver.contact_reach``
    the point, farther than 2 g_r from the slave, carries none of it, and the tangent's
    miss is second order in the distance across."""
    ct, n_s, n = _pair()
    ct.projection = "normal"
    q = 10

    def across(reach, eps):
        """The tangent's miss across the axis, from x = −eps to eps, and point q's gaps."""
        ct.reach_gap = reach
        st = ct.initial_state()
        st.lam_bar[:] = 100.0  # every node active, those over the valley too (ε_N g < 100)
        out = []
        # the point's x: left of the axis x = 0 (the first projection settles every point
        # after the slide from the reference), just left, then just right of it
        for x in (-0.02, -eps, eps):
            u = np.zeros(n)
            u[n_s::2] = x - ct.A0[q, 0]
            u[n_s + 1 :: 2] -= 0.05  # pressed onto the slave's peak
            ct.jumps.clear()
            ev = ct.evaluate(u, st)  # warm-started from the last projection
            assert ev.active.all()
            out.append((u, ev))
        (u_l, ev_l), (u_r, ev_r) = out[1:]
        assert list(ct.jumps) == [q]  # the last projection: only this point's foot jumped
        predicted = ev_l.f + ev_l.K @ (u_r - u_l)[ct.cdofs]
        return np.max(np.abs(ev_r.f - predicted)), ev_l.point_gap[q], ev_r.point_gap[q]

    # eps above the sampling's resolution of the two flanks' distances
    (jump, g_l, g_r), (jump_half, _, _) = across(0.0, 1e-3), across(0.0, 5e-4)
    assert g_l > 0.3 and abs(g_r - g_l) < 1e-4  # far above the valley; the gap is continuous
    assert abs(jump_half / jump - 1.0) < 0.01  # a jump: no smaller nearer the axis
    (miss, _, _), (miss_half, _, _) = across(0.1, 1e-3), across(0.1, 5e-4)  # g_r = 0.1 µm
    assert miss_half < miss / 3.5  # second order (the ratio is 4 to 2 %)
    assert miss_half < 1e-2 * jump

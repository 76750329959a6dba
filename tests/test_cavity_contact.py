"""Contact between the walls of a soft particle's cavity (theory §10.6)."""

import numpy as np
import pytest
from conftest import GENTLE, assert_fd_consistent, cell
from test_cavity import _affine_field

from tribocell.cavity import CavityContact
from tribocell.config import ConfigError
from tribocell.model import Model, body_maps
from tribocell.phase import particle_circles
from tribocell.solver import Stepper


def _contact(delta=0.15, **over):
    cfg = cell(GENTLE, **{"master.texture.rms": 0.0, "master.particle.mr": 1e-4,
                          "master.particle.vf": 0.25, "master.particle.shift": 2.5, **over}).resolve()
    model = Model(cfg, top="rigid")
    mesh = model.master.mesh
    cc = CavityContact(particle_circles(cfg, body_maps(cfg)[1]), mesh, [0], model.master.dof0, 2.0e3, delta)
    return cfg, model, mesh, cc


def test_walls_apart_give_no_contact_and_a_squeezed_cavity_has_consistent_forces_and_tangent():
    _, model, mesh, cc = _contact()
    local = cc.dofs - model.master.dof0  # the same dofs in u_cp.ravel()
    f, K, e = cc.evaluate(np.zeros((mesh.n_cp, 2)))
    assert e == 0.0 and not f.any() and not K.any() and cc.n_active == 0
    # compressed to a half: an ellipse whose tips' radius of curvature, r/4 ≈ 0.55 µm, is
    # more than δ (at a tenth it would be r/100, and the tips' facing points would touch)
    f, K, e = cc.evaluate(_affine_field(mesh, 0.2, -0.5))
    assert e == 0.0 and not f.any() and cc.n_active == 0
    # to 2 %: the flattened outline's walls are 0.02 × 2r ≈ 0.09 µm apart, closer than δ
    u = _affine_field(mesh, 0.2, -0.98) + 0.002 * np.random.default_rng(3).standard_normal((mesh.n_cp, 2))

    def ev(v, want):
        return cc.evaluate(v.reshape(-1, 2), want)

    # pairs about the tips, whose normals turn to face, are weighted in part (theory eq. 10.13)
    x = cc.outlines.points(0, u)
    k, ll = cc.pairs(0, x)
    t = np.roll(x, -1, axis=0) - np.roll(x, 1, axis=0)
    t /= np.linalg.norm(t, axis=1)[:, None]
    c = np.sum(t[k] * t[ll], axis=1)
    assert np.count_nonzero((c > -0.5) & (c < 0)) >= 4 and np.count_nonzero(c <= -0.5) > 100
    f, K, e = assert_fd_consistent(ev, u.ravel(), local, seed=4, h=1e-7)
    assert e > 0 and cc.n_active > 100 and cc.closest < cc.delta
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-12 * np.abs(K).max())  # an energy's Hessian
    # the pair forces are internal: they sum to zero in each direction
    assert abs(f[0::2].sum()) < 1e-10 * np.abs(f).max() and abs(f[1::2].sum()) < 1e-10 * np.abs(f).max()


def test_the_pairs_are_facing_points_of_opposite_walls_and_not_neighbours():
    _, _, mesh, cc = _contact()
    x = cc.outlines.points(0, _affine_field(mesh, 0.0, -0.98))
    k, ll = cc.pairs(0, x)
    assert k.size > 0 and np.all(k < ll)
    theta = 2 * np.pi * np.stack([k, ll]) / cc.n_points
    # a vertical squeeze: the walls are the upper half against the lower half of the circle
    assert np.all(np.sin(theta[0]) * np.sin(theta[1]) < 0)
    assert np.all(np.linalg.norm(x[k] - x[ll], axis=1) < cc.delta)


def test_the_model_with_cavity_contact_is_unchanged_while_the_walls_stay_apart_and_fd_consistent_once_they_meet():
    base = cell(GENTLE, **{"master.texture.rms": 0.0, "master.particle.mr": 1e-4, "master.particle.vf": 0.25,
                           "master.particle.shift": 2.5, "solver.linear_void": 1e-3,
                           "slave.elements": [2, 3], "master.elements": [4, 6]})
    off = Model(base.resolve(), top="rigid")
    on = Model(base.with_overrides({"solver.cavity_contact": 0.25}).resolve(), top="rigid")
    assert on.cavity_contact.delta == pytest.approx(0.25 * on.contact.h_min)
    cs = off.initial_state()
    q = 0.01 * np.random.default_rng(2).standard_normal(off.n)
    a, b = off.evaluate(q, 0.0, 0.1, cs.copy()), on.evaluate(q, 0.0, 0.1, cs.copy())
    assert on.cavity_contact.n_active == 0
    assert np.array_equal(a.R, b.R) and a.energy == b.energy
    assert np.array_equal(a.K.toarray(), b.K.toarray())  # the wider pattern holds zeros
    # squeeze the cavity shut (the master's points to 2 % of their height above the slave)
    m = on.master
    u = np.zeros(on.n_full)
    u[m.dof0 : m.dof0 + m.n_dofs] = _affine_field(m.mesh, 0.1, -0.98).ravel()
    q = on.reduce(u)
    ev = on.evaluate(q, 0.0, 0.1, cs.copy())
    assert on.cavity_contact.n_active > 0
    K = ev.K.toarray()
    h = 1e-7
    rng = np.random.default_rng(7)
    for _ in range(3):
        d = rng.standard_normal(on.n)
        Rp = on.evaluate(q + h * d, 0.0, 0.1, cs.copy(), False).R
        Rm = on.evaluate(q - h * d, 0.0, 0.1, cs.copy(), False).R
        assert np.linalg.norm((Rp - Rm) / (2 * h) - K @ d) <= 1e-6 * np.linalg.norm(K @ d)


def test_a_clearance_beyond_its_range_is_refused():
    with pytest.raises(ConfigError, match="cavity_contact"):
        cell(GENTLE, solver__cavity_contact=1.5).resolve()


def _ramped(**over):
    """The frictionless near-void of test_linear_void (MR 10⁻⁴, p̄ = 2 MPa, G_s 0.5 MPa)
    on a coarse master, after the pressure ramp, with the linear void."""
    cfg = cell(GENTLE, **{"master.particle.vf": 0.25, "master.particle.shift": 2.5, "master.particle.mr": 1e-4,
                          "interface.mu": 0.0, "loading.pressure": 2.0, "slave.shear_modulus": 0.5,
                          "solver.linear_void": 1e-3, "master.elements": [4, 6], "slave.elements": [2, 3],
                          **over}).resolve()
    model = Model(cfg)
    st = Stepper(model, cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    return model, st


def test_under_the_pressure_the_cavity_walls_meet_instead_of_passing_through_each_other():
    """The linear void alone lets the ramp close the cavity through itself: its outline
    turns inside out (a negative area). With the cavity contact the walls are held about
    δ apart, the outline keeps a positive area, and the failure message would say so."""
    free, st0 = _ramped()
    assert st0.p == pytest.approx(2.0) and free.outline_state(st0.q, st0.U)[0].area_ratio < 0
    held, st = _ramped(**{"solver.cavity_contact": 0.25})
    assert st.p == pytest.approx(2.0)
    o = held.outline_state(st.q, st.U)[0]
    n_pairs, closest = held.cavity_contact_state(st.q, st.U)
    delta = held.cavity_contact.delta
    assert 0.05 < o.area_ratio < 0.5 and n_pairs > 100
    assert 0.5 * delta < closest < delta
    assert "holds its walls" in st._compression_clause()


def test_a_closed_cavity_is_reported_as_held_where_the_contact_is_on():
    from tribocell.cavity import Outline, closed_cavity_warning

    closed = [Outline(0, 0.12, 0.15, (3.0, 4.0), 4.37)]
    free = closed_cavity_warning(closed, 0.625)
    held = closed_cavity_warning(closed, 0.625, contact=0.156)
    assert "no contact between those walls" in free and "holds them" not in free
    assert "holds them about 0.156 µm apart" in held and "no contact" not in held
    assert closed_cavity_warning([Outline(0, 0.5, 0.9, (3.0, 4.0), 4.37)], 0.625, contact=0.156) is None

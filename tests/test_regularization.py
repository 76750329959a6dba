"""The regularizations of soft particles: the strain-gradient energy (theory §10.2,
``solver.gradient_regularization``: second derivatives of the basis, the energy in
closed form, the tangent) and the cavity barrier (theory §10.3, ``solver.cavity_barrier``:
its energy in closed form, its forces and tangent by finite differences)."""

import math

import numpy as np
import pytest
from conftest import GENTLE, cell, model_fd_tangent

from tribocell.config import Config
from tribocell.geometry import build_mesh
from tribocell.model import Model, body_maps
from tribocell.phase import master_phase
from tribocell.solver import Stepper

VOID = {"mr": 1e-4, "shift": 0.05}  # a near-void particle of the default cell


def _basis_at(mesh, bmap, X, Y, cps):
    """N of control points ``cps`` at physical (X, Y), through the master's inverse map
    ξ = X/W, η = (Y − c − h(X)) / (H − h(X)) (theory §2.2, exact)."""
    h = bmap.profile(np.asarray(X))
    xi = np.asarray(X) / bmap.width
    eta = (np.asarray(Y) - bmap.offset - h) / (bmap.height - h)
    Bx, By = mesh.bx.dense(np.atleast_1d(xi)), mesh.by.dense(np.atleast_1d(eta))
    i, j = cps % mesh.n_xi, cps // mesh.n_xi
    return Bx[:, i] * By[:, j]


def test_second_derivatives_of_the_basis_match_finite_differences_on_a_textured_master():
    cfg = Config().with_overrides({"master.texture.rms": 0.04, "master.elements": [6, 12]}).resolve()
    bmap = body_maps(cfg)[1]
    mesh = build_mesh(bmap, tuple(cfg.master.elements), 2, 3, hessian=True)
    assert mesh.d2NdX2 is not None and build_mesh(bmap, (6, 12), 2, 3).d2NdX2 is None
    d = 1e-4
    for el in (0, 17, 40, 71):  # along the textured surface and inside
        for q in (0, 4, 8):
            X, Y = mesh.Xq[el, q]
            cps = mesh.conn[el]
            N = lambda dx, dy: _basis_at(mesh, bmap, X + dx, Y + dy, cps)  # noqa: E731
            fd = np.stack([
                (N(d, 0) - 2 * N(0, 0) + N(-d, 0)) / d**2,
                (N(d, d) - N(d, -d) - N(-d, d) + N(-d, -d)) / (4 * d * d),
                (N(0, d) - 2 * N(0, 0) + N(0, -d)) / d**2,
            ], axis=-1)[0]
            # the same functions and first derivatives as the mesh's own
            np.testing.assert_allclose(N(0, 0)[0], mesh.N[el, q], atol=1e-12)
            scale = np.max(np.abs(mesh.d2NdX2[el, q]))
            np.testing.assert_allclose(mesh.d2NdX2[el, q], fd, atol=1e-5 * scale)
    # the texture's curvature enters: a flat master's map gives other second derivatives
    flat = build_mesh(body_maps(Config().with_overrides({"master.elements": [6, 12]}).resolve())[1],
                      (6, 12), 2, 3, hessian=True)
    assert np.max(np.abs(flat.d2NdX2[:12] - mesh.d2NdX2[:12])) > 1e-3 * np.max(np.abs(mesh.d2NdX2[:12]))


def _parabola(model, field):
    """The full displacement with the master's control values reproducing ``field(Y)`` in
    u_y (exact for a quadratic on the flat master: the basis is quadratic in η), 0 else."""
    mesh = model.master.mesh
    eta = np.linspace(0, 1, 10 * mesh.n_eta)  # far more samples than functions
    bmap = mesh.map
    Y = bmap.offset + bmap.height * eta
    c = np.linalg.lstsq(mesh.by.dense(eta), field(Y), rcond=None)[0]
    u = np.zeros(model.n_full)
    j = np.arange(mesh.n_cp) // mesh.n_xi
    u[model.master.dof0 + 2 * np.arange(mesh.n_cp) + 1] = c[j]
    return u


def test_the_regularization_energy_of_a_parabola_is_its_closed_form():
    """u_y = Y² on the flat master: |∇∇u|² = 4, so Ψ_r = ½ k_r · 4 · (1 − MR) · πr² with
    k_r = γ G_m h²; a field linear in Y has none."""
    gamma = 0.3
    base = Config().with_overrides({"master.particle": VOID}).resolve()
    off = Model(base)
    on = Model(base.with_overrides({"solver.gradient_regularization": gamma}))
    assert off._gradient is None and on._gradient is not None
    h = min(1.0 / 81, base.master.height / 45)
    k = gamma * base.master.shear_modulus * h * h
    r = master_phase(base).circles[0].r
    _, dofs, ke, _ = on._gradient

    def psi_r(u):  # the regularization's own energy, ½ uᵀ K_r u
        return 0.5 * float(np.einsum("ea,eab,eb->", u[dofs], ke, u[dofs]))

    u = _parabola(on, lambda Y: 1e-3 * Y**2)
    psi = psi_r(u)
    # the particle area as the quadrature sees it is πr² to 1e-12 on the flat master
    assert psi == pytest.approx(0.5 * k * 4e-6 * (1 - 1e-4) * math.pi * r * r, rel=1e-9)
    assert on._bulk(u, False)[2] - off._bulk(u, False)[2] == pytest.approx(psi, rel=1e-6)  # in the bulk
    for linear in (lambda Y: 1e-3 * Y, lambda Y: np.full_like(Y, 0.02)):
        u = _parabola(on, linear)
        size = 0.5 * float(np.einsum("ea,eab,eb->", np.abs(u[dofs]), np.abs(ke), np.abs(u[dofs])))
        assert psi_r(u) < 1e-12 * size  # zero up to the round-off of the quadratic form


def test_no_regularization_where_no_particle_is_softer_than_the_matrix():
    """Weighted by 1 − MR: a stiff particle, and MR = 1 (the homogeneous master, SPEC §6),
    get none."""
    for mr in (1.0, 8.0):
        cfg = Config().with_overrides({"master.particle": {**VOID, "mr": mr},
                                       "solver.gradient_regularization": 1.0}).resolve()
        assert Model(cfg)._gradient is None


def test_the_cavity_barrier_energy_of_a_uniform_compression_is_its_closed_form():
    """u_y = c (Y − Y₀) on the flat master: J = 1 + c everywhere, so below J_b the barrier
    holds ½ κ_b G_m (J_b − J)² (1 − MR) πr², and above J_b nothing, bit for bit."""
    kappa, jb = 30.0, 0.3
    base = Config().with_overrides({"master.particle": VOID}).resolve()
    off = Model(base)
    on = Model(base.with_overrides({"solver.cavity_barrier": kappa, "solver.cavity_barrier_j": jb}))
    assert off._barrier is None and on._barrier is not None
    r = master_phase(base).circles[0].r
    y0 = on.master.mesh.map.offset
    for c, gap in ((-0.8, 0.1), (-0.75, 0.05), (-0.6, 0.0), (0.1, 0.0)):
        u = _parabola(on, lambda Y: c * (Y - y0))
        psi = on._bulk(u, False)[2] - off._bulk(u, False)[2]
        expected = 0.5 * kappa * base.master.shear_modulus * gap**2 * (1 - 1e-4) * math.pi * r * r
        assert psi == pytest.approx(expected, rel=1e-8, abs=1e-12 * off._bulk(u, False)[2])
        if gap == 0.0:  # above J_b the model is the unregularized one bit for bit (theory §10.3)
            f_on, data_on, e_on, _ = on._bulk(u, True)
            f_off, data_off, e_off, _ = off._bulk(u, True)
            assert e_on == e_off and np.array_equal(f_on, f_off) and np.array_equal(data_on, data_off)


def test_the_cavity_barrier_forces_are_the_gradient_of_its_energy():
    """A compression below J_b with a random ripple: the barrier's forces (and the bulk's
    share of them) against central differences of its energy, along random directions."""
    base = Config().with_overrides({"master.particle": VOID}).resolve()
    off = Model(base)
    on = Model(base.with_overrides({"solver.cavity_barrier": 30.0}))
    rng = np.random.default_rng(7)
    u = _parabola(on, lambda Y: -0.75 * (Y - on.master.mesh.map.offset))
    els, dofs, _ = on._barrier
    u[dofs] += 2e-4 * rng.standard_normal(dofs.shape)  # J around J_b − 0.05, not uniform
    f = np.zeros_like(u)
    on._barrier_term(u, f, None)  # the barrier's own forces and energy
    assert np.max(np.abs(f)) > 0
    np.testing.assert_allclose(on._bulk(u, False)[0] - off._bulk(u, False)[0], f, atol=1e-9 * np.max(np.abs(f)))

    def psi(v):
        return on._barrier_term(v, np.zeros_like(v), None)

    for _ in range(3):
        v = np.zeros_like(u)
        v[dofs] = rng.standard_normal(dofs.shape)
        h = 1e-7  # ψ is quartic in u: the central difference's error is 2e-6 at h = 1e-6
        fd = (psi(u + h * v) - psi(u - h * v)) / (2 * h)
        assert fd == pytest.approx(float(f @ v), rel=1e-6)


@pytest.mark.parametrize("over, ripple, share", [
    ({"solver.gradient_regularization": 0.5}, 1e-3, 1e-6),  # the ripple: curvature in the field
    ({"solver.cavity_barrier": 3.0, "solver.cavity_barrier_j": 0.9}, 3e-2, 1e-3),  # J < J_b in places
], ids=["gradient", "barrier"])
def test_the_model_tangent_with_a_regularization_matches_finite_differences(over, ripple, share):
    cfg = cell(GENTLE, **{"slave.elements": [2, 3], "master.elements": [4, 6],
                          "master.particle": {"mr": 0.01, "shift": 2.7, "vf": 0.25}, **over}).resolve()
    model = Model(cfg)
    st = Stepper(model, cfg)
    st.approach()
    st.ramp(2)
    U, q = st.U + 0.005, st._rigid_shift(dU=0.005)
    q = q + ripple * np.random.default_rng(3).standard_normal(model.n)
    K = model.evaluate(q, U, st.p, st.cs.copy()).K.toarray()
    J = model_fd_tangent(model, q, U, st)
    assert np.max(np.abs(J - K)) <= 1e-6 * np.max(np.abs(K))
    # and the regularization is in it: without it the tangent differs
    off = {key: 0.0 for key in over if key != "solver.cavity_barrier_j"}
    K0 = Model(cfg.with_overrides(off)).evaluate(q, U, st.p, st.cs.copy()).K.toarray()
    assert np.max(np.abs(K - K0)) > share * np.max(np.abs(K))


def test_no_cavity_barrier_where_no_particle_is_softer_than_the_matrix():
    """Weighted by 1 − MR like the strain-gradient term: none for a stiff particle or
    MR = 1 (the homogeneous master, SPEC §6)."""
    for mr in (1.0, 8.0):
        cfg = Config().with_overrides({"master.particle": {**VOID, "mr": mr},
                                       "solver.cavity_barrier": 30.0}).resolve()
        assert Model(cfg)._barrier is None

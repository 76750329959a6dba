"""The linear void (theory §10.5, ``solver.linear_void``): the share of a near-void
particle carried by a small-strain linear energy, which has no inversion to stop at.

The energy against finite differences and against the hyperelastic models' small-strain
limit; the split of the moduli against the arithmetic mixing of eq. 10.4; the model's
tangent against finite differences in a state where the void's points are inverted;
and, where the hyperelastic near-void converges too, the same friction signal."""

import re

import numpy as np
import pytest
from conftest import GENTLE, NEAR_VOID, cell, model_fd_tangent

from tribocell.config import Config, ConfigError
from tribocell.materials import MODELS, linear_stress_tangent, stress
from tribocell.model import Model
from tribocell.phase import master_phase
from tribocell.signal import summarize
from tribocell.simulate import simulate
from tribocell.solver import Stepper

K, G = 12.0, 1.0


def _linear(F):
    P, A = np.zeros((2, 2)), np.zeros((2, 2, 2, 2))
    psi = linear_stress_tangent(K, G, np.asarray(F, float), P, A)
    return psi, P, A


def _d_dF(fun, F, h=1e-6):
    out = np.zeros(np.shape(fun(F)) + (2, 2))
    for k in range(2):
        for m in range(2):
            E = np.zeros((2, 2))
            E[k, m] = h
            out[..., k, m] = (np.asarray(fun(F + E)) - np.asarray(fun(F - E))) / (2 * h)
    return out


@pytest.mark.parametrize("F", [
    [[1.1, 0.3], [-0.2, 0.8]],
    [[0.2, 0.9], [0.7, 0.1]],  # det F < 0: inverted, and still defined
    [[-0.5, 0.1], [0.0, 0.3]],
])
def test_the_linear_energy_has_its_stress_and_tangent_everywhere(F):
    F = np.array(F)
    psi, P, A = _linear(F)
    np.testing.assert_allclose(P, _d_dF(lambda X: _linear(X)[0], F), rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(A, _d_dF(lambda X: _linear(X)[1], F), atol=1e-7)
    # closed form: ψ = λ/2 (tr ε)² + G ε:ε with ε = sym(F − I)
    eps = 0.5 * (F + F.T) - np.eye(2)
    assert psi == pytest.approx(0.5 * (K - 2 * G / 3) * np.trace(eps) ** 2 + G * np.sum(eps * eps), rel=1e-13)


@pytest.mark.parametrize("model", list(MODELS))
def test_the_linear_energy_is_the_small_strain_limit_of_the_hyperelastic_ones(model):
    """At F = I its constant tangent is the hyperelastic tangent there, so a near-void
    that stays near its reference state behaves the same either way."""
    _, _, A = _linear(np.eye(2))
    np.testing.assert_allclose(A, stress(model, K, G, np.eye(2))[1], atol=1e-12)
    # a tangent independent of F: the energy is quadratic
    np.testing.assert_array_equal(A, _linear(np.array([[0.2, 0.9], [0.7, 0.1]]))[2])


def _cfg(**over):
    return Config().with_overrides({"master.particle": {"mr": 1e-4, "shift": 0.05}, **over}).resolve()


def test_the_split_moduli_sum_to_the_mixed_ones():
    """Hyperelastic plus linear moduli equal eq. 10.4's at every point; where the void
    fills a tile its hyperelastic moduli are exactly 0, and where it is absent the linear
    ones are."""
    cfg = _cfg()
    ph = master_phase(cfg)
    G_m = cfg.master.shear_modulus
    K_m = cfg.master.bulk_ratio * G_m
    Kq, Gq, _ = ph.moduli(K_m, G_m, 0)
    Kn, Gn, KL, GL = ph.linear_split(K_m, G_m, 1e-3)
    np.testing.assert_allclose(Kn + KL, Kq, rtol=1e-12, atol=1e-12 * K_m)
    np.testing.assert_allclose(Gn + GL, Gq, rtol=1e-12, atol=1e-12 * G_m)
    phi = ph.fraction
    full, none, cut = phi > 1 - 1e-9, phi == 0, (phi > 0.01) & (phi < 0.99)
    assert full.sum() > 10 and cut.sum() > 10
    assert np.all(Kn[full] == 0) and np.all(Gn[full] == 0)
    assert np.all(KL[none] == 0) and np.array_equal(Kn[none], Kq[none])
    np.testing.assert_allclose(Gn[cut], (1 - phi[cut]) * G_m, rtol=1e-12)
    # a bound below the particle's MR splits nothing: the model is the hyperelastic one
    assert Model(_cfg(**{"solver.linear_void": 1e-5})).master.KLq.size == 0
    assert Model(_cfg(**{"solver.linear_void": 1e-3})).master.KLq.shape == Kq.shape


def test_a_bound_beyond_its_range_is_refused():
    with pytest.raises(ConfigError, match="linear_void"):
        _cfg(**{"solver.linear_void": 0.5})


def test_the_model_tangent_with_the_linear_void_matches_finite_differences_where_the_void_is_inverted():
    """A sheared and compressed state in which points of the void have det F < 0: the
    hyperelastic near-void is inadmissible there, the linear one has forces and a
    tangent, and only the matrix's points count for the inversion check."""
    base = cell(GENTLE, **{"slave.elements": [2, 3], "master.elements": [4, 6],
                           "master.particle": {"mr": 1e-4, "shift": 2.7, "vf": 0.25}})
    cfg = base.with_overrides({"solver.linear_void": 1e-3}).resolve()
    model = Model(cfg)
    st = Stepper(model, cfg)
    st.approach()
    st.ramp(2)
    U, q = st.U + 0.005, st._rigid_shift(dU=0.005)
    q = q + 0.02 * np.random.default_rng(5).standard_normal(model.n)
    ev = model.evaluate(q, U, st.p, st.cs.copy())
    assert ev.jmin > 0
    hyper = Model(base.resolve())
    assert hyper.evaluate(q, U, st.p, st.cs.copy()).jmin <= 0  # the void's points are inverted
    K = ev.K.toarray()
    J = model_fd_tangent(model, q, U, st)
    assert np.max(np.abs(J - K)) <= 1e-6 * np.max(np.abs(K))


def test_the_barrier_over_an_inverted_linear_void_has_the_tangent_of_finite_differences():
    """The state above with the volumetric barrier as well (theory §10.3): at the void's
    inverted points J < 0 < J_b, where the barrier's stress κ G_m s (J_b − J) cof F is
    largest, and its tangent must hold there too (∂ cof F/∂F is constant in 2D)."""
    base = cell(GENTLE, **{"slave.elements": [2, 3], "master.elements": [4, 6],
                           "master.particle": {"mr": 1e-4, "shift": 2.7, "vf": 0.25}})
    cfg = base.with_overrides({"solver.linear_void": 1e-3}).resolve()
    st = Stepper(Model(cfg), cfg)  # the state of the test above, reached without the barrier
    st.approach()
    st.ramp(2)
    model = Model(base.with_overrides({"solver.linear_void": 1e-3, "solver.cavity_barrier": 30.0}).resolve())
    U, q = st.U + 0.005, st._rigid_shift(dU=0.005)
    q = q + 0.02 * np.random.default_rng(5).standard_normal(model.n)
    u = model.expand(q, U)
    els, dofs, _ = model._barrier
    G = model.master.mesh.dNdX[els]
    F = np.eye(2) + np.einsum("eai,eqaj->eqij", u[dofs].reshape(len(els), -1, 2), G)
    assert np.linalg.det(F).min() < 0  # the barrier acts on inverted points
    K = model.evaluate(q, U, st.p, st.cs.copy()).K.toarray()
    J = model_fd_tangent(model, q, U, st)
    assert np.max(np.abs(J - K)) <= 1e-6 * np.max(np.abs(K))


def test_where_the_hyperelastic_near_void_converges_the_linear_one_gives_its_signal():
    """The gentle cell with a near-void under p̄ = 0.2 MPa, μ = 0.3: the void's energy
    is 10⁻⁴ of the matrix's either way, so AFC and P2P agree to far better than the
    signal's own resolution."""
    over = {"master.particle": {"mr": 1e-4, "shift": 2.5, "vf": 0.25}, "interface.mu": 0.3,
            "loading.pressure": 0.2}
    ref = simulate(cell(GENTLE, **over))
    lin = simulate(cell(GENTLE, **over, solver__linear_void=1e-3))
    assert ref.converged and lin.converged, (ref.status, lin.status)
    a, b = summarize(ref), summarize(lin)
    assert b["afc"] == pytest.approx(a["afc"], rel=1e-3)
    assert b["p2p"] == pytest.approx(a["p2p"], rel=1e-2, abs=1e-3 * a["afc"])


def test_a_linear_void_closes_further_and_says_where_its_walls_cross():
    """The frictionless near-void of test_failures (MR 10⁻⁴ under p̄ = 2 MPa): the
    hyperelastic cavity folds and stops the ramp; the linear one has no such stop, so the
    ramp gets further, until its walls pass through each other (det F < 0 in the void,
    which no wall contact resists without the barrier), and the message says so."""
    over = {**NEAR_VOID, "dynamics.fallback": False}  # how far each gets quasi-statically
    hyper = simulate(cell(GENTLE, **over))
    lin = simulate(cell(GENTLE, **over, solver__linear_void=1e-3))
    assert not hyper.converged and not lin.converged
    p_stop = [float(re.search(r"p = (\S+) MPa", r.status).group(1)) for r in (hyper, lin)]
    assert p_stop[1] > 1.5 * p_stop[0], p_stop
    assert "linear void" in lin.status and "here they have" in lin.status, lin.status
    comp = lin.diagnostics["compression"]
    assert comp.part == "particle" and comp.det_f < 0 and comp.elsewhere > 0
    assert "outline of particle 0 encloses" in lin.status

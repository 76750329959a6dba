"""Self-contact of the slave's surface (theory §5.10, ``solver.self_contact``): the
penalty's force against finite differences of its energy, its tangent against finite
differences of the force, exactly nothing while the surface is open, and a valley
that folds shut under the pressure kept from passing through itself."""

import numpy as np
import pytest

from tests.conftest import assert_fd_consistent
from tribocell.config import Config
from tribocell.model import Model
from tribocell.selfcontact import SelfContact
from tribocell.simulate import simulate

#: the default cell's soft slave corner of the hard-regime box (G_s 0.5 MPa), coarse
SOFT = {"slave.shear_modulus": 0.5, "master.elements": [12, 24], "interface.mu": 0.0}


def _model(**over):
    return Model(Config().with_overrides({**SOFT, **over}).resolve())


def _crossed(model, delta=0.25):
    """Displacements that push the two flanks of the slave's valley (at x = 0 ≡ W)
    through each other: u_x = −δ sin(2π ξ) on the slave (the flank right of the valley
    moves left, the one left of it right), nothing on the master."""
    u = np.zeros(model.n_full)
    mesh, d0 = model.slave.mesh, model.slave.dof0
    n_xi = mesh.n_xi
    xi = (np.arange(n_xi) + 0.5) / n_xi  # about where each control column acts
    cps = np.arange(mesh.n_cp)
    u[d0 + 2 * cps] = -delta * np.sin(2 * np.pi * xi[cps % n_xi])
    return u


def test_the_penalty_is_zero_on_an_open_surface_and_acts_on_crossed_flanks():
    m = _model()
    sc = m.self_contact
    f, K, e = sc.evaluate(np.zeros(m.n_full))
    assert e == 0.0 and sc.n_active == 0 and not f.any() and not K.any()
    f, K, e = sc.evaluate(_crossed(m))
    assert e > 0 and sc.n_active > 0
    # every active point lies inside the slave: it is pushed back out, so its energy falls
    # along −f
    _, _, e2 = sc.evaluate(_crossed(m) - 1e-9 * np.bincount(m.contact.cdofs, f, m.n_full), False)
    assert e2 < e


def test_force_and_tangent_match_finite_differences():
    m = _model()
    sc = SelfContact(m.contact, 4, m.eps_n)
    u = _crossed(m)
    sc.evaluate(u, False)
    assert sc.n_active >= 4
    _, K, _ = assert_fd_consistent(sc.evaluate, u, m.contact.cdofs, seed=3)
    assert np.abs(K - K.T).max() < 1e-12 * np.abs(K).max()


def test_without_a_fold_the_model_is_the_same_bit_for_bit():
    off, on = _model(**{"solver.self_contact": False}), _model()  # on by default
    st = off.contact.initial_state()
    rng = np.random.default_rng(0)
    q = 1e-3 * rng.standard_normal(off.n)
    a, b = off.evaluate(q, 0.0, 1.0, st.copy()), on.evaluate(q, 0.0, 1.0, st.copy())
    assert on.self_contact.n_active == 0
    assert np.array_equal(a.R, b.R) and np.array_equal(a.K.data, b.K.data) and a.energy == b.energy


def test_a_valley_that_folds_shut_under_the_pressure_stays_shut():
    """The soft slave corner (G_s 0.5 MPa, p̄ 2 MPa) pressed without friction: without
    self-contact the flanks of the valley pass through each other from about 1.1 MPa
    on and the ramp stops at 1.89 MPa, its valley's bottom at det F = 0.015 (theory
    §5.10; measured on this mesh too). With it the ramp reaches 2 MPa and slides on,
    and the flanks touch with a penetration of the penalty's size (measured 7.8e-5 µm,
    1/700 of a slave element)."""
    cfg = Config().with_overrides({**SOFT, "loading.pressure": 2.0, "loading.passes": 0.02,
                                   "solver.store_fields": True,
                                   "solver.snapshot_every": 1000})
    r = simulate(cfg)
    assert r.converged, r.status
    assert r["pressure"][-1] == pytest.approx(2.0)
    m = Model(r.config)
    m.self_contact.evaluate(np.asarray(r.snapshots["u"][-1], float), False)
    h_s = r.config.cell.width / r.config.slave.elements[1]
    assert m.self_contact.n_active > 0  # the valley is shut
    assert -0.01 * h_s < m.self_contact.deepest < 0

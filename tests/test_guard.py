"""The piercing guard (theory §5.11, ``solver.piercing_guard``): a pointwise penalty on
contact points deeper than δ in the slave. Its force against finite differences of its
energy, its tangent against finite differences of the force, and exactly nothing while
every point is shallower than δ."""

import numpy as np
import pytest

from tests.conftest import assert_fd_consistent
from tribocell.config import Config
from tribocell.model import Model

#: the default cell, coarse, so that a few contact points sit on the slave's peak
COARSE = {"master.elements": [12, 24], "slave.elements": [6, 12]}


def _models(guard, **over):
    cfg = Config().with_overrides({**COARSE, **over})
    return (Model(cfg.resolve()), Model(cfg.with_overrides({"solver.piercing_guard": guard}).resolve()))


def _pressed(model, depth):
    """The master moved down by ``depth`` (µm) and a little sideways, on its whole mesh:
    its flat surface sinks into the slave's peak."""
    u = np.zeros(model.n_full)
    d0, n = model.master.dof0, model.master.mesh.n_cp
    u[d0 + 2 * np.arange(n)] = 0.01 * depth
    u[d0 + 2 * np.arange(n) + 1] = -depth
    return u


def _guard_part(off, on, u, want_matrix=True):
    """(f, K, energy, points pushed) of the guard alone: the model with it minus the one
    without, on the same contact state."""
    st = off.contact.initial_state()
    a = off.contact.evaluate(u, st.copy(), want_matrix)
    b = on.contact.evaluate(u, st.copy(), want_matrix)
    K = b.K - a.K if want_matrix else None
    return b.f - a.f, K, b.guard_energy, b.n_guarded


def test_guard_force_and_tangent_match_finite_differences():
    off, on = _models(0.1)
    h_el = on.contact.guard_depth / 0.1
    u = _pressed(on, 0.5 * h_el)
    assert _guard_part(off, on, u, False)[3] >= 3  # points on the peak are deeper than δ = 0.1 h
    cd = on.contact.cdofs
    f, K, e = assert_fd_consistent(lambda v, k: _guard_part(off, on, v, k)[:3], u, cd, seed=5)
    assert e > 0
    # it pushes the deep points out: the energy falls along −f
    e2 = _guard_part(off, on, u - 1e-9 * np.bincount(cd, f, on.n_full), False)[2]
    assert e2 < e


def test_guard_is_nothing_while_every_point_is_shallower_than_its_depth():
    off, on = _models(0.5)
    h_el = on.contact.guard_depth / 0.5
    u = _pressed(on, 0.3 * h_el)
    st = off.contact.initial_state()
    a, b = off.contact.evaluate(u, st.copy()), on.contact.evaluate(u, st.copy())
    assert -a.point_gap.min() > 0.25 * h_el  # the peak is inside the master's surface
    assert b.n_guarded == 0 and b.guard_energy == 0.0
    assert np.array_equal(a.f, b.f) and np.array_equal(a.K, b.K)
    # the same 0.3 h under a guard at 0.1 h acts
    _, on1 = _models(0.1)
    assert on1.contact.evaluate(u, st.copy()).n_guarded > 0


def test_guard_depth_is_checked():
    with pytest.raises(ValueError, match="piercing_guard"):
        Config().with_overrides({"solver.piercing_guard": 1.5}).resolve()


def test_the_guard_carries_a_master_too_coarse_for_the_slave_peak(monkeypatch):
    """The provoked case of tests/test_failures.py: three master elements across the
    steep default slave, one contact point each, the piercing limit lowered to a quarter
    element. Without the guard the peak sinks between the mortar supports and the
    approach stops, pierced 0.0375 µm deep; with the guard at 0.1 h the point on the peak
    is held near δ and the run completes."""
    import tribocell.solver as solver_mod
    from tests.conftest import cell
    from tribocell.simulate import simulate

    monkeypatch.setattr(solver_mod, "PIERCING", 0.25)
    coarse = {"master.elements": [4, 3], "slave.elements": [4, 6], "solver.contact_points": 1,
              "loading.passes": 0.5, "loading.ramp_steps": 4}
    h = min(1.0 / 3, 0.6 / 4)
    r = simulate(cell({}, **coarse, **{"solver.piercing_guard": 0.1}))
    assert r.converged, r.status
    depth = r["penetration"].max()
    assert 0.1 * h < depth < 0.15 * h  # pushed by the guard, held within half δ past it
    assert r.timings.get("n_pierced", 0) == 0  # no state was rejected

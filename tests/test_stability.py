"""Stability diagnosis of a sliding failure (theory §7.10): snap or numerical failure."""

import numpy as np
import pytest
from conftest import FLAT, cell

from tribocell import solver as solver_mod
from tribocell.model import Model
from tribocell.simulate import simulate
from tribocell.solver import Stepper
from tribocell.stability import Stability, sliding_stability
from tribocell.units import density_to_internal


@pytest.fixture(scope="module")
def flat_sliding():
    """A flat-on-flat cell in full slip (a quarter pass after the ramp)."""
    cfg = cell(FLAT).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    st.slide(0.25 * cfg.cell.width, cfg.loading.steps_per_pass)
    return st


def test_lowest_mode_moves_by_a_mass_proportional_shift_of_the_tangent(flat_sliding, monkeypatch):
    """(K − cM) φ = (ω² − c) M φ: the reported ω² moves by exactly −c, and the verdict with it."""
    st = flat_sliding
    m, rho = st.model, 1e-5
    s0 = sliding_stability(m, st.q, st.U, st.p, st.cs, rho)
    assert s0 is not None and not s0.unstable and not s0.unstable_held and s0.omega2 > 0
    assert s0.n_slip == len(st.cs.lam_bar)  # flat on flat: every node touches
    assert np.isinf(s0.growth_time)
    c = 1.2 * max(s0.omega2, s0.omega2_held)  # both verdicts turn
    M = m.mass_data(density_to_internal(rho))
    evaluate = Model.evaluate

    def shifted(self, *a, **k):
        ev = evaluate(self, *a, **k)
        if ev.K is not None:
            ev.K.data -= c * M
        return ev

    monkeypatch.setattr(Model, "evaluate", shifted)
    s1 = sliding_stability(m, st.q, st.U, st.p, st.cs, rho)
    assert s1.omega2 == pytest.approx(s0.omega2 - c, rel=1e-6)
    assert s1.omega2_held == pytest.approx(s0.omega2_held - c, rel=1e-6)
    assert s1.unstable and s1.unstable_held
    assert s1.growth_time == pytest.approx(1.0 / np.sqrt(c - s0.omega2), rel=1e-6)
    # ω² ρ is a property of the state: half the density, twice the ω²
    s2 = sliding_stability(m, st.q, st.U, st.p, st.cs, rho / 2)
    assert s2.omega2 == pytest.approx(2 * s1.omega2, rel=1e-6)
    assert "the state is unstable even as it stands" in s1.describe() and "a snap" in s1.describe()


def test_a_state_that_only_its_stick_nodes_hold_is_called_a_stick_slip_snap():
    s = Stability(omega2=-4e12, omega2_held=7e11, density=1e-5, x=0.57, n_slip=15, n_stick=6)
    assert s.unstable and not s.unstable_held and s.kind == "stick-slip"
    assert s.growth_time == pytest.approx(5e-7, rel=1e-12)  # 1/√(4·10¹²) µs
    text = s.describe(min_dt=1.85e-7)
    assert "stable only while its 6 stick nodes hold" in text and "a stick-slip snap" in text
    assert "τ = 5e-07 µs" in text and "1.85e-07 µs" in text
    assert "numerical failure" in Stability(1e11, 7e11, 1e-5, 0.5, 15, 6).describe()


@pytest.mark.parametrize("negative_mass, verdict", [
    (False, "no unstable mode, with the contact states as they are or in full slip"),
    (True, "the state is unstable even as it stands"),  # −M turns every ω² negative
])
def test_a_sliding_failure_says_whether_it_is_a_snap(monkeypatch, negative_mass, verdict):
    advance = solver_mod.Stepper.advance

    def blocked(self, U, p, sliding, v_fixed=None, probe=False):  # no sliding step passes U = 0.3 W
        if sliding and U > 0.3 * self.W:
            return solver_mod.StepOutcome(self.q, None, 0, False, "sabotaged", [])
        return advance(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(solver_mod.Stepper, "advance", blocked)
    if negative_mass:
        mass = Model.mass_data
        monkeypatch.setattr(Model, "mass_data", lambda self, rho: -mass(self, rho))
    r = simulate(cell(FLAT, **{"dynamics.fallback": False}))
    assert r.status.startswith("step cut below the minimum") and "sabotaged" in r.status
    assert verdict in r.status
    s = r.diagnostics["stability"]
    assert s.unstable == negative_mass
    assert s.n_slip == 6  # flat on flat: all six contact nodes of the 6-element master touch

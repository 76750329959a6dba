"""The pressure ramp's inertia fallback on a real snap-through (theory §7.8). In a file
of its own: its ramp is some 100 s of dynamic steps, which the test distribution
(``--dist loadfile``) then puts beside test_failures.py instead of after it."""

import numpy as np
import pytest
from conftest import GENTLE, NEAR_VOID, cell

from tribocell import solver as solver_mod
from tribocell.model import Model


def test_the_ramp_of_a_collapsing_near_void_passes_with_inertia_and_settles():
    """The near-void cell of test_failures.test_a_collapsing_near_void_says_so:
    quasi-statically its ramp stops where the near-void's ligament snaps into the cavity. With the fallback the ramp goes on dynamically from exactly
    that state, reaches p̄, and ends in a state that a quasi-static solve holds: the
    slide starts from an equilibrium at rest."""
    stops = []
    for fallback in (False, True):
        cfg = cell(GENTLE, **NEAR_VOID, dynamics__fallback=fallback).resolve()
        st = solver_mod.Stepper(Model(cfg), cfg)
        st.approach()
        try:
            st.ramp(cfg.loading.ramp_steps)
        except solver_mod.SolverFailure as err:
            stops.append((st.p, str(err)))
    assert len(stops) == 1 and "near inversion" in stops[0][1]  # only the quasi-static ramp stops
    p_stop = stops[0][0]
    assert p_stop < 1.0
    p, reg = np.array(st.history["pressure"]), np.array(st.history["regularized"])
    first = np.flatnonzero(reg)[0]
    assert p[first - 1] == pytest.approx(p_stop, rel=1e-12)  # on from the last converged state
    assert st.p == pytest.approx(2.0, rel=1e-12) and not reg[-1]  # at p̄, settled quasi-statically
    assert not st.dynamic and not st.v.any() and not st.a.any()  # at rest
    out = st.advance(st.U, st.p, False)  # an equilibrium: held at once
    assert out.converged and out.iterations <= 1

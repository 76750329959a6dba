"""The transported sliding predictor (theory §7.6 eq. 7.3)."""

import numpy as np

from tests.conftest import GENTLE, cell
from tribocell.model import Model
from tribocell.solver import Stepper


def test_transported_predictor_is_close_to_the_next_steady_state():
    """In steady sliding of a unilateral cell the carried-along state nearly solves the step.

    The deformed master is stationary in the slave's frame, so u(X) shifted by ΔU is the
    next solution up to the projection error; the rigid shift is off by the whole
    indentation pattern moving with the material.
    """
    # 16 master elements, 7 steps per pass: each step shifts by a fraction of an element
    cfg = cell(GENTLE, loading__steps_per_pass=7).resolve()
    model = Model(cfg, top="rigid")
    st = Stepper(model, cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    st.slide(cfg.cell.width, cfg.loading.steps_per_pass)  # past the transient
    dU = cfg.cell.width / cfg.loading.steps_per_pass
    q_t, (lam_t, _) = st._transported(dU)
    q_r = st._rigid_shift(dU=dU)
    out = st.advance(st.U + dU, st.p, True)
    assert out.converged
    err_t = np.max(np.abs(q_t - st.q))
    err_r = np.max(np.abs(q_r - st.q))
    assert err_t < 0.01 * err_r, (err_t, err_r)
    # and the carried-along multipliers are where the contact pressure is now
    lam = st.cs.lam_bar
    assert np.max(np.abs(lam_t - lam)) < 0.01 * np.max(lam)

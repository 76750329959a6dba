"""The sliding step control of theory §7.4: cut-back, regrowth and its memory."""

from types import SimpleNamespace

import numpy as np
import pytest

from tests.conftest import GENTLE, cell
from tribocell.model import Model
from tribocell.solver import MAX_PATIENCE, Stepper


def scripted(monkeypatch, longest):
    """Replace the step's solve by one that passes every step up to ``longest(U)`` µm and
    fails every longer one; returns the record of tried steps (length, passed)."""
    tried = []

    def advance(self, U, p, sliding, v_fixed=None):
        step = abs(U - self.U)
        ok = step <= longest(self.U) * (1 + 1e-9)
        tried.append((step, ok))
        if ok:
            self.U = U
        return SimpleNamespace(converged=ok, reason="" if ok else "scripted failure")

    monkeypatch.setattr(Stepper, "advance", advance)
    return tried


@pytest.fixture
def stepper():
    cfg = cell(GENTLE).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.set_dynamic(1e-5)  # off the grid reset of quasi-static steps: only the regrowth acts
    return st


def test_a_doubling_that_keeps_failing_is_tried_ever_more_rarely(stepper, monkeypatch):
    """Where only a quarter base step passes, the plain rule (double after two successes)
    fails every third attempt; the memory waits 2, 4, 8, then MAX_PATIENCE successes."""
    base = stepper.base_step(stepper.cfg.loading.steps_per_pass)
    tried = scripted(monkeypatch, lambda U: 0.25 * base)
    stepper.slide(32 * base, stepper.cfg.loading.steps_per_pass)
    passed = [s for s, ok in tried if ok]
    failed = [s for s, ok in tried if not ok]
    assert stepper.U == pytest.approx(32 * base)
    np.testing.assert_allclose(passed, 0.25 * base)  # the slide itself is unchanged
    assert len(passed) == 128
    # the two cut-backs from the base step, then one failed doubling after 2, 4, 8, 16,
    # 16, ... successes (a doubling clipped at the grid point passes and is no test);
    # the plain rule fails once per two successes, 64 times
    assert len(failed) <= 2 + 3 + int(np.ceil((128 - 14) / MAX_PATIENCE))
    assert stepper.loop.patience == MAX_PATIENCE


def test_the_step_grows_back_once_longer_steps_pass_again(stepper, monkeypatch):
    """After a hard stretch has raised the patience, passed doublings lower it again, so
    the step is back at the base step soon after the hard stretch ends."""
    base = stepper.base_step(stepper.cfg.loading.steps_per_pass)
    tried = scripted(monkeypatch, lambda U: 0.25 * base if U < 16 * base else base)
    stepper.slide(32 * base, stepper.cfg.loading.steps_per_pass)
    assert stepper.U == pytest.approx(32 * base)
    assert tried[-1] == (pytest.approx(base), True)
    assert stepper.loop.dU == base and stepper.loop.patience == 2
    # back to the base step within MAX_PATIENCE + 8 + 4 (+ 2) short steps of the end of it
    k = next(i for i, (s, ok) in enumerate(tried) if ok and s == pytest.approx(base))
    short_after = sum(1 for s, ok in tried[:k] if ok and s < base and s > 0)
    assert short_after - 64 <= MAX_PATIENCE + 8 + 4 + 2

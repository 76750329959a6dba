"""Signal metrics on synthetic signals."""

import math

import numpy as np
import pytest

from tribocell.signal import (DRIFT_AFC, afc, is_drifting, p2p, pass_drift, steady_afc, steady_mask,
                             steady_start)


def test_steady_rule():
    t = np.array([0, 0, 0.5, 0.999999999999, 1.0, 2.0, 3.0])
    sliding = np.array([False, False, True, True, True, True, True])
    assert steady_mask(t, sliding, 3).tolist() == [False, False, False, True, True, True, True]
    assert steady_start(2) == 1.0
    assert steady_start(1.5) == 0.75
    t1 = np.linspace(0, 1, 11)
    assert steady_mask(t1, np.ones(11, bool), 1)[t1 >= 0.5].all()
    assert not steady_mask(t1, np.ones(11, bool), 1)[t1 < 0.499].any()
    # ramp steps never count, even at t/T above the threshold
    assert not steady_mask([2.0], [False], 3).any()


def _half_period_pattern(periods):
    """Non-uniform sampling whose pattern repeats every half period."""
    pattern = np.array([0.0, 0.01, 0.03, 0.1, 0.22, 0.3, 0.41, 0.47])
    return np.concatenate([pattern + k / 2 for k in range(2 * periods)] + [[periods]])


def test_afc_of_sine_over_whole_periods_nonuniform():
    t = 1.0 + _half_period_pattern(2)
    c, a = 0.13, 0.05
    f = c + a * np.sin(2 * np.pi * t + 0.7)
    assert abs(afc(t, f, np.ones_like(t, bool)) - c) < 1e-12


def test_afc_is_exact_for_piecewise_linear_nonuniform():
    rng = np.random.default_rng(0)
    t = np.sort(np.concatenate([[1.0, 3.0], rng.uniform(1, 3, 200)]))
    f = 0.2 + 0.1 * (t - 2.0)  # mean over [1, 3] is 0.2
    assert abs(afc(t, f, np.ones_like(t, bool)) - 0.2) < 1e-12
    # a plain sample mean would be biased by the clustering: the trapezoid is not
    t2 = np.concatenate([np.linspace(1, 1.1, 100), [3.0]])
    g = t2.copy()
    assert abs(afc(t2, g, np.ones_like(t2, bool)) - 2.0) < 1e-12
    assert abs(np.mean(g) - 2.0) > 0.5


def test_afc_sine_generic_nonuniform_converges():
    rng = np.random.default_rng(1)
    t = np.sort(np.concatenate([[1.0, 3.0], rng.uniform(1, 3, 2000)]))
    f = 0.1 + 0.04 * np.sin(2 * np.pi * t)
    assert abs(afc(t, f, np.ones_like(t, bool)) - 0.1) < 1e-5


def test_afc_uses_only_masked_steps():
    t = np.linspace(0, 3, 301)
    f = np.where(t < 1, 5.0, 0.1)
    mask = steady_mask(t, np.ones_like(t, bool), 3)
    assert abs(afc(t, f, mask) - 0.1) < 1e-12


def test_p2p_of_sine():
    a = 0.05
    t = np.linspace(1, 3, 97)
    f = 0.1 + a * np.sin(2 * np.pi * t)
    h = t[1] - t[0]
    value = p2p(f, np.ones_like(t, bool))
    assert value <= 2 * a + 1e-15
    assert value >= 2 * a * math.cos(np.pi * h) - 1e-15  # sampling misses the peaks by ≤ h/2


def test_empty_and_single():
    assert math.isnan(afc([0.0, 1.0], [1.0, 2.0], [False, False]))
    assert math.isnan(p2p([1.0, 2.0], [False, False]))
    assert afc([1.0, 2.0], [0.3, 0.5], [False, True]) == 0.5
    assert p2p([0.3], [True]) == 0.0


@pytest.mark.parametrize("passes", [0.5, 1.0, 1.9, 2.0, 3.0])
def test_window_is_nonempty_for_any_passes(passes):
    t = np.linspace(0, passes, 65)
    assert steady_mask(t, np.ones_like(t, bool), passes).sum() >= 2


@pytest.mark.parametrize("phase", [0.0, 0.013, 0.031, 0.047])
def test_refined_p2p_of_a_coarsely_sampled_sine(phase):
    """16 samples per period miss the peaks of a sine by up to 2 % of 2a; the parabola
    through the extreme sample and its neighbours recovers 2a to O(h⁴) (closed form)."""
    a = 0.05
    t = np.arange(1.0, 3.0 + 1e-12, 1 / 16) + phase
    f = 0.1 + a * np.sin(2 * np.pi * t)
    mask = np.ones_like(t, bool)
    raw, refined = p2p(f, mask), p2p(f, mask, t)
    assert raw <= refined <= 2 * a + 1e-12
    assert 2 * a - refined < 1e-3 * 2 * a
    if phase:  # no sample on a peak: the samples alone are off by O(h²)
        assert 2 * a - refined < 0.05 * (2 * a - raw)


def test_refined_p2p_on_uneven_steps():
    """Cut-back steps make the spacing uneven; the refinement stays within the samples'
    bracket and converges like the uniform case."""
    rng = np.random.default_rng(3)
    t = np.sort(1.0 + 2.0 * rng.random(40))
    f = 0.2 + 0.03 * np.cos(2 * np.pi * t)
    mask = np.ones_like(t, bool)
    err_raw = 0.06 - p2p(f, mask)
    err_ref = 0.06 - p2p(f, mask, t)
    assert -1e-12 <= err_ref < 0.2 * err_raw


def test_refined_p2p_keeps_edge_and_flat_extremes():
    t = np.linspace(1.0, 2.0, 11)
    ramp = 0.1 + 0.01 * t  # extremes at the ends of the window: nothing to refine
    assert p2p(ramp, np.ones_like(t, bool), t) == pytest.approx(p2p(ramp, np.ones_like(t, bool)), abs=0)
    flat = np.full_like(t, 0.3)
    assert p2p(flat, np.ones_like(t, bool), t) == 0.0


def _sliding_signal(f, passes=3.0, per_pass=16, offset=0.0):
    # steps offset from whole passes end up to one step past ``passes`` (Config.slide_end)
    t = np.concatenate([[0.0, 0.0], np.arange(0.0, passes + 1e-12, 1.0 / per_pass) + offset])
    sliding = np.arange(t.size) >= 2
    return t, np.where(sliding, f(t), 0.0), sliding


@pytest.mark.parametrize("offset", [0.0, 0.021])
def test_pass_drift_of_closed_forms(offset):
    """Per-pass AFC and P2P over the last two whole passes: zero for a periodic signal
    (also with steps offset from whole passes), exactly k for a trend k·t, about 2β
    in P2P for an amplitude growing as 1 + β t."""
    per = lambda t: 0.2 + 0.05 * np.sin(2 * np.pi * t + 0.3)  # noqa: E731
    da, dp = pass_drift(*_sliding_signal(per, offset=offset), 3.0)
    assert abs(da) < 1e-12 and abs(dp) < 1e-12
    da, dp = pass_drift(*_sliding_signal(lambda t: per(t) + 0.004 * t, offset=offset), 3.0)
    assert da == pytest.approx(0.004, rel=1e-9) and abs(dp) < 1e-9
    beta = 0.05
    grow = lambda t: 0.2 + 0.05 * (1 + beta * t) * np.sin(2 * np.pi * t)  # noqa: E731
    da, dp = pass_drift(*_sliding_signal(grow, per_pass=48, offset=offset), 3.0)
    assert dp == pytest.approx(2 * 0.05 * beta, rel=0.02) and abs(da) < 1e-3 * 0.05


def test_pass_drift_needs_two_whole_passes():
    per = lambda t: 0.2 + 0.05 * np.sin(2 * np.pi * t)  # noqa: E731
    assert all(math.isnan(x) for x in pass_drift(*_sliding_signal(per, passes=2.0), 2.0))
    t, f, s = _sliding_signal(per)
    assert all(math.isnan(x) for x in pass_drift(t[:2], f[:2], s[:2], 3.0))  # stopped in its ramp
    t, f, s = _sliding_signal(per, passes=2.9)  # a run of 3 passes stopped at 2.9
    assert all(math.isnan(x) for x in pass_drift(t, f, s, 3.0))
    t, f, s = _sliding_signal(per, passes=4.5)  # the last whole passes of 4.5: [2, 3] and [3, 4]
    f = np.where(t > 4.0, f + 1.0, f)
    assert abs(pass_drift(t, f, s, 4.5)[0]) < 1e-12


def test_drift_verdict_is_relative_to_the_signal():
    afc_value, p2p_value = 0.2, 0.1
    limit = DRIFT_AFC * (afc_value + p2p_value)
    assert is_drifting(afc_value, p2p_value, 1.5 * limit, 0.0)
    assert not is_drifting(afc_value, p2p_value, 0.5 * limit, 0.0)
    assert not is_drifting(afc_value, p2p_value, math.nan, math.nan)


def test_a_later_window_leaves_a_long_transient_out():
    """``loading.steady_from``: the window starts there; a signal that climbs for two
    passes and is periodic after gives the periodic mean and no drift from 2 on, and
    both from the default start at 1."""
    per = lambda t: 0.2 + 0.05 * np.sin(2 * np.pi * t)  # noqa: E731
    f = lambda t: per(t) + 0.1 * np.minimum(t, 2.0)  # noqa: E731
    t, m, s = _sliding_signal(f, passes=4.0)
    assert steady_mask(t, s, 4.0, 2.0).sum() == (s & (t >= 2.0)).sum()
    assert steady_start(4.0, 2.0) == 2.0 and steady_start(4.0) == 1.0
    assert steady_afc(t, m, s, 4.0, start=2.0) == pytest.approx(0.4, abs=1e-12)
    assert steady_afc(t, m, s, 4.0) < 0.4 - 0.01
    assert max(abs(x) for x in pass_drift(t, m, s, 4.0, 2.0)) < 1e-12
    t3, m3, s3 = _sliding_signal(f, passes=3.0)  # to 3 only: [1, 2] still climbs
    assert pass_drift(t3, m3, s3, 3.0)[0] == pytest.approx(0.05, rel=1e-9)  # means 0.35 then 0.4

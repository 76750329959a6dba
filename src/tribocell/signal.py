"""Friction-signal metrics (SPEC §4): steady window, AFC, P2P.

The MFC is dimensionless; time is the normalized time t/T (passes, T = W / v̄).

Transient rule: the first pass (stick-to-slip build-up) is left out. With
``passes ≥ 2`` the steady part is the sliding steps with t/T ≥ 1; with fewer passes
it is the second half of the sliding, t/T ≥ passes / 2; ``loading.steady_from`` sets
the start instead (a transient that outlasts the first pass, :func:`pass_drift`). It
ends at t/T = passes (a run whose knots follow its particle slides up to one base step
past it, to end on the grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: slack on t/T comparisons so that a step at t/T = 1 − 1e-12 counts as t/T = 1
_TOL = 1e-9


def steady_start(passes: float, start: float | None = None) -> float:
    """t/T from which the signal counts as steady: ``start`` (``loading.steady_from``)
    where given, else the rule of the module docstring."""
    if start is not None:
        return float(start)
    return 1.0 if passes >= 2 else 0.5 * passes


def steady_mask(t_over_T, sliding, passes: float, start: float | None = None) -> np.ndarray:
    """Boolean mask of the steady steps (see the module docstring; ``start`` as in
    :func:`steady_start`), up to t/T = passes: a run whose knots follow its particle ends
    on the step grid, up to one base step past it (``Config.slide_end``)."""
    t = np.asarray(t_over_T, dtype=float)
    return np.asarray(sliding, dtype=bool) & (t >= steady_start(passes, start) - _TOL) & (t <= passes + _TOL)


def afc(t_over_T, mfc, mask, start: float | None = None, sliding=None, end: float | None = None) -> float:
    """Average friction coefficient: trapezoidal time average of MFC over ``mask``.

    Steps may be non-uniform. The masked steps are taken as one interval from the
    first to the last; a single step gives its value, none gives NaN.

    With ``sliding`` (the mask of the sliding steps), ``start`` and ``end`` (t/T) make
    the interval begin at ``start`` and stop at ``end`` themselves where no step falls
    on them: the MFC there is interpolated linearly between the sliding steps either
    side. The average then runs over whole periods also when the steps are offset from
    t/T = 1 (a master mesh that follows its particle, theory §10), so that a periodic
    signal gives the same average wherever its steps fall.
    """
    mask = np.asarray(mask, dtype=bool)
    t_all, f_all = np.asarray(t_over_T, dtype=float), np.asarray(mfc, dtype=float)
    t, f = t_all[mask], f_all[mask]
    if f.size and sliding is not None:
        sliding = np.asarray(sliding, dtype=bool)
        idx = np.flatnonzero(mask)
        i0, i1 = idx[0], idx[-1]
        if start is not None and i0 > 0 and sliding[i0 - 1] and t_all[i0 - 1] < start < t[0] - _TOL:
            t, f = np.concatenate([[start], t]), np.concatenate([[_between(t_all, f_all, i0 - 1, start)], f])
        if end is not None and i1 + 1 < t_all.size and sliding[i1 + 1] and t[-1] + _TOL < end < t_all[i1 + 1]:
            t, f = np.append(t, end), np.append(f, _between(t_all, f_all, i1, end))
    if f.size == 0:
        return math.nan
    span = t[-1] - t[0]
    if f.size == 1 or span <= 0:
        return float(np.mean(f))
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)) / span)


def steady_afc(t_over_T, mfc, sliding, passes: float, mask=None, start: float | None = None) -> float:
    """The AFC of a run of ``passes`` (SPEC §4): :func:`afc` over its steady window,
    t/T from :func:`steady_start` to ``passes``, interpolated at both ends (``mask``: the
    steady steps where the caller has them, else :func:`steady_mask`)."""
    if mask is None:
        mask = steady_mask(t_over_T, sliding, passes, start)
    return afc(t_over_T, mfc, mask, steady_start(passes, start), sliding, passes)


def _between(t, f, i: int, x: float) -> float:
    """f at x ∈ [t_i, t_{i+1}], linearly interpolated."""
    return float(f[i] + (f[i + 1] - f[i]) * (x - t[i]) / (t[i + 1] - t[i]))


def p2p(mfc, mask, t_over_T=None) -> float:
    """Peak-to-peak MFC, max − min over ``mask``; NaN when no step is masked.

    Without ``t_over_T`` it is the max − min of the samples. With it, each extreme is
    refined by the vertex of the parabola through the extreme sample and its two
    neighbours in the masked sequence (:func:`peak_value`): a smooth signal sampled at
    spacing h has its peaks missed by O(h²) in the samples, by O(h³) after refinement,
    so the P2P no longer jitters with where the steps happen to fall.
    """
    m = np.asarray(mask, dtype=bool)
    f = np.asarray(mfc, dtype=float)[m]
    if not f.size:
        return math.nan
    if t_over_T is None:
        return float(f.max() - f.min())
    t = np.asarray(t_over_T, dtype=float)[m]
    return peak_value(t, f, int(np.argmax(f))) + peak_value(t, -f, int(np.argmax(-f)))


def peak_value(t, f, i: int) -> float:
    """The maximum of ``f`` near its sample ``i``, from the parabola through i − 1, i, i + 1.

    The sample itself where ``i`` is at either end, the parabola is not concave, or
    its vertex falls outside [t_{i−1}, t_{i+1}].
    """
    if i == 0 or i == len(f) - 1:
        return float(f[i])
    (t0, t1, t2), (f0, f1, f2) = t[i - 1 : i + 2], f[i - 1 : i + 2]
    if not (t0 < t1 < t2):
        return float(f[i])
    d01, d12 = (f1 - f0) / (t1 - t0), (f2 - f1) / (t2 - t1)
    c = (d12 - d01) / (t2 - t0)  # second divided difference: half the curvature
    if not c < 0:
        return float(f1)
    tv = 0.5 * (t0 + t1) - d01 / (2.0 * c)
    if not t0 <= tv <= t2:
        return float(f1)
    return float(max(f1, f0 + d01 * (tv - t0) + c * (tv - t0) * (tv - t1)))


#: a signal whose last two whole passes differ by more than these fractions of
#: |AFC| + P2P (in AFC and in P2P) is still drifting: :func:`is_drifting`
DRIFT_AFC, DRIFT_P2P = 0.01, 0.05


def pass_drift(t_over_T, mfc, sliding, passes: float, start: float | None = None) -> tuple[float, float]:
    """(AFC, P2P) of the last whole pass of the steady window minus those of the pass
    before it, each over its own pass (:func:`afc` interpolated at both ends, :func:`p2p`
    refined). A signal that is periodic in the window gives zeros; a transient that
    outlasts the first pass shows as a drift. NaN where the window, up to the last
    sliding step reached, holds fewer than two whole passes (``start`` as in
    :func:`steady_start`; the passes are counted from it)."""
    t = np.asarray(t_over_T, dtype=float)
    sliding = np.asarray(sliding, dtype=bool)
    start = steady_start(passes, start)
    if not sliding.any():
        return math.nan, math.nan
    reached = min(passes, float(t[sliding].max()))
    end = math.floor(reached - start + _TOL) + start  # the end of the last whole pass
    if end - 2.0 < start - _TOL:
        return math.nan, math.nan
    values = []
    for a in (end - 2.0, end - 1.0):
        m = sliding & (t >= a - _TOL) & (t <= a + 1.0 + _TOL)
        values.append((afc(t, mfc, m, a, sliding, a + 1.0), p2p(mfc, m, t)))
    (a0, p0), (a1, p1) = values
    return a1 - a0, p1 - p0


def is_drifting(afc_value: float, p2p_value: float, afc_drift: float, p2p_drift: float) -> bool:
    """Whether the last two whole passes differ by more than ``DRIFT_AFC`` (in AFC) or
    ``DRIFT_P2P`` (in P2P) of |AFC| + P2P; False where a drift is NaN."""
    scale = abs(afc_value) + p2p_value
    return bool(abs(afc_drift) > DRIFT_AFC * scale or abs(p2p_drift) > DRIFT_P2P * scale)


def summarize(result) -> dict:
    """``{"afc", "p2p", "p2p_samples", "afc_drift", "p2p_drift", "drifting", "n_steady",
    "steady_from"}`` of a :class:`~tribocell.result.Result`.

    ``p2p`` refines the extremes between the steps (:func:`p2p` with the times),
    ``p2p_samples`` is the plain max − min of the steady steps; the drifts are those of
    :func:`pass_drift`, ``drifting`` the verdict of :func:`is_drifting`.
    """
    passes, start = result.config.loading.passes, result.config.loading.steady_from
    t = result.steps["t_over_T"]
    mfc = result.steps["mfc"]
    mask = steady_mask(t, result.sliding, passes, start)
    afc_drift, p2p_drift = pass_drift(t, mfc, result.sliding, passes, start)
    afc_value, p2p_value = steady_afc(t, mfc, result.sliding, passes, mask, start), p2p(mfc, mask, t)
    return {
        "afc": afc_value,
        "p2p": p2p_value,
        "p2p_samples": p2p(mfc, mask),
        "afc_drift": afc_drift,
        "p2p_drift": p2p_drift,
        "drifting": is_drifting(afc_value, p2p_value, afc_drift, p2p_drift),
        "n_steady": int(mask.sum()),
        "steady_from": steady_start(passes, start),
    }


# --- superposition predictor (SPEC §5 item 5) ---------------------------------------
#
# f_approx(t) = f̄ + f̃_asp(t) + f̃_par(t + s(α) T): f̄ the AFC of the unilateral
# homogeneous cell, f̃_asp the oscillating part of the bilateral cell without particle,
# f̃_par that of the unilateral cell with the particle at α = 0.
#
# Shift convention. α runs over one cell width: the centre is at x = W/2 (1 + α), so
# α = −1 and α = +1 are a full width W apart (the same cell). A particle moved by
# ΔX = αW/2 in the sliding direction reaches a given position over the slave's texture
# a time ΔX / v̄ = αT/2 earlier than the particle at α = 0; its signal is the α = 0
# signal advanced by that time:
#
#     f̃_par,α(t) = f̃_par,0(t + s T),   s = direction · α / 2   (in periods)
#
# (direction = −1 for sliding to the left). SPEC §5 writes the shift as "t + αT"; we
# read α there in the same units as everywhere else, a full period per Δα = 2, which
# makes the prediction at α = −1 and α = +1 differ by exactly one period T of the
# periodic f̃_par: they coincide, as the cells do.


@dataclass(frozen=True)
class PeriodicSignal:
    """The oscillating part of a steady signal, folded onto one period.

    ``phase`` ∈ [0, 1) (sorted, t/T mod 1), ``values`` = signal − ``mean``, where
    ``mean`` is the period average of the periodic piecewise-linear interpolant.
    Calling it evaluates the interpolant at any t/T (periodically).
    """

    phase: np.ndarray
    values: np.ndarray
    mean: float

    def __call__(self, t_over_T) -> np.ndarray:
        t = np.mod(np.asarray(t_over_T, dtype=float), 1.0)
        return np.interp(t, self.phase, self.values, period=1.0)


def periodic_part(t_over_T, signal, min_span: float = 1.0) -> PeriodicSignal:
    """Fold a steady signal onto one period and remove its period mean.

    The samples must cover at least ``min_span`` periods (default one full period);
    samples at the same phase (several periods) are averaged. Steps may be non-uniform.
    """
    t = np.asarray(t_over_T, dtype=float)
    f = np.asarray(signal, dtype=float)
    if t.shape != f.shape or t.ndim != 1:
        raise ValueError("t_over_T and signal must be 1-D arrays of the same length")
    ok = np.isfinite(t) & np.isfinite(f)
    t, f = t[ok], f[ok]
    if t.size < 2 or t.max() - t.min() < min_span - _TOL:
        span = t.max() - t.min() if t.size else 0.0
        raise ValueError(f"the steady signal spans {span:.4g} periods; at least {min_span:g} needed")
    phase = np.round(np.mod(t, 1.0), 12) % 1.0
    uniq, inverse = np.unique(phase, return_inverse=True)
    folded = np.bincount(inverse, weights=f) / np.bincount(inverse)
    # period mean of the periodic linear interpolant (closing segment included)
    xp = np.append(uniq, uniq[0] + 1.0)
    fp = np.append(folded, folded[0])
    mean = float(np.sum(0.5 * (fp[1:] + fp[:-1]) * np.diff(xp)))
    return PeriodicSignal(phase=uniq, values=folded - mean, mean=mean)


def alpha_shift(alpha, direction: int = 1):
    """Time shift s (in periods) of the particle signal for position α: direction · α / 2."""
    return direction * np.asarray(alpha, dtype=float) / 2.0


def superpose(f_bar: float, asperity: PeriodicSignal, particle: PeriodicSignal, alpha: float,
              t_over_T, direction: int = 1) -> np.ndarray:
    """Predicted MFC at ``t_over_T``: f̄ + f̃_asp(t) + f̃_par(t + sT), s = direction·α/2."""
    t = np.asarray(t_over_T, dtype=float)
    return f_bar + asperity(t) + particle(t + alpha_shift(alpha, direction))


def superpose_p2p(asperity: PeriodicSignal, particle: PeriodicSignal, alphas,
                  direction: int = 1) -> np.ndarray:
    """Predicted P2P-MFC for each α (f̄ does not matter).

    Exact for the piecewise-linear interpolants: the extremes of their sum lie on the
    union of both sets of breakpoints.
    """
    out = []
    for a in np.atleast_1d(np.asarray(alphas, dtype=float)):
        s = float(alpha_shift(a, direction))
        points = np.concatenate([asperity.phase, np.mod(particle.phase - s, 1.0)])
        f = asperity(points) + particle(points + s)
        out.append(float(f.max() - f.min()))
    return np.array(out)

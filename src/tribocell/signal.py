"""Friction-signal metrics (SPEC §4): steady window, AFC, P2P.

The MFC is dimensionless; time is the normalized time t/T (passes, T = W / v̄).

Transient rule: the first pass (stick-to-slip build-up) is left out. With
``passes ≥ 2`` the steady part is the sliding steps with t/T ≥ 1; with fewer passes
it is the second half of the sliding, t/T ≥ passes / 2.
"""

from __future__ import annotations

import math

import numpy as np

#: slack on t/T comparisons so that a step at t/T = 1 − 1e-12 counts as t/T = 1
_TOL = 1e-9


def steady_start(passes: float) -> float:
    """t/T from which the signal counts as steady."""
    return 1.0 if passes >= 2 else 0.5 * passes


def steady_mask(t_over_T, sliding, passes: float) -> np.ndarray:
    """Boolean mask of the steady steps (see the module docstring)."""
    t = np.asarray(t_over_T, dtype=float)
    return np.asarray(sliding, dtype=bool) & (t >= steady_start(passes) - _TOL)


def afc(t_over_T, mfc, mask) -> float:
    """Average friction coefficient: trapezoidal time average of MFC over ``mask``.

    Steps may be non-uniform. The masked steps are taken as one interval from the
    first to the last; a single step gives its value, none gives NaN.
    """
    mask = np.asarray(mask, dtype=bool)
    t = np.asarray(t_over_T, dtype=float)[mask]
    f = np.asarray(mfc, dtype=float)[mask]
    if f.size == 0:
        return math.nan
    span = t[-1] - t[0]
    if f.size == 1 or span <= 0:
        return float(np.mean(f))
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)) / span)


def p2p(mfc, mask) -> float:
    """Peak-to-peak MFC, max − min over ``mask``; NaN when no step is masked."""
    f = np.asarray(mfc, dtype=float)[np.asarray(mask, dtype=bool)]
    return float(f.max() - f.min()) if f.size else math.nan


def summarize(result) -> dict:
    """``{"afc", "p2p", "n_steady", "steady_from"}`` of a :class:`~tribocell.result.Result`."""
    passes = result.config.loading.passes
    t = result.steps["t_over_T"]
    mfc = result.steps["mfc"]
    mask = steady_mask(t, result.sliding, passes)
    return {
        "afc": afc(t, mfc, mask),
        "p2p": p2p(mfc, mask),
        "n_steady": int(mask.sum()),
        "steady_from": steady_start(passes),
    }

"""The record a single run produces: one row per converged step.

Units (SPEC §3): lengths µm, time µs, force per unit depth N/m (= MPa·µm).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: per-step columns, in the order they are written to ``result.nc``
STEP_FIELDS = (
    "time",  # µs, t = U / v (0 during the pressure ramp)
    "t_over_T",  # passes, t / T with T = W / v
    "slide",  # U, µm, horizontal displacement of the master top
    "normal_disp",  # V, µm, vertical displacement of the master top
    "fx",  # N/m, tangential force on the master top (per unit depth)
    "fy",  # N/m, normal (compressive) force on the master top
    "mfc",  # fx / fy
    "newton_iterations",  # Newton iterations of the step (all augmentations)
    "contact_fraction",  # fraction of the period in contact
    "pressure",  # MPa, applied macroscopic pressure at the step
    "dissipation",  # N/m·µm, frictional work dissipated at the interface in the step
    "regularized",  # 1 where the step was solved with inertia regularization, else 0
    "relaxed",  # 1 where the step was reached by a snap relaxation at fixed slide, else 0
    "penetration",  # µm, depth of the deepest contact point in the slave (0: none inside)
    # points of the step's active contact nodes whose closest point on the slave jumped
    # to another part of it in the step's attempts (theory §5.12); −1: not recorded
    "projection_jumps",
    # 1 where the piercing guard was on in the step (solver.piercing_guard, or switched on
    # as the last resort by solver.piercing_guard_fallback, theory §5.11), else 0
    "guarded",
)


@dataclass
class Result:
    """Outcome of :func:`tribocell.simulate.simulate`.

    ``steps`` maps each name in :data:`STEP_FIELDS` to a 1-D array (one entry per
    converged step; the pressure-ramp steps come first with ``slide == 0``).
    ``sliding`` is a boolean mask of the sliding steps. ``status`` is ``"converged"``
    or the reason the run stopped early; whatever converged before is kept.
    """

    config: object  # tribocell.config.Config (resolved)
    steps: dict[str, np.ndarray]
    sliding: np.ndarray
    status: str = "converged"
    wall_seconds: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    snapshots: dict[str, np.ndarray] = field(default_factory=dict)
    #: solver diagnostics not written per step (e.g. Newton residual histories)
    diagnostics: dict = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def n_steps(self) -> int:
        return int(len(self.steps["time"]))

    def __getitem__(self, name: str) -> np.ndarray:
        return self.steps[name]

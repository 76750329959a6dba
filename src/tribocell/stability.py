"""Is a sliding state stable? Its lowest vibration modes, as it stands and with the
interface in full slip (docs/theory.md §7.10).

A step that cannot be passed even at the minimum step is either a numerical failure
(Newton cycling between contact states near a solution that exists) or a snap: the
quasi-static path ends because the state is unstable, and inertia must carry the cell
over in a time shorter than the sliding can resolve. The two are told apart by the
generalized eigenproblems of the tangent and the mass matrix at the last converged state,

    K φ = ω² M φ   and   K_slip φ = ω² M φ,

K with the contact states as they are, K_slip with every active contact node held in
slip (the state the sliding drives the interface towards: stick only adds the
tangential penalty stiffness). A state stable with K but not with K_slip holds only
while its stick nodes hold: a stick-slip snap once they let go. A mode with
Re ω² < 0 grows like exp(t/τ), τ = 1/√(−ω²): with the scaled density ρ of the inertia
regularization, τ ∝ √ρ. The tangents are not symmetric (friction), so ω² may be
complex; the smallest real part among the modes nearest zero is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .units import density_to_internal


@dataclass(frozen=True)
class Stability:
    """The lowest modes of a sliding state (theory eq. 7.10)."""

    omega2: float  # 1/µs², real part of the lowest generalized eigenvalue of (K_slip, M)
    omega2_held: float  # 1/µs², the same with the contact states as they are (stick nodes sticking)
    density: float  # kg/m³, the density M was built with
    x: float  # µm, where the full-slip mode is largest on the contact surface (deformed, in [0, W))
    n_slip: int  # active contact nodes (all held in slip for omega2)
    n_stick: int  # of them, sticking in the state itself

    @property
    def unstable(self) -> bool:
        """True when the state is unstable in full slip (a stick-slip snap, or worse)."""
        return self.omega2 < 0.0

    @property
    def unstable_held(self) -> bool:
        """True when the state is unstable even with its stick nodes sticking."""
        return self.omega2_held < 0.0

    @property
    def kind(self) -> str:
        """The verdict: "snap" (unstable as it stands), "stick-slip" (held only by its
        stick nodes) or "numerical" (no unstable mode)."""
        return "snap" if self.unstable_held else "stick-slip" if self.unstable else "numerical"

    @property
    def growth_time(self) -> float:
        """µs, e-folding time 1/√(−ω²) of the full-slip mode (inf when stable)."""
        return 1.0 / np.sqrt(-self.omega2) if self.unstable else np.inf

    def describe(self, min_dt: float | None = None) -> str:
        """One clause for a failure message; ``min_dt`` (µs): the duration of the minimum step."""
        if self.kind == "numerical":
            return (f"no unstable mode, with the contact states as they are or in full slip (lowest ω² "
                    f"{self.omega2_held:.3g} and {self.omega2:.3g} µs⁻²): a numerical failure, not a snap")
        mode = (f"with its {self.n_slip} contact nodes in full slip a mode grows in τ = {self.growth_time:.3g} µs "
                f"at ρ = {self.density:.3g} kg/m³ (τ ∝ √ρ), largest on the contact surface at x = {self.x:.4g} µm")
        if self.kind == "snap":
            s = f"the state is unstable even as it stands (lowest ω² = {self.omega2_held:.3g} µs⁻²)"
            if self.unstable:
                s += f"; {mode}"
            s += ": a snap"
        else:
            s = (f"the sliding state is stable only while its {self.n_stick} stick nodes hold: {mode}: "
                 f"a stick-slip snap")
        if min_dt is not None:
            s += f" (the minimum step lasts {min_dt:.3g} µs)"
        return s


def _lowest(K, M, n_modes):
    """(real part of the lowest of the n_modes eigenvalues of (K, M) nearest 0, its vector)."""
    w, V = spla.eigs(K.tocsc(), k=min(n_modes, K.shape[0] - 2), M=M, sigma=0.0, which="LM")
    i = int(np.argmin(w.real))
    return float(w[i].real), V[:, i].real


def sliding_stability(model, q, U, p, cs, density: float, direction: float = 1.0, n_modes: int = 6) -> Stability | None:
    """The lowest modes of (K, M) and (K_slip, M) at the state (q, U, p, cs); None when ARPACK fails.

    ``density`` in kg/m³ (it only scales ω²: ω² ρ is a property of the state);
    ``direction``: the slip sign of active nodes that carry no shear yet. ``cs`` is not
    changed.
    """
    state = cs.copy()
    ev = model.evaluate(q, U, p, state)
    c = ev.contact
    sgn = np.where(c.t != 0.0, np.sign(c.t), np.sign(direction) or 1.0)
    state.frozen = (c.active.copy(), np.zeros_like(c.stick), sgn)
    K = model.evaluate(q, U, p, state).K
    M = sp.csc_matrix(sp.csr_matrix((model.mass_data(density_to_internal(density)), model.indices,
                                     model.indptr), shape=K.shape))
    try:
        w_held, _ = _lowest(ev.K, M, n_modes)
        w, v = _lowest(K, M, n_modes)
    except (spla.ArpackNoConvergence, spla.ArpackError, RuntimeError):
        return None
    # where on the contact surface the mode is largest (its master quadrature points)
    con = model.contact
    um, _ = con._surface_dofs(model.expand(v, 0.0))
    amp = np.hypot(*np.einsum("qa,qak->qk", con.Nm, um[con.im]).T)
    j = int(np.argmax(amp))
    us, _ = con._surface_dofs(model.expand(q, U))
    x = (con.A0[j, 0] + con.Nm[j] @ us[con.im[j], 0]) % model.W  # deformed position in the cell
    return Stability(w, w_held, float(density), float(x), int(c.active.sum()), int(c.stick.sum()))

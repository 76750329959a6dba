"""Is a sliding state stable? The lowest vibration mode with the interface in full slip
(docs/theory.md §7.10).

A step that cannot be passed even at the minimum step is either a numerical failure
(Newton cycling between contact states near a solution that exists) or a snap: the
quasi-static path ends because the state is unstable, and inertia must carry the cell
over in a time shorter than the sliding can resolve. The two are told apart by the
generalized eigenproblem of the tangent and the mass matrix,

    K_slip φ = ω² M φ,

where K_slip is the consistent tangent at the last converged state with every active
contact node held in slip (the softest contact state the sliding drives the interface
towards; stick only adds the tangential penalty stiffness). A mode with Re ω² < 0
grows like exp(t/τ), τ = 1/√(−ω²): with the scaled density ρ of the inertia
regularization, τ ∝ √ρ. K_slip is not symmetric (friction), so ω² may be complex;
the mode with the smallest real part among those nearest zero is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .units import density_to_internal


@dataclass(frozen=True)
class Stability:
    """The lowest mode of a sliding state (theory eq. 7.10)."""

    omega2: float  # 1/µs², real part of the lowest generalized eigenvalue of (K_slip, M)
    density: float  # kg/m³, the density M was built with
    x: float  # µm, where the mode is largest on the contact surface (deformed, in [0, W))
    n_slip: int  # active contact nodes (all held in slip)

    @property
    def unstable(self) -> bool:
        return self.omega2 < 0.0

    @property
    def growth_time(self) -> float:
        """µs, e-folding time 1/√(−ω²) of an unstable mode (inf when stable)."""
        return 1.0 / np.sqrt(-self.omega2) if self.unstable else np.inf

    def describe(self, min_dt: float | None = None) -> str:
        """One clause for a failure message; ``min_dt`` (µs): the duration of the minimum step."""
        if not self.unstable:
            return (f"no unstable mode with the interface in full slip (lowest ω² = {self.omega2:.3g} µs⁻²): "
                    f"a numerical failure, not a snap")
        s = (f"the sliding state is unstable: with its {self.n_slip} contact nodes in full slip the "
             f"tangent has a mode growing in τ = {self.growth_time:.3g} µs at ρ = {self.density:.3g} kg/m³ "
             f"(τ ∝ √ρ), largest on the contact surface at x = {self.x:.4g} µm: a snap")
        if min_dt is not None:
            s += f" (the minimum step lasts {min_dt:.3g} µs)"
        return s


def sliding_stability(model, q, U, p, cs, density: float, direction: float = 1.0, n_modes: int = 6) -> Stability | None:
    """The lowest mode of (K_slip, M) at the state (q, U, p, cs); None when ARPACK fails.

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
    M = sp.csr_matrix((model.mass_data(density_to_internal(density)), model.indices, model.indptr),
                      shape=K.shape)
    k = min(n_modes, K.shape[0] - 2)
    try:
        w, V = spla.eigs(K.tocsc(), k=k, M=M.tocsc(), sigma=0.0, which="LM")
    except (spla.ArpackNoConvergence, spla.ArpackError, RuntimeError):
        return None
    i = int(np.argmin(w.real))
    # where on the contact surface the mode is largest (its master quadrature points)
    con = model.contact
    um, _ = con._surface_dofs(model.expand(V[:, i].real, 0.0))
    amp = np.hypot(*np.einsum("qa,qak->qk", con.Nm, um[con.im]).T)
    j = int(np.argmax(amp))
    us, _ = con._surface_dofs(model.expand(q, U))
    x = (con.A0[j, 0] + con.Nm[j] @ us[con.im[j], 0]) % model.W  # deformed position in the cell
    return Stability(float(w[i].real), float(density), float(x), int(c.active.sum()))

"""The unit system of tribocell, stated once.

Internally and in every input and output: lengths in µm, stresses and moduli in MPa,
time in µs. Derived units follow without factors:

* velocity: µm/µs = m/s (so ``loading.velocity`` in m/s is used as is);
* force per unit depth (2-D plane strain): MPa · µm = 1e6 N/m² · 1e-6 m = N/m;
* energy per unit depth: N/m · µm = 1e-6 J/m = µJ/m;
* mass density: MPa · µs² / µm² (see :func:`density_to_internal`).

The only input given in other units is the density (kg/m³), converted explicitly.
Unit strings in :data:`UNITS` follow UDUNITS spelling (``um``, ``us``) so that netCDF
tools understand them.
"""

from __future__ import annotations

#: written as the ``units`` attribute of every result file
UNIT_SYSTEM = (
    "length um, stress MPa, time us; velocity m/s = um/us; "
    "force per unit depth N/m = MPa um; energy per unit depth uJ/m = N/m um"
)

#: unit of every per-step column of :data:`tribocell.result.STEP_FIELDS`
UNITS = {
    "time": "us",
    "t_over_T": "1",  # passes: t / T, T = W / v
    "slide": "um",
    "normal_disp": "um",
    "fx": "N m-1",
    "fy": "N m-1",
    "mfc": "1",
    "newton_iterations": "1",
    "regularized": "1",
    "relaxed": "1",
    "guarded": "1",
    "projection_jumps": "1",
    "contact_fraction": "1",
    "penetration": "um",
    "pressure": "MPa",
    "dissipation": "uJ m-1",
}

#: 1 kg/m³ expressed in MPa·µs²/µm²
KG_PER_M3 = 1e-6


def density_to_internal(rho_kg_m3: float) -> float:
    """Convert a mass density from kg/m³ to the internal unit MPa·µs²/µm².

    The internal unit follows from ρ·a = div σ with a in µm/µs² and div σ in MPa/µm:
    [ρ] = MPa·µs²/µm². In SI, 1 MPa = 1e6 kg/(m·s²), so

        1 MPa·µs²/µm² = 1e6 kg/(m·s²) · (1e-6 s)² / (1e-6 m)²
                      = 1e6 kg/(m·s²) · 1e-12 s² / 1e-12 m² = 1e6 kg/m³,

    hence ρ_internal = ρ[kg/m³] · 1e-6. Example: 1e-6 kg/m³ (the scaled density of
    the literature) is 1e-12 MPa·µs²/µm².
    """
    return float(rho_kg_m3) * KG_PER_M3

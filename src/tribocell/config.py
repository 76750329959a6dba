"""Validated run configuration: the TOML tables of SPEC §7, defaults of SPEC §3.

Units (see :mod:`tribocell.units`): lengths µm, moduli and pressures MPa, velocity m/s
(= µm/µs), density kg/m³ (converted by :func:`tribocell.units.density_to_internal`).

Every model forbids unknown keys and is immutable; ``Config()`` is the default cell.
Validation is strict about types (a string or a bool where a number belongs is an
error, not a silent conversion) and happens entirely before any computation.

Two coordinates the core relies on, fixed here:

* particle centre: ``x = W/2 · (1 + alpha)`` (alpha = ±1 on the lateral boundaries),
  ``y = PARTICLE_BASE_HEIGHT + shift`` above the master's mean contact line;
* texture amplitude ``A = √2 · rms`` about the body's mean contact line.
"""

from __future__ import annotations

import math
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser, as the tomli package
    import tomli as tomllib
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import tomli_w
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

#: µm, default height of the particle centre above the master's mean contact line
PARTICLE_BASE_HEIGHT = 0.3
#: default particle size: volume fraction of the default master cell (W = 1, H = 0.6)
DEFAULT_VF = 0.25
#: µm, radius of the default particle; kept when W or H change unless vf is given
DEFAULT_PARTICLE_RADIUS = math.sqrt(DEFAULT_VF * 1.0 * 0.6 / math.pi)
#: reference cell and meshes for the element-scaling rule of :meth:`Config.resolve`
REFERENCE_WIDTH = 1.0
REFERENCE_HEIGHT = 0.6
#: reference meshes [vertical, horizontal] at W = 1 µm, H = 0.6 µm. SPEC §3 gives the master
#: [45, 27] "or finer"; with 27 elements across the period the default cell stalls at
#: U ≈ 0.25 W (MFC 0.19, still rising); with 54 the homogeneous cell slides (steady MFC
#: 0.4 % above the extrapolated limit) but the composite cell with the default particle
#: (MR 8) crushes the thin matrix layer between particle and slave peak at U ≈ 0.13 W;
#: with 81 the homogeneous cell is within 0.2 % of the limit and both composite cells
#: (unilateral, bilateral) complete three passes, within 0.3 % in P2P of [45, 108]
#: (docs/verification.md §4.1, §6), so the master default is three times as fine
#: horizontally. SPEC's
#: slave [4, 3] is too stiff under the peak: its steady MFC is 7 % above that of [8, 12],
#: and [8, 12] and [12, 18] agree to 0.6 % (docs/verification.md §4.1) at almost the same
#: cost (the slave has few dofs), so the slave default is [12, 18].
DEFAULT_ELEMENTS = {"slave": (12, 18), "master": (45, 81)}

Material = Literal["ogden_type", "neo_hookean"]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Count = Annotated[int, Field(ge=1)]
# TOML gives arrays as lists: the one place where a list is coerced (to a tuple)
Elements = Annotated[tuple[Count, Count] | None, Field(strict=False)]


class ConfigError(ValueError):
    """A config that cannot be used; the message names every bad key."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class Texture(_Model):
    """Periodic profile of a body's contact surface (period = cell width)."""

    rms: NonNegative = 0.0  # µm; amplitude √2·rms; 0 = flat
    kind: Literal["sinusoid"] = "sinusoid"

    @property
    def amplitude(self) -> float:
        """µm, half the peak-to-valley height of the sinusoid."""
        return math.sqrt(2.0) * self.rms


class Particle(_Model):
    """Circular inclusion perfectly bonded to the master matrix."""

    mr: Positive  # G_particle / G_master; K/G as the matrix's bulk_ratio
    alpha: Annotated[float, Field(ge=-1, le=1)] = 0.0  # x = W/2 (1 + alpha)
    shift: float = 0.0  # µm, d; > 0 moves the centre away from the interface
    vf: Annotated[float, Field(gt=0, lt=1)] | None = None  # area fraction πr²/(W·H)
    radius: Positive | None = None  # µm
    material: Material | None = None  # None: as the master matrix

    @model_validator(mode="after")
    def _one_size(self) -> Particle:
        if self.vf is not None and self.radius is not None:
            raise ValueError("give vf or radius, not both")
        return self

    def radius_in(self, width: float, height: float) -> float:
        """µm, the radius in a master cell of ``width`` × ``height`` µm."""
        if self.radius is not None:
            return self.radius
        if self.vf is not None:
            return math.sqrt(self.vf * width * height / math.pi)
        return DEFAULT_PARTICLE_RADIUS

    def centre(self, width: float) -> tuple[float, float]:
        """µm, (x, y) with y above the master's mean contact line (before wrapping)."""
        return 0.5 * width * (1.0 + self.alpha), PARTICLE_BASE_HEIGHT + self.shift


def _above_two_thirds(k_over_g: float) -> float:
    if not k_over_g > 2 / 3:
        raise ValueError("must be > 2/3 (K/G ≤ 2/3 makes the Lamé λ = K − 2G/3 ≤ 0)")
    return k_over_g


class Body(_Model):
    """One body of the cell; ``height`` is measured from its texture mean line."""

    height: Positive = 0.6  # µm
    shear_modulus: Positive  # MPa, small-strain G
    bulk_ratio: Annotated[float, AfterValidator(_above_two_thirds)] = 12.0  # K/G
    material: Material = "ogden_type"
    elements: Elements = None  # [vertical, horizontal]; None: scaled default
    texture: Texture = Texture()

    _name: ClassVar[str] = "body"

    @model_validator(mode="after")
    def _texture_fits(self) -> Body:
        amplitude = self.texture.amplitude
        if amplitude >= self.height:
            n = self._name
            raise ValueError(
                f"{n}.texture.rms = {self.texture.rms:g} µm: amplitude √2·rms = {amplitude:.3g} µm"
                f" must be below {n}.height = {self.height:g} µm"
                f" (allowed 0 ≤ rms < {self.height / math.sqrt(2.0):.3g})"
            )
        return self


class Slave(Body):
    """Lower, stiffer body; bottom fixed, top textured (SPEC §2)."""

    shear_modulus: Positive = 5.0
    texture: Texture = Texture(rms=0.3)
    _name: ClassVar[str] = "slave"


class Master(Body):
    """Upper, softer body; top driven by the plate, may hold particles."""

    shear_modulus: Positive = 0.625
    texture: Texture = Texture(rms=0.0)
    _name: ClassVar[str] = "master"
    particle: Particle | None = None
    particles: list[Particle] = []

    @model_validator(mode="after")
    def _one_particle_form(self) -> Master:
        if self.particle is not None and self.particles:
            raise ValueError("give master.particle or [[master.particles]], not both")
        return self

    @property
    def all_particles(self) -> list[Particle]:
        """The particles of the cell, whichever form the config used."""
        return [self.particle] if self.particle is not None else list(self.particles)


class Cell(_Model):
    width: Positive = 1.0  # µm, W = texture period


class Loading(_Model):
    pressure: Positive = 1.0  # MPa, p̄
    velocity: Positive = 10.0  # m/s = µm/µs, v̄; T = W / v̄
    passes: Positive = 3.0  # sliding distance in periods W
    steps_per_pass: Annotated[int, Field(ge=4)] | None = None  # None: solver.steps_per_pass
    top: Literal["rigid", "traction"] = "rigid"
    ramp_steps: Count = 8  # pressure-ramp steps before sliding
    direction: Literal[1, -1] = 1  # +1 slides to the right, −1 to the left
    #: t/T (passes) from which the signal counts as steady (AFC, P2P); None: 1 with
    #: passes ≥ 2, else passes / 2 (theory §8): a transient that outlasts the first pass
    #: (summary.json ``drifting``) is left out by a later start
    steady_from: Annotated[float, Field(ge=0)] | None = None

    @model_validator(mode="after")
    def _window_fits(self) -> Loading:
        if self.steady_from is not None and self.steady_from >= self.passes:
            raise ValueError(f"loading.steady_from = {self.steady_from:g} must be below loading.passes = "
                             f"{self.passes:g} (allowed 0 ≤ steady_from < passes): the steady window "
                             f"runs from it to the end of the slide")
        return self


class Interface(_Model):
    mu: Annotated[float, Field(ge=0, le=2)] = 0.1  # microscopic Coulomb coefficient


class Dynamics(_Model):
    density: Positive | None = None  # kg/m³; None = quasi-static
    #: may a sliding step that fails even at the minimum step pass the snap by a relaxation
    #: at fixed slide (theory §7.11) before the inertia fallback is tried; off by default
    #: until it is shown to get the default composite cells through (docs/verification.md §6)
    relax: bool = False
    fallback: bool = True  # may the solver fall back to inertia where quasi-static fails
    #: kg/m³, the scaled density of a fallback when ``density`` is not given
    fallback_density: Positive = 1e-5
    #: sliding distance (passes) a fallback stays dynamic before quasi-static is tried again
    fallback_hold: Annotated[float, Field(gt=0, le=10)] = 0.25
    #: ζ, damping ratio of the master's fundamental shear mode: a mass-proportional damping
    #: of the motion relative to rigid sliding in dynamic steps (theory §7.8 eq. 7.6b); 0: off
    damping: Annotated[float, Field(ge=0, le=100)] = 2.0
    #: the shortest dynamic sliding step, a fraction of the base step (a snap's steps must
    #: resolve its growth time, far below the quasi-static ``solver.min_step``)
    min_step: Annotated[float, Field(gt=0, lt=1)] = 1e-6
    #: the largest local error of a dynamic step's displacement (the Zienkiewicz–Xie
    #: estimate through the step's tangent, theory §7.8, eq. 7.6d), a fraction of the
    #: master's smallest element size: a step above it is cut back, and a step grows only
    #: while a doubled one would stay below it; 0: off (Newton's convergence alone). The
    #: default is from the step refinement of docs/verification.md §5b (session 37): off,
    #: a stick-slip corner's AFC over a pass was 2.4 % from its step limit, at 1e-3 0.75 %
    #: (where the snaps after the first fall is not converged at 1e-3)
    error_tol: Annotated[float, Field(ge=0, le=1)] = 1e-3


class Solver(_Model):
    degree: Annotated[int, Field(ge=2, le=4)] = 2  # B-spline degree
    #: at least this many sliding steps per pass: the step is rounded down to whole master
    #: elements (or a whole fraction of one), theory eq. 7.2b
    steps_per_pass: Annotated[int, Field(ge=4)] = 48
    penalty: Positive = 1000.0  # ε_N = penalty · G_master / element size
    penalty_tangent: Positive = 1000.0  # ε_T likewise
    newton_tol: Annotated[float, Field(gt=0, le=1e-2)] = 1e-8  # relative residual
    max_newton: Count = 30
    aug_tol: Positive = 1e-4  # relative change of the multipliers
    max_augmentations: Count = 30
    min_step: Annotated[float, Field(gt=0, lt=1)] = 1e-4  # fraction of the base step
    #: in a sliding step no Newton correction from the transported predictor moves a
    #: control point by more than this fraction of the master's smallest element size,
    #: nor by more than half the step's slide (theory eq. 7.1b); 0 switches it off
    max_correction: Annotated[float, Field(ge=0)] = 0.25
    #: > 0: in a sliding step Newton solves (K + τ I) Δq = −R with τ = damping · p̄ · r,
    #: r the relative residual (Levenberg–Marquardt, theory eq. 7.1c); 0 (default): off
    damping: Annotated[float, Field(ge=0)] = 0.0
    contact_points: Annotated[int, Field(ge=1, le=12)] = 4  # Gauss points per element
    #: δ: Coulomb's stick–slip corner is rounded over |t_tr| ∈ [1 − δ, 1 + δ] × the
    #: limit μλκ (theory eq. 5.5b), so that Newton does not cycle between a node's stick
    #: and slip states; 0: the exact law, with states held where Newton cycles (§7.2)
    slip_smoothing: Annotated[float, Field(ge=0, le=0.1)] = 1e-3
    #: with projection "vertical" only, the gap ε_N acts on (theory eq. 5.4b): "normal",
    #: ε_N scaled per node by cos²θ of the last step, the same stiffness on every flank;
    #: "vertical", ε_N on the vertical gap, so ε_N/cos²θ on the normal one
    penalty_gap: Literal["normal", "vertical"] = "normal"
    #: how master points find the slave (theory §5.1, §5.9): "normal", the closest point,
    #: the gap normal (follows a slave flank that leans over); "vertical", straight down,
    #: the gap vertical (needs the deformed slave surface to be a graph where the master
    #: touches it)
    projection: Literal["vertical", "normal"] = "normal"
    store_fields: bool = False  # keep the displacement field of the steps (snapshots, VTK)
    snapshot_every: Count = 1  # with store_fields: every k-th step goes to result.nc (and the last)
    #: "uzawa": Newton with fixed multipliers, then update them; "semismooth": one Newton
    #: loop with the multipliers as unknowns (Alart–Curnier), theory §7.3 and §7.9;
    #: "auto": Uzawa, and the semi-smooth Newton where Uzawa fails in a sliding step
    contact_solver: Literal["uzawa", "semismooth", "auto"] = "auto"
    #: "auto": iterations of a semi-smooth attempt after Uzawa's have failed (theory §7.9);
    #: short, so that a marginal attempt is not decided at round-off
    alternate_iterations: Count = 8
    #: γ_r ≥ 0: a strain-gradient energy ½ k_r |∇∇u|², k_r = γ_r G_m h² (h: the master's
    #: smallest element), in the phase of particles softer than the matrix, weighted by
    #: 1 − MR (theory §10.2), so that a near-void particle can close like a third medium
    #: instead of folding its elements; 0 (default): off
    gradient_regularization: Annotated[float, Field(ge=0, le=1)] = 0.0
    #: κ_b ≥ 0, in units of G_m: a volumetric barrier ½ κ_b G_m s ⟨J_b − J⟩² in the phase
    #: of particles softer than the matrix (s = Σ φ_c max(0, 1 − MR_c)), so that a closing
    #: near-void cavity stiffens as its walls meet instead of folding (theory §10.3); 0
    #: (default): off
    cavity_barrier: Annotated[float, Field(ge=0, le=1000)] = 0.0
    #: J_b: the volume ratio below which the barrier acts
    cavity_barrier_j: Annotated[float, Field(gt=0, lt=1)] = 0.3
    #: MR bound of the linear void (theory §10.5): the share of every particle with
    #: MR ≤ this value is integrated with the small-strain linear energy of its moduli
    #: (a fictitious material that cannot invert), the matrix's share of each point
    #: stays hyperelastic; 0 (default): off, every particle is hyperelastic
    linear_void: Annotated[float, Field(ge=0, le=0.01)] = 0.0
    #: δ/h of the cavity contact (theory §10.6), h the master's smallest element: a
    #: frictionless penalty ½ ε_N w ⟨δ − d⟩² between points of a soft particle's outline
    #: on facing walls closer than δ, so that a closing cavity's walls meet instead of
    #: passing through each other (with solver.linear_void, whose points may invert);
    #: zero, and the equations unchanged, while the walls stay δ apart; 0 (default): off
    cavity_contact: Annotated[float, Field(ge=0, lt=1)] = 0.0
    #: contact of the slave's surface with itself (theory §5.10): a penalty ½ ε_N g² where
    #: a point of the slave's surface lies inside another part of it, so that the flanks
    #: of a valley that folds shut under the pressure meet instead of passing through
    #: each other; zero, and the run unchanged, while the surface does not fold shut
    self_contact: bool = True
    #: δ/h of the piercing guard (theory §5.11), h the master's smallest element: a
    #: pointwise penalty ½ ε_N ⟨−g − δ⟩² on contact points deeper than δ in the slave,
    #: which the mortar constraints on the weighted gaps let through between their
    #: points; 0 (default): off
    piercing_guard: Annotated[float, Field(ge=0, lt=1)] = 0.0
    #: δ/h of the guard's last resort (theory §5.11): where a sliding run with the guard
    #: off would stop (after the inertia fallback) and its last converged state has a
    #: contact point deeper than δ in the slave, the guard is switched on from that
    #: state for the rest of the run (result.nc ``guarded``); 0: never
    piercing_guard_fallback: Annotated[float, Field(ge=0, lt=1)] = 0.1
    #: g_r/h of the contact's reach (theory §5.12), h the master's smallest element: a
    #: contact point more than g_r above the slave carries a share of its node's pressure
    #: and slip that falls from 1 at g_r to 0 at 2 g_r, so that a point over a valley,
    #: whose closest point jumps from one flank to the other, adds no jump to the
    #: residual; 0 (default): off, every point carries its whole share
    contact_reach: Annotated[float, Field(ge=0, le=10)] = 0.0
    #: how the particles' boundary enters the master's quadrature (theory §10): "sharp",
    #: the exact fraction of each quadrature tile inside the circle; "graded", a smooth
    #: profile solver.particle_boundary_width elements wide, sampled at the points, so
    #: that AFC and P2P vary smoothly with the particle's position on the mesh
    particle_boundary: Literal["sharp", "graded"] = "sharp"
    #: w/h of a graded boundary, h the master's larger element size (width or height)
    particle_boundary_width: Annotated[float, Field(ge=0.5, le=6)] = 2.0
    #: the master's knot lines follow its first particle (theory §10, eq. 10.9): the mesh
    #: is offset along x by the particle's displacement from α = 0 less whole base steps
    #: (Config.mesh_shift), so that the particle sits on the elements as it does at α = 0
    #: for every α, and the sliding grid moves with the knots; false: knots at x = 0, h,
    #: 2h, … whatever α
    mesh_follows_particle: bool = True


class Config(_Model):
    """A whole run. ``Config()`` is the default cell of SPEC §3."""

    cell: Cell = Cell()
    loading: Loading = Loading()
    interface: Interface = Interface()
    slave: Slave = Slave()
    master: Master = Master()
    dynamics: Dynamics = Dynamics()
    solver: Solver = Solver()

    @model_validator(mode="after")
    def _geometry_fits(self) -> Config:
        problems = _particle_problems(self.master, self.cell.width)
        if self.solver.particle_boundary == "graded" and not problems:
            problems = _graded_problems(self)
        if problems:
            raise ValueError("\n".join(problems))
        return self

    def elements_of(self, name: str) -> tuple[int, int]:
        """[vertical, horizontal] elements of body ``name`` ("slave" or "master"): as
        given, or scaled from the reference mesh so that the element size stays (see
        :meth:`resolve`)."""
        body = getattr(self, name)
        if body.elements is not None:
            return tuple(body.elements)
        nv0, nh0 = DEFAULT_ELEMENTS[name]
        return (max(1, _round_half_up(nv0 * body.height / REFERENCE_HEIGHT)),
                max(1, _round_half_up(nh0 * self.cell.width / REFERENCE_WIDTH)))

    @property
    def boundary_width(self) -> float:
        """µm, the width w of a graded particle boundary (theory eq. 10.7):
        ``solver.particle_boundary_width`` × the master's larger reference element size
        (W/n_x or H/n_y)."""
        return graded_width(self.solver.particle_boundary_width, self.cell.width, self.master.height,
                            self.elements_of("master"))

    @property
    def mesh_shift(self) -> float:
        """µm, the offset s of the master's knot lines along x (theory §10): with
        ``solver.mesh_follows_particle`` and a particle, its displacement αW/2 from the
        α = 0 centre less the nearest whole number of sliding periods P, so |s| ≤ P/2 and
        s = 0 at α = 0. P is the shortest slide that maps the mesh and the grid of the
        sliding steps onto themselves: one element h, or the base step where that is
        longer (a whole number of elements, theory eq. 7.2b). 0 without a particle or
        with the option off. A particle of MR = 1 in the matrix's material is the
        homogeneous master (SPEC §2) and moves no knots."""
        m = self.master
        particles = [p for p in m.all_particles if p.mr != 1 or (p.material or m.material) != m.material]
        if not self.solver.mesh_follows_particle or not particles:
            return 0.0
        nx = self.elements_of("master")[1]
        period = max(self.cell.width / nx, self.base_step)
        W = self.cell.width
        # the displacement taken into [−W/2, W/2) first, so that α = −1 and α = +1 (the
        # same cell) get the same knots
        dx = (particles[0].centre(W)[0] % W) - 0.5 * W
        return float(dx - period * round(dx / period))

    @property
    def base_step(self) -> float:
        """µm, the sliding base step ΔU₀ of eq. 7.2b on this config's master mesh."""
        return base_step(self.cell.width, self.elements_of("master")[1],
                         self.loading.steps_per_pass or self.solver.steps_per_pass)

    @property
    def slide_end(self) -> float:
        """µm, the signed slide U at which the run ends: ``loading.passes`` W, or, where the
        master's knots are offset (:attr:`mesh_shift`), the first point of the step grid
        U = j ΔU₀ − s at or past it, so that the last step falls on the grid too and the
        averages end at t/T = passes between two steps of the grid (theory §10)."""
        sgn = self.loading.direction
        end = self.loading.passes * self.cell.width
        s = self.mesh_shift
        if s != 0.0:
            base = self.base_step
            j = (end + sgn * s) / base
            if abs(j - round(j)) > 1e-9:
                end = math.ceil(j) * base - sgn * s
        return sgn * end

    @property
    def period(self) -> float:
        """µs, T = W / v̄ (velocity in m/s = µm/µs)."""
        return self.cell.width / self.loading.velocity

    def resolve(self) -> Config:
        """A copy with every default that depends on other keys filled in.

        * ``elements`` not given: the reference meshes (slave [12, 18], master [45, 81]
          at W = 1, H = 0.6) scaled so the element size stays:
          vertical = max(1, round(nv0 · H / 0.6)), horizontal = max(1, round(nh0 · W / 1)),
          rounding halves up. Given elements are used as is.
        * ``loading.steps_per_pass`` not given: ``solver.steps_per_pass``.
        * particle size not given: ``radius = DEFAULT_PARTICLE_RADIUS`` (VF 0.25 of the
          default cell), so the size stays fixed when W or H change (SPEC §2);
          particle material not given: the master's.

        Idempotent: resolving a resolved config changes nothing.
        """
        data = self.model_dump()
        for name in ("slave", "master"):
            data[name]["elements"] = self.elements_of(name)
        if data["loading"]["steps_per_pass"] is None:
            data["loading"]["steps_per_pass"] = self.solver.steps_per_pass
        master = data["master"]
        for p in ([master["particle"]] if master["particle"] else []) + master["particles"]:
            if p["vf"] is None and p["radius"] is None:
                p["radius"] = DEFAULT_PARTICLE_RADIUS
            if p["material"] is None:
                p["material"] = master["material"]
        return config_from_dict(data)

    def with_overrides(self, overrides: Mapping[str, Any] | Iterable[str]) -> Config:
        """A new config with dotted-key overrides applied (see :func:`apply_overrides`)."""
        data = self.model_dump(mode="json", exclude_none=True)
        return config_from_dict(apply_overrides(data, overrides))

    def to_toml(self) -> str:
        """TOML text of every key (None values omitted); reads back equal."""
        return tomli_w.dumps(self.model_dump(mode="json", exclude_none=True))

    @classmethod
    def from_toml(cls, text: str) -> Config:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"invalid TOML: {exc}") from None
        return config_from_dict(data)


def _round_half_up(x: float) -> int:
    return int(math.floor(x + 0.5))


def _lowest_allowed_centre(master: Master, width: float, x: float, r: float) -> float:
    """µm above the mean contact line: the lowest centre height at which the circle of
    radius r centred at x stays above the master's contact profile h_m (SPEC §2)."""
    import numpy as np

    from .texture import FourierProfile  # light: numpy only

    h = FourierProfile.sinusoid(master.texture.rms, width, peak_up=False)
    if h.is_flat:
        return r
    # the circle is clear of the profile iff y_c > h(x_c + r sin θ) + r cos θ for every θ
    th = np.linspace(-0.5 * np.pi, 0.5 * np.pi, 4001)
    need = h(x + r * np.sin(th)) + r * np.cos(th)
    i = int(np.argmax(need))
    fine = np.linspace(th[max(i - 1, 0)], th[min(i + 1, th.size - 1)], 201)
    return float(max(need[i], np.max(h(x + r * np.sin(fine)) + r * np.cos(fine))))


def _particle_problems(master: Master, width: float) -> list[str]:
    """Each particle must lie inside the master: above its contact surface (the texture
    profile, not just its mean line), below its top, clear of its own periodic image,
    and clear of the other particles and their periodic images."""
    problems = []
    many = master.particle is None
    circles = []
    for i, p in enumerate(master.all_particles):
        key = f"master.particles[{i}]" if many else "master.particle"
        size_key = f"{key}.radius" if p.radius is not None else (f"{key}.vf" if p.vf is not None
                                                                   else f"{key}.radius (default)")
        r = p.radius_in(width, master.height)
        x, y = p.centre(width)
        circles.append((key, x, y, r))
        if 2.0 * r >= width:
            problems.append(
                f"{size_key}: the particle's diameter {2 * r:.4g} µm must be below the cell width"
                f" cell.width = {width:g} µm, or it overlaps its own periodic image"
                f" (allowed radius < {0.5 * width:.4g} µm)")
            continue
        low = _lowest_allowed_centre(master, width, x, r)
        high = master.height - r
        if low >= high:
            problems.append(
                f"{size_key}: the particle (radius {r:.4g} µm) is too large for this master: it does"
                f" not fit between the contact surface and the top (master.height ="
                f" {master.height:g} µm); allowed radius < about {min(master.height - y, y - (low - r)):.4g} µm"
                " at this centre, or raise master.height")
        elif not low < y < high:
            where = "crosses the master's contact surface" if y <= low else "crosses the master's top"
            problems.append(
                f"{key}.shift = {p.shift:g} µm: the particle (radius {r:.4g} µm, centre at x ="
                f" {x:.4g} µm, {y:.4g} µm = {PARTICLE_BASE_HEIGHT:g} + shift above the mean contact"
                f" line) {where} (allowed {low - PARTICLE_BASE_HEIGHT:.4g} < {key}.shift"
                f" < {high - PARTICLE_BASE_HEIGHT:.4g} µm at this alpha and size)")
    for i, (ka, xa, ya, ra) in enumerate(circles):
        for kb, xb, yb, rb in circles[i + 1 :]:
            dx = (xa - xb) - width * round((xa - xb) / width)  # nearest periodic image
            dist = math.hypot(dx, ya - yb)
            if dist <= ra + rb:
                problems.append(
                    f"{ka} and {kb} overlap (periodically in x): their centres are {dist:.4g} µm"
                    f" apart, they need more than ra + rb = {ra + rb:.4g} µm; move {kb}.alpha"
                    f" (x = W/2 (1 + alpha), allowed −1 ≤ alpha ≤ 1) or {kb}.shift, or make them smaller")
    return problems


def base_step(width: float, n_elements: int, steps_per_pass: int) -> float:
    """µm, the sliding base step ΔU₀ (theory §7.4 eq. 7.2b): the longest step not longer
    than W / ``steps_per_pass`` that is a whole number of the master's ``n_elements``
    elements across, or a whole fraction of one."""
    h = width / n_elements
    if steps_per_pass <= n_elements:
        return (n_elements // steps_per_pass) * h
    return h / -(-steps_per_pass // n_elements)


def graded_width(factor: float, width: float, height: float, elements) -> float:
    """µm, w = ``factor`` × the larger reference element size, max(W/n_x, H/n_y), of a
    master ``width`` × ``height`` on ``elements`` = [n_y, n_x] (theory eq. 10.7)."""
    ny, nx = elements
    return factor * max(width / nx, height / ny)


def graded_min_radius(w: float) -> float:
    """µm, the smallest particle radius a graded boundary of width ``w`` allows: its
    shrunk radius r_g = √(r² − w²/(2π)) (theory eq. 10.7) at least 2 w, so that the
    particle keeps a core of its own material."""
    return math.sqrt(4.0 * w * w + w * w / (2.0 * math.pi))


def _graded_problems(cfg: Config) -> list[str]:
    """A graded boundary must be narrower than the particles it grades."""
    w = cfg.boundary_width
    problems = []
    many = cfg.master.particle is None
    for i, p in enumerate(cfg.master.all_particles):
        r = p.radius_in(cfg.cell.width, cfg.master.height)
        if r <= graded_min_radius(w):
            key = f"master.particles[{i}]" if many else "master.particle"
            problems.append(
                f"solver.particle_boundary_width = {cfg.solver.particle_boundary_width:g}: a graded boundary"
                f" {w:.3g} µm wide (that many times the master's larger element size,"
                f" {w / cfg.solver.particle_boundary_width:.3g} µm) needs particle radii above"
                f" {graded_min_radius(w):.3g} µm (about 2 widths), {key} has {r:.3g} µm: use"
                " solver.particle_boundary = \"sharp\", a smaller width (allowed 0.5–6), or a finer master")
    return problems


# --- loading and overriding -------------------------------------------------------


def parse_value(text: str) -> Any:
    """A TOML value (``0.2``, ``[8, 6]``, ``"x"``, ``true``), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def _check_key(key: str) -> None:
    """Raise ConfigError unless ``key`` is a dotted path into :class:`Config`."""
    model: type[BaseModel] | None = Config
    parts = key.split(".")
    for depth, part in enumerate(parts):
        if model is None:
            table = ".".join(parts[:depth])
            raise ConfigError(f"unknown config key {key!r}: {table!r} is not a table")
        if part not in model.model_fields:
            table = ".".join(parts[:depth]) or "the top level"
            known = ", ".join(model.model_fields)
            raise ConfigError(f"unknown config key {key!r} (keys of {table}: {known})")
        model = _submodel(model.model_fields[part].annotation)


def _submodel(annotation: Any) -> type[BaseModel] | None:
    candidates = typing.get_args(annotation) or (annotation,)
    for c in candidates:
        if isinstance(c, type) and issubclass(c, BaseModel):
            return c
    return None


def apply_overrides(data: dict, overrides: Mapping[str, Any] | Iterable[str]) -> dict:
    """Return a copy of the raw config dict with dotted-key overrides applied.

    ``overrides`` is a mapping ``{"interface.mu": 0.2}`` (values as Python objects, as
    in a study file's ``[set]`` table) or strings ``"interface.mu=0.2"`` whose values
    are parsed by :func:`parse_value`. A key that is not in the model is an error.
    """
    if isinstance(overrides, Mapping):
        pairs = list(overrides.items())
    else:
        pairs = []
        for item in overrides:
            key, sep, value = item.partition("=")
            if not sep or not key.strip():
                raise ConfigError(f"override {item!r} is not of the form dotted.key=VALUE")
            pairs.append((key.strip(), parse_value(value)))
    unknown = []
    for key, _ in pairs:
        try:
            _check_key(key)
        except ConfigError as exc:
            unknown.append(str(exc))
    if unknown:
        raise ConfigError("\n".join(unknown))
    out = _deep_copy(data)
    for key, value in pairs:
        *tables, last = key.split(".")
        node = out
        for t in tables:
            child = node.get(t)
            if not isinstance(child, dict):
                child = node[t] = {}
            node = child
        node[last] = value
    return out


def _deep_copy(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _deep_copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deep_copy(v) for v in d]
    return d


def _format_errors(exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        key = ""
        for part in err["loc"]:
            key += f"[{part}]" if isinstance(part, int) else (f".{part}" if key else part)
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        value = err.get("input")
        for line in msg.splitlines():
            got = "" if isinstance(value, dict) else f" (got {value!r})"
            named = not key or line.startswith(key)
            lines.append(f"  {line}{got}" if named else f"  {key}: {line}{got}")
    return "invalid config:\n" + "\n".join(lines)


def config_from_dict(data: Mapping[str, Any]) -> Config:
    """Validate a raw (TOML-shaped) dict; raises :class:`ConfigError`."""
    try:
        return Config.model_validate(dict(data))
    except ValidationError as exc:
        raise ConfigError(_format_errors(exc)) from None


def flatten_keys(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables → dotted keys (lists, e.g. [[master.particles]], stay values)."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_keys(v, key + "."))
        else:
            out[key] = v
    return out


def load_config(path: str | Path | None = None, overrides: Sequence[str] = ()) -> Config:
    """Read a TOML config (None: the default cell) and apply ``--set`` overrides.

    Overrides act on the raw dict before validation, so one validation reports every
    problem of the final config. Raises :class:`ConfigError`.
    """
    data: dict = {}
    if path is not None:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read config {str(path)!r}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"invalid TOML in {str(path)!r}: {exc}") from None
    return config_from_dict(apply_overrides(data, overrides))

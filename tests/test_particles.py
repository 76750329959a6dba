"""Composite master (SPEC §2 Particle, issue 3): phase at quadrature points, geometry
validation, and the particle physics of SPEC §6 on gentle 10 µm cells."""

import math

import numpy as np
import pytest
from conftest import GENTLE, cell

from tribocell.bulk import assemble_bulk
from tribocell.config import Config, ConfigError
from tribocell.geometry import build_mesh
from tribocell.model import Model, body_maps
from tribocell.phase import master_phase
from tribocell.signal import afc
from tribocell.simulate import simulate

#: a particle of VF 0.25 centred in the 6 µm master of the gentle cell
GENTLE_PARTICLE = {"mr": 8.0, "shift": 2.7, "vf": 0.25}


def _mesh(cfg):
    return build_mesh(body_maps(cfg)[1], tuple(cfg.master.elements), cfg.solver.degree, cfg.solver.degree + 1)


# ------------------------------------------------------------------ phase


@pytest.mark.parametrize(
    "over, tol",
    [
        ({"master.particle.mr": 8.0}, 1e-12),  # default cell, particle under the asperity tip
        ({"master.particle": {"mr": 8.0, "alpha": -1.0}}, 1e-12),  # on the boundary: wraps
        ({"master.particle": {"mr": 0.25, "alpha": 0.93, "radius": 0.15}}, 1e-12),  # partly wrapped
        ({"master.particle": {"mr": 8.0, "alpha": 0.37}, "master.texture.rms": 0.04}, 1e-4),  # curved map
        ({"master.particles": [{"mr": 2.0, "alpha": -0.6, "radius": 0.12},
                               {"mr": 0.5, "alpha": 0.45, "radius": 0.2, "shift": 0.05}],
          "master.elements": [30, 20]}, 1e-12),
    ],
)
def test_particle_area_is_pi_r_squared(over, tol):
    cfg = Config().with_overrides(over).resolve()
    ph = master_phase(cfg)
    mesh = _mesh(cfg)
    exact = np.array([math.pi * c.r**2 for c in ph.circles])
    np.testing.assert_allclose(ph.area, exact, rtol=1e-12)  # the integrated indicator
    # as the bulk quadrature sees it (the cut elements included): exact on a flat master,
    # within the Gauss rule's own error of the element areas on a textured one
    np.testing.assert_allclose(ph.quadrature_area(mesh.wdet), exact, rtol=tol)
    cut = (ph.fraction > 1e-9) & (ph.fraction < 1 - 1e-9)
    assert cut.sum() > 50  # the boundary runs through many quadrature tiles
    assert ph.fraction.min() >= 0.0 and ph.fraction.max() <= 1.0


def test_wrapped_particle_appears_on_both_sides():
    # on knots at x = 0, h, 2h, …: the circle centred on x = 0 ≡ W is split by the mesh's ends
    cfg = Config().with_overrides({"master.particle": {"mr": 8.0, "alpha": -1.0},
                                   "solver.mesh_follows_particle": False}).resolve()
    ph = master_phase(cfg)
    x = _mesh(cfg).Xq[..., 0]
    left = np.sum(ph.fraction * ph.tile_area * (x < 0.5))
    right = np.sum(ph.fraction * ph.tile_area * (x > 0.5))
    assert left == pytest.approx(right, rel=1e-9)  # the circle centred on x = 0 ≡ W
    assert left == pytest.approx(0.5 * ph.area[0], rel=1e-9)


def test_alpha_minus_one_and_plus_one_give_the_same_phase():
    a, b = (master_phase(Config().with_overrides({"master.particle": {"mr": 8.0, "alpha": s}}).resolve())
            for s in (-1.0, 1.0))
    np.testing.assert_allclose(a.phi, b.phi, rtol=0, atol=1e-12)


def test_moving_the_particle_by_whole_elements_rolls_its_phase():
    """On a flat master a shift of α by 2m/NH (m elements) moves the phase field by m
    element columns and changes nothing else: AFC and P2P then depend on α only through
    NH·α/2 mod 1 on knots that stay at x = 0, h, 2h, … (solver.mesh_follows_particle = false)."""
    base = Config().with_overrides({"master.particle": {"mr": 8.0, "alpha": 0.1},
                                    "solver.mesh_follows_particle": False}).resolve()
    ny, nx = base.master.elements
    a = master_phase(base)
    for m in (1, 3, -7):
        b = master_phase(base.with_overrides({"master.particle.alpha": 0.1 + 2 * m / nx}).resolve())
        rolled = np.roll(a.phi.reshape(1, ny, nx, -1), m, axis=2).reshape(a.phi.shape)
        np.testing.assert_allclose(b.phi, rolled, rtol=0, atol=1e-12)
        assert b.area[0] == pytest.approx(a.area[0], rel=1e-13)
    # a shift by part of an element is not a roll: the cut tiles change
    c = master_phase(base.with_overrides({"master.particle.alpha": 0.1 + 1 / nx}).resolve())
    assert np.abs(c.phi - np.roll(a.phi.reshape(1, ny, nx, -1), 1, axis=2).reshape(a.phi.shape)).max() > 0.1


@pytest.mark.parametrize("boundary", ["sharp", "graded"])
def test_knots_that_follow_the_particle_roll_its_phase_for_every_alpha(boundary):
    """solver.mesh_follows_particle (the default, theory §10): the knots move with the
    particle's displacement from α = 0 less whole base steps (one element here), so at
    every α, by part of an element too and wrapped across x = 0 ≡ W, the particle lies
    on the elements as at α = 0: its phase is the α = 0 phase moved by whole element
    columns."""
    over = {"master.particle": {"mr": 8.0, "alpha": 0.0}, "solver.particle_boundary": boundary}
    base = Config().with_overrides(over).resolve()
    ny, nx = base.master.elements
    h = base.cell.width / nx
    a, x0 = master_phase(base), _mesh(base).Xq
    assert base.mesh_shift == 0.0
    for alpha in (1 / 36, 6 / 36, 7 / 36, -0.55, 0.93, 1.0):
        cfg = base.with_overrides({"master.particle.alpha": alpha}).resolve()
        dx, s = 0.5 * alpha * base.cell.width, cfg.mesh_shift
        m = round((dx - s) / h)
        assert abs(s) <= 0.5 * h * (1 + 1e-12) and (dx - s) / h == pytest.approx(m, abs=1e-9)
        mesh, b = _mesh(cfg), master_phase(cfg)
        np.testing.assert_allclose(mesh.Xq[..., 0], x0[..., 0] + s, rtol=0, atol=1e-12)  # knots moved by s
        rolled = np.roll(a.phi.reshape(1, ny, nx, -1), m, axis=2).reshape(a.phi.shape)
        np.testing.assert_allclose(b.phi, rolled, rtol=0, atol=1e-9)
        assert b.area[0] == pytest.approx(a.area[0], rel=1e-9)
    # with the knots fixed, part of an element is no roll: the cut tiles change
    fixed = base.with_overrides({"master.particle.alpha": 6 / 36, "solver.mesh_follows_particle": False})
    c = master_phase(fixed.resolve())
    assert np.abs(c.phi - np.roll(a.phi.reshape(1, ny, nx, -1), 7, axis=2).reshape(a.phi.shape)).max() > 0.1


def test_mr_one_reproduces_the_homogeneous_master_bit_for_bit():
    base = cell(GENTLE)
    hom = Model(base.resolve())
    comp = Model(base.with_overrides({"master.particle": dict(GENTLE_PARTICLE, mr=1.0)}).resolve())
    for name in ("Kq", "Gq", "model"):
        assert np.array_equal(getattr(hom.master, name), getattr(comp.master, name))
    rng = np.random.default_rng(3)
    q = 1e-3 * rng.standard_normal(hom.n)
    cs_h, cs_c = hom.initial_state(), comp.initial_state()
    eh, ec = hom.evaluate(q, 0.4, 1.0, cs_h), comp.evaluate(q, 0.4, 1.0, cs_c)
    assert np.array_equal(eh.R, ec.R) and np.array_equal(eh.K.data, ec.K.data)
    assert eh.energy == ec.energy
    # and a stiff particle does change them
    stiff = Model(base.with_overrides({"master.particle": GENTLE_PARTICLE}).resolve())
    assert stiff.master.Gq.max() == pytest.approx(8.0 * 0.625)
    assert not np.array_equal(stiff.evaluate(q, 0.4, 1.0, stiff.initial_state()).R, eh.R)


# ------------------------------------------------------------------ graded boundary

GRADED = {"solver.particle_boundary": "graded"}


@pytest.mark.parametrize("alpha", [0.1, -1.0, 0.93])  # inside, centred on x = 0 ≡ W, partly wrapped
def test_graded_particle_area_is_pi_r_squared(alpha):
    cfg = Config().with_overrides({"master.particle": {"mr": 8.0, "alpha": alpha}, **GRADED}).resolve()
    ph = master_phase(cfg)
    r = ph.circles[0].r
    # r_g² = r² − w²/(2π) makes ∫φ = πr² (eq. 10.7); the quadrature samples a smooth φ
    np.testing.assert_allclose(ph.area, math.pi * r * r, rtol=1e-8)
    np.testing.assert_allclose(ph.quadrature_area(_mesh(cfg).wdet), ph.area, rtol=1e-14)
    assert ph.fraction.min() >= 0.0 and ph.fraction.max() <= 1.0
    # the profile is smooth across the boundary: many points are graded, the centre is particle
    assert ((ph.fraction > 0.01) & (ph.fraction < 0.99)).sum() > 200
    assert ph.fraction.max() > 1.0 - 1e-6


def test_graded_alpha_minus_one_and_plus_one_give_the_same_phase():
    a, b = (master_phase(Config().with_overrides({"master.particle": {"mr": 8.0, "alpha": s}, **GRADED})
                         .resolve()) for s in (-1.0, 1.0))
    np.testing.assert_allclose(a.phi, b.phi, rtol=0, atol=1e-12)


def test_graded_mr_one_is_the_homogeneous_master_bit_for_bit():
    base = Config().with_overrides(GRADED)
    hom = Model(base.resolve())
    comp = Model(base.with_overrides({"master.particle": {"mr": 1.0, "alpha": 0.3}}).resolve())
    for name in ("Kq", "Gq", "model"):
        assert np.array_equal(getattr(hom.master, name), getattr(comp.master, name))


@pytest.mark.parametrize("mr", [8.0, 0.1])
def test_graded_boundary_mixes_by_the_wiener_bound_nearer_the_matrix(mr):
    """A stiffer particle mixes compliances (Reuss), a softer one moduli (Voigt), eq. 10.8."""
    cfg = Config().with_overrides({"master.particle": {"mr": mr}, **GRADED}).resolve()
    ph = master_phase(cfg)
    G_m, K_m = 0.625, 12 * 0.625
    K, G, _ = ph.moduli(K_m, G_m, 0)
    phi = ph.phi[0]
    G_p = mr * G_m
    expect = 1.0 / ((1 - phi) / G_m + phi / G_p) if mr > 1 else G_m + phi * (G_p - G_m)
    np.testing.assert_allclose(G, expect, rtol=1e-13)
    np.testing.assert_allclose(K, 12 * G, rtol=1e-13)  # K = 12 G in both phases
    half = np.abs(phi - 0.5) < 0.02
    assert half.sum() > 10
    if mr > 1:  # at φ ≈ ½ the Reuss mean (1.1 MPa) lies far below the Voigt one (2.8 MPa)
        assert np.all(G[half] < 0.5 * (G_m + 0.5 * (G_m + G_p)))


def test_graded_boundary_makes_the_response_independent_of_the_position_on_the_mesh():
    """The periodic slab is translation invariant, so its reaction must not depend on
    where the particle lies on the elements (tribocell.slab; benchmarks/phase_jitter.py
    measures the default mesh). Sharp tiles leave a jitter of 3·10⁻³ of F_x on this
    coarse [12, 24] mesh; a graded boundary two elements wide, 10⁻⁷."""
    from tribocell.slab import Slab

    slab = Slab(12, 24)
    xs = 0.5 + np.array([0.0, 0.25, 0.5, 0.75]) / 24  # over one element
    spread = {}
    for boundary in ("sharp", "graded"):
        F = np.array([slab.reaction(slab.phase(boundary, 2.0, 8.0, x), 0.01, -0.01) for x in xs])
        spread[boundary] = np.ptp(F, axis=0) / np.abs(F.mean(axis=0))
    assert spread["sharp"][0] > 1e-3  # the check can see the jitter
    assert np.all(spread["graded"] < 1e-5)
    # a shift by one whole element changes nothing, in either model (it rolls the mesh)
    one = [slab.reaction(slab.phase("graded", 2.0, 8.0, x), 0.01, -0.01)[0] for x in (0.5, 0.5 + 1 / 24)]
    assert one[1] == pytest.approx(one[0], rel=1e-12)


def test_pictures_of_a_graded_particle_use_its_graded_moduli():
    """The snapshot's stress takes the moduli the model solved with (eq. 10.7–10.8)."""
    from tribocell.snapshot import _moduli, cell_view

    for mr in (8.0, 0.1):
        cfg = Config().with_overrides({"master.particle": {"mr": mr, "alpha": 0.3}, **GRADED}).resolve()
        m = Model(cfg)
        K, G, model, particle = _moduli(cell_view(cfg), "master", m.master.mesh.Xq)
        np.testing.assert_allclose(G, m.master.Gq, rtol=1e-14)
        np.testing.assert_allclose(K, m.master.Kq, rtol=1e-14)
        assert np.array_equal(particle >= 0, m.particle_fraction >= 0.5)


def test_graded_boundary_too_wide_for_the_particle_is_rejected_before_the_run():
    # the gentle cell's particle on a coarse [8, 16] master: w = 2 × 0.75 µm, r = 2.18 µm
    with pytest.raises(ConfigError, match=r"solver\.particle_boundary_width = 2: a graded boundary 1\.5 µm"
                                          r".*radii above 3\.06 µm.*master\.particle has 2\.19 µm"):
        cell(GENTLE, master__particle=GENTLE_PARTICLE, master__elements=[8, 16],
             solver__particle_boundary="graded")
    cell(GENTLE, master__particle=GENTLE_PARTICLE, master__elements=[18, 36], solver__particle_boundary="graded")
    with pytest.raises(ConfigError, match="particle_boundary"):
        Config().with_overrides({"solver.particle_boundary": "smooth"})
    with pytest.raises(ConfigError, match="particle_boundary_width"):
        Config().with_overrides({"solver.particle_boundary_width": 10.0})


def test_phase_and_energy_vary_smoothly_with_alpha():
    """Bulk energy of a fixed smooth displacement at 73 positions 1/36 apart: no jumps.

    Sampling the indicator at the Gauss points instead gives fourth differences of
    about a third of the range on this mesh (and second differences of 0.13)."""
    cfg0 = cell(GENTLE, master__particle=GENTLE_PARTICLE).resolve()
    mmap = body_maps(cfg0)[1]
    mesh = _mesh(cfg0)
    i = np.arange(mesh.n_xi)[None, :] / mesh.n_xi
    j = np.arange(mesh.n_eta)[:, None] / (mesh.n_eta - 1)
    u = np.zeros(2 * mesh.n_cp)
    u[0::2] = (0.3 * np.sin(2 * np.pi * i) * j).ravel()
    u[1::2] = (0.2 * np.cos(2 * np.pi * i) * j**2).ravel()
    energies, areas = [], []
    for a in np.linspace(-1.0, 1.0, 73):
        ph = master_phase(cfg0.with_overrides({"master.particle.alpha": float(a)}).resolve(), mmap, 3)
        K, G, m = ph.moduli(12 * 0.625, 0.625, 0)
        f = np.zeros_like(u)
        energies.append(assemble_bulk(u, mesh.conn, mesh.dNdX, mesh.wdet, m, K, G, 0, False, f,
                                      np.zeros((1, 1, 1), np.int64), np.zeros(0), np.zeros((0, 0)),
                                      np.zeros((0, 0)))[0])
        areas.append(ph.quadrature_area(mesh.wdet)[0])
    e = np.array(energies)
    spread = e.max() - e.min()
    assert spread > 0.1 * e.mean()  # the position matters
    assert e[0] == pytest.approx(e[-1], rel=1e-12)  # periodic in alpha
    assert np.abs(np.diff(e, 2)).max() < 0.04 * spread
    assert np.abs(np.diff(e, 4)).max() < 0.03 * spread
    np.testing.assert_allclose(areas, math.pi * ph.circles[0].r ** 2, rtol=1e-12)


def test_particle_with_its_own_material_model():
    cfg = Config().with_overrides({"master.particle": {"mr": 4.0, "material": "neo_hookean"}}).resolve()
    model = Model(cfg)
    ph = master_phase(cfg)
    ids = model.master.model
    assert set(np.unique(ids)) == {0, 1}
    assert np.all(ids[ph.fraction > 0.5] == 1) and np.all(ids[ph.fraction < 0.5] == 0)
    assert np.sum(ph.tile_area[ids == 1]) == pytest.approx(ph.area[0], rel=0.02)


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    "over, fragments",
    [
        ({"master.particle": {"mr": 8, "shift": -0.09}},
         ["master.particle.shift", "contact surface", "allowed -0.08149 < master.particle.shift < 0.08149"]),
        ({"master.particle": {"mr": 8, "shift": 0.1}}, ["master.particle.shift", "top"]),
        # the texture counts: at alpha = 1 the master's surface is raised by √2·rms
        ({"master.particle": {"mr": 8, "shift": -0.04, "alpha": 1.0}, "master.texture.rms": 0.04},
         ["master.particle.shift", "contact surface", "allowed -0.02492 <"]),
        ({"master.particle": {"mr": 8, "vf": 0.3}, "cell.width": 2.0},
         ["master.particle.vf", "too large", "allowed radius <"]),
        ({"master.particle": {"mr": 8, "radius": 0.3}, "master.height": 2.0, "cell.width": 0.5},
         ["master.particle.radius", "periodic image", "allowed radius < 0.25"]),
        ({"master.particles": [{"mr": 8, "alpha": -0.5}, {"mr": 2, "alpha": 0.2}]},
         ["master.particles[0] and master.particles[1] overlap", "master.particles[1].alpha",
          "−1 ≤ alpha ≤ 1"]),
        # periodic images: x = 0.05 and x = 0.95 are 0.1 µm apart
        ({"master.particles": [{"mr": 8, "alpha": -0.9, "radius": 0.1}, {"mr": 2, "alpha": 0.9, "radius": 0.1}]},
         ["overlap (periodically in x)"]),
        ({"master.particle": {"mr": 8, "alpha": 1.2}}, ["master.particle.alpha", "less than or equal to 1"]),
    ],
)
def test_bad_particle_geometry_is_rejected_before_any_computation(over, fragments):
    with pytest.raises(ConfigError) as err:
        Config().with_overrides(over)
    for fragment in fragments:
        assert fragment in str(err.value)


def test_allowed_particle_geometries_pass():
    # the master's asperity tip dips below the mean line: a particle just above it fits
    Config().with_overrides({"master.particle": {"mr": 8, "shift": -0.04}, "master.texture.rms": 0.04})
    Config().with_overrides({"master.particles": [{"mr": 8, "alpha": -1.0, "radius": 0.1},
                                                  {"mr": 2, "alpha": 0.0, "radius": 0.1}]})


# ------------------------------------------------------------------ physics (real solver)


def test_stiff_particle_makes_the_signal_oscillate_with_period_T():
    """MR = 8, unilateral texture: the MFC repeats every pass; one harmonic dominates."""
    r = simulate(cell(GENTLE, master__particle=GENTLE_PARTICLE, loading__passes=2.0))
    assert r.converged
    t, mfc = r["t_over_T"][r.sliding], r["mfc"][r.sliding]
    # the signal on the uniform grid of the steps per pass (cut-back steps left out)
    grid = np.arange(1, 17) / 8.0
    on = np.array([np.flatnonzero(np.isclose(t, g))[0] for g in grid])
    f = mfc[on]
    first, second = f[:8], f[8:]  # passes 1 and 2
    steady = second - second.mean()
    amp = np.abs(np.fft.rfft(steady))
    assert np.argmax(amp) == 1  # the dominant frequency is 1/T
    assert amp[1] > 3 * amp[2:].max()
    p2p = second.max() - second.min()
    assert p2p > 0.02  # the homogeneous cell gives p2p ≈ 1e-15
    np.testing.assert_allclose(first[1:], second[1:], atol=1e-3 * p2p)  # period T after the first 1/4 pass


def test_alpha_minus_one_and_plus_one_give_the_same_signal():
    a, b = (simulate(cell(GENTLE, master__particle=dict(GENTLE_PARTICLE, mr=4.0, alpha=s), loading__passes=0.25))
            for s in (-1.0, 1.0))
    assert a.converged and b.converged
    assert np.array_equal(a["t_over_T"], b["t_over_T"])
    np.testing.assert_allclose(a["mfc"], b["mfc"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a["normal_disp"], b["normal_disp"], rtol=0, atol=1e-8 * 6.0)


def test_a_moved_particle_gives_the_alpha_zero_signal_advanced_in_time():
    """Unilateral texture: a particle moved by ΔX = αW/2 reaches each place over the
    slave's texture αT/2 earlier, so once the transient has passed its MFC is the α = 0
    one advanced by αT/2 (SPEC §5 item 5's shift). With the knots following the particle
    (solver.mesh_follows_particle, theory §10) the discrete cells are that same shift of
    each other, and the steps fall on the same places: after the first pass every step
    on the grid matches a step of α = 0 to solver tolerance, and AFC and P2P vary with α
    only through where the first pass ends, not through the mesh."""
    def run(alpha, passes):
        r = simulate(cell(GENTLE, master__particle=dict(GENTLE_PARTICLE, alpha=alpha), loading__passes=passes))
        assert r.converged
        return r["t_over_T"][r.sliding], r["mfc"][r.sliding]

    def mean(t, f, a, b):  # the time average over [a, b], interpolated at both ends
        return afc(t, f, (t >= a - 1e-9) & (t <= b + 1e-9), a, np.ones_like(t, bool), b)

    t0, f0 = run(0.0, 1.75)
    for alpha in (0.05, 0.37):  # knots moved by 0.2 and 0.48 of the base step (2 elements)
        t, f = run(alpha, 1.5)
        assert 1.5 < t[-1] < 1.5 + 1 / 8  # the slide ends on the step grid, past 1.5 passes
        steady = t >= 1.0
        assert steady.sum() >= 4
        ta = t[steady] + alpha / 2  # the same place over the slave at α = 0
        j = np.searchsorted(t0, ta - 1e-9)
        np.testing.assert_allclose(t0[j], ta, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f[steady], f0[j], rtol=0, atol=1e-9)
        assert np.abs(f[steady] - f0[j - 1]).max() > 1e-3  # a step off is far off
        # so an average over a whole window is that of α = 0 over the advanced window
        assert mean(t, f, 1.0, 1.5) == pytest.approx(mean(t0, f0, 1.0 + alpha / 2, 1.5 + alpha / 2), abs=1e-12)
    assert f0.max() - f0.min() > 0.02


@pytest.mark.parametrize("boundary", [{}, {"solver__particle_boundary": "graded",
                                           "solver__particle_boundary_width": 1.0}])
def test_frictionless_cell_with_particle_has_zero_period_mean(boundary):
    """μ = 0: conservative, so ∫ F_x dU over one period vanishes (SPEC §6), with the
    sharp tiles and with a graded boundary (one element wide on this coarse mesh)."""
    r = simulate(cell(GENTLE, master__particle=GENTLE_PARTICLE, interface__mu=0.0, loading__passes=1.0,
                      **boundary))
    assert r.converged
    start = np.flatnonzero(r.sliding)[0] - 1  # the end of the pressure ramp: U = 0
    t, mfc = r["t_over_T"][start:], r["mfc"][start:]
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0)
    mean = np.sum(0.5 * (mfc[1:] + mfc[:-1]) * np.diff(t))
    p2p = mfc.max() - mfc.min()
    assert p2p > 0.01  # the particle makes the frictionless MFC oscillate
    assert abs(mean) < 0.02 * p2p


def test_sliding_left_mirrors_the_particle_position():
    """SPEC §6 mirror symmetry: the cell is symmetric about x = W/2, so sliding left with the
    particle at α gives the mirror image of sliding right with it at −α (hence the optimal
    positions of a left slide are those of a right slide, mirrored)."""
    right, left = (simulate(cell(GENTLE, master__particle=dict(GENTLE_PARTICLE, mr=4.0, alpha=a),
                                 loading__direction=d, loading__passes=0.25))
                   for a, d in ((-0.3, 1), (0.3, -1)))
    assert right.converged and left.converged
    # approach and ramp step for step: F_x mirrored, F_y the same (N/m; p̄W = 10 N/m)
    ramp_r, ramp_l = ~right.sliding, ~left.sliding
    assert ramp_r.sum() == ramp_l.sum()
    np.testing.assert_allclose(left["fx"][ramp_l], -right["fx"][ramp_r], rtol=0, atol=1e-6)
    np.testing.assert_allclose(left["fy"][ramp_l], right["fy"][ramp_r], rtol=0, atol=1e-6)
    # the slide at every U where both runs have a step. The step sequences themselves may
    # differ: where a Newton solve just meets or just misses its iteration budget, the
    # round-off of the mirrored arithmetic (and of the MKL build) flips the cut-back
    # decision, and both sequences are right.
    u_r = np.round(right["slide"][right.sliding], 12)
    u_l = np.round(-left["slide"][left.sliding], 12)
    shared, i_r, i_l = np.intersect1d(u_r, u_l, return_indices=True)
    assert len(shared) >= 0.6 * max(len(u_r), len(u_l)) and shared[-1] == u_r[-1]
    fx_r, fy_r, mfc_r = (right[k][right.sliding][i_r] for k in ("fx", "fy", "mfc"))
    fx_l, fy_l, mfc_l = (left[k][left.sliding][i_l] for k in ("fx", "fy", "mfc"))
    np.testing.assert_allclose(fx_l, -fx_r, rtol=0, atol=1e-6)
    np.testing.assert_allclose(fy_l, fy_r, rtol=0, atol=1e-6)
    assert np.ptp(mfc_r) > 0.01  # off-centre, the particle makes the signal vary along the slide
    np.testing.assert_allclose(mfc_l, mfc_r, rtol=0, atol=1e-6)

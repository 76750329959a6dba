"""Outlines of soft particles (theory §10.4): followed through the master's field."""

import numpy as np
import pytest
from conftest import GENTLE, cell

from tribocell.cavity import Outlines
from tribocell.model import Model, body_maps
from tribocell.phase import particle_circles


def _outlines(**over):
    cfg = cell(GENTLE, **{"master.texture.rms": 0.0, "master.particle.mr": 1e-4,
                          "master.particle.vf": 0.25, "master.particle.shift": 2.5, **over}).resolve()
    model = Model(cfg, top="rigid")
    mesh = model.master.mesh
    return cfg, model, mesh, Outlines(particle_circles(cfg, body_maps(cfg)[1]), mesh, [0])


def _affine_field(mesh, b, d):
    """Control-point displacements of u = (b Y, d Y): linear in η on the flat master, so
    in the B-spline space exactly (least squares on samples recovers it)."""
    bmap, by = mesh.map, mesh.by
    eta = np.linspace(0.0, 1.0, 7 * by.n_functions)
    Y = bmap.offset + bmap.profile(np.zeros(1))[0] * (1 - eta) + bmap.height * eta
    y_cp = np.linalg.lstsq(by.dense(eta), Y, rcond=None)[0]
    y = np.repeat(y_cp, mesh.bx.n_functions)  # control point i + n_xi j
    return np.stack([b * y, d * y], axis=1)


@pytest.mark.parametrize("alpha", [0.0, 1.0])  # at the centre; across the lateral boundary
def test_an_outline_is_the_reference_circle_at_rest_and_its_affine_image_under_f(alpha):
    cfg, model, mesh, o = _outlines(**{"master.particle.alpha": alpha})
    r = o.r[0]
    rest = o.state(np.zeros((mesh.n_cp, 2)))[0]
    assert rest.area_ratio == pytest.approx(1.0, abs=1e-13)
    assert rest.gap == pytest.approx(np.sqrt(2) * r, rel=1e-12)  # a quarter turn apart: r√2
    assert rest.diameter == pytest.approx(2 * r, rel=1e-15)
    b, d = 0.3, -0.8  # shear and a vertical compression to a fifth: det F = 1 + d
    F = np.array([[1.0, b], [0.0, 1.0 + d]])
    squeezed = o.state(_affine_field(mesh, b, d))[0]
    assert squeezed.area_ratio == pytest.approx(1.0 + d, rel=1e-10)
    x = o.X[0] @ F.T  # the affine image of the reference points (the translation drops out)
    dist = np.linalg.norm(x[:, None] - x[None], axis=-1)
    assert squeezed.gap == pytest.approx(np.where(o._far, dist, np.inf).min(), rel=1e-10)
    assert squeezed.gap < 0.3 * rest.gap
    # any field: the tensor-product sum over the whole bases at the points' parameters
    u = np.random.default_rng(1).normal(size=(mesh.n_cp, 2))
    X, bmap = o.X[0], mesh.map
    xi = ((X[:, 0] - bmap.shift) / bmap.width) % 1.0
    h = bmap.profile(bmap.width * xi + bmap.shift)
    eta = (X[:, 1] - bmap.offset - h) / (bmap.height - h)
    Bx, By = mesh.bx.dense(xi), mesh.by.dense(eta)
    full = np.einsum("ki,kj,jic->kc", Bx, By, u.reshape(mesh.n_eta, mesh.n_xi, 2))
    np.testing.assert_allclose(o.points(0, u) - X, full, rtol=0, atol=1e-12)
    # the points themselves: F X_k plus one translation (u = (b Y, d Y) has none in X)
    moved = o.points(0, _affine_field(mesh, b, d))
    np.testing.assert_allclose(moved - x, np.broadcast_to((moved - x)[0], moved.shape), rtol=0, atol=1e-12)


def test_only_particles_softer_than_the_matrix_are_followed():
    assert Model(cell(GENTLE, **{"master.particle.mr": 8.0, "master.particle.vf": 0.25,
                                 "master.particle.shift": 2.5}).resolve(), top="rigid").outlines is None
    assert Model(cell(GENTLE).resolve(), top="rigid").outlines is None
    soft = Model(cell(GENTLE, **{"master.particle.mr": 0.25, "master.particle.vf": 0.25,
                                 "master.particle.shift": 2.5}).resolve(), top="rigid")
    assert soft.outlines is not None and soft.outline_state(np.zeros(soft.n), 0.0)[0].area_ratio == pytest.approx(1.0)


def _pressed_void(pressure, mr=1e-4):
    """The gentle cell's unilateral near-void (MR 1e-4, as the hard-regime box's corner,
    docs/verification.md §5b), frictionless on a stiff slave, pressed to ``pressure``
    and slid a hundredth of a pass."""
    return cell(GENTLE, **{"master.texture.rms": 0.0, "master.particle.mr": mr, "master.particle.vf": 0.25,
                           "master.particle.shift": 2.5, "interface.mu": 0.0, "slave.shear_modulus": 100.0,
                           "loading.pressure": pressure, "loading.ramp_steps": 8, "loading.passes": 0.01})


def test_a_cavity_closed_below_one_element_is_reported_with_the_run(tmp_path, capsys, monkeypatch):
    """At p̄ = 2 MPa (3.2 G_m) the near-void's walls come closer than the master's
    smallest element: summary.json says so with the outline's figures, study records
    carry it, and `tribocell run` warns that the fold is the path's (no wall contact).
    At 0.2 MPa the same cavity stays open (walls farther apart than an element): no
    warning; a stiff particle has no cavity to report."""
    import json

    from tribocell.cli import main
    from tribocell.simulate import simulate
    from tribocell.store import summary_dict
    from tribocell.study import DONE_FILE, read_case

    monkeypatch.chdir(tmp_path)
    (tmp_path / "void.toml").write_text(_pressed_void(2.0).to_toml())
    assert main(["run", "void.toml", "--quiet", "--out", "closed"]) == 0
    out = capsys.readouterr().out
    s = json.loads((tmp_path / "closed" / "summary.json").read_text())
    h_min = min(10.0 / 16, 6.0 / 8)  # the master's [8, 16] elements on 10 × 6 µm
    assert s["converged"] and s["cavity_closed"] is True
    assert 0 < s["cavity_gap"] < h_min and 0 < s["cavity_area_ratio"] < 0.5
    assert "the cavity of particle 0 has as good as closed" in out
    assert f"encloses {s['cavity_area_ratio']:.3g} of its area" in out
    assert f"its walls are {s['cavity_gap']:.3g} µm apart" in out and f"({h_min:.3g} µm)" in out
    assert "solver.cavity_barrier" in out
    (tmp_path / "closed" / DONE_FILE).touch()  # as a sweep marks a finished case
    assert read_case(tmp_path / "closed")["cavity_closed"] is True

    open_ = summary_dict(simulate(_pressed_void(0.2)))
    assert open_["converged"] and open_["cavity_closed"] is False
    assert h_min < open_["cavity_gap"] and s["cavity_area_ratio"] < open_["cavity_area_ratio"] < 1
    stiff = summary_dict(simulate(_pressed_void(2.0, mr=8.0)))
    assert stiff["cavity_closed"] is None and stiff["cavity_gap"] is None

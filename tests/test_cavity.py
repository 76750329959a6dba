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

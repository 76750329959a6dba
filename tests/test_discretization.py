"""B-spline bases, exact body maps and texture profiles (docs/theory.md §2–3)."""

import numpy as np
import pytest

from tribocell.config import Config
from tribocell.geometry import build_mesh
from tribocell.model import body_maps
from tribocell.spline import Basis1D, gauss_points, periodic_shift
from tribocell.texture import FourierProfile


@pytest.mark.parametrize("periodic", [True, False])
@pytest.mark.parametrize("degree", [2, 3])
def test_partition_of_unity(periodic, degree):
    b = Basis1D(degree, 7, periodic)
    x = np.linspace(0, 1, 101)
    v, idx = b.eval(x)
    assert np.allclose(v.sum(axis=1), 1.0)
    assert np.allclose(b.eval(x, 1)[0].sum(axis=1), 0.0, atol=1e-10)
    assert idx.max() < b.n_functions


@pytest.mark.parametrize("nu", [0, 1])
def test_periodic_basis_is_smooth_across_the_seam(nu):
    """A periodic spline takes the same value and slope at ξ = 0 and ξ = 1."""
    b = Basis1D(2, 5, True)
    coef = np.random.default_rng(0).standard_normal(b.n_functions)
    v0, i0 = b.eval([0.0], nu)
    v1, i1 = b.eval([1.0], nu)
    assert float(v0[0] @ coef[i0[0]]) == pytest.approx(float(v1[0] @ coef[i1[0]]), abs=1e-12)


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_periodic_basis_local_pieces_match_scipy_bsplines(degree):
    """The periodic basis evaluates its element pieces from fitted local coefficients;
    they must equal scipy's B-splines on the same knots, every derivative, every element
    (on its own knots: the closed form of de Boor's recursion)."""
    from scipy.interpolate import BSpline

    n = 9
    b = Basis1D(degree, n, True)
    t = np.arange(-degree, n + degree + 1, dtype=float) / n
    x = np.r_[np.random.default_rng(1).random(400), np.arange(n + 1) / n]
    e = b.element_of(x)
    for nu in range(degree + 1):
        vals, idx = b.eval(x, nu, e)
        for q in range(len(x)):
            for a in range(degree + 1):
                j = e[q] + a  # the extended basis function, folded onto idx[q, a]
                ref = BSpline.basis_element(t[j : j + degree + 2], extrapolate=False)
                # just inside the element: at a knot scipy takes the piece to the right
                lo, hi = e[q] / n + 1e-13, (e[q] + 1) / n - 1e-13
                xq = min(max(x[q], lo), hi)
                want = ref.derivative(nu)(xq) if nu else ref(xq)
                assert vals[q, a] == pytest.approx(float(np.nan_to_num(want)), abs=1e-11 * n**nu)
                assert idx[q, a] == j % n


def test_sinusoid_rms_and_phase():
    rms, W = 0.3, 1.0
    h = FourierProfile.sinusoid(rms, W, peak_up=True)
    x = np.linspace(0, W, 4001)[:-1]
    assert np.sqrt(np.mean(h(x) ** 2)) == pytest.approx(rms, rel=1e-12)
    assert h(W / 2) == pytest.approx(np.sqrt(2) * rms)
    lo, hi = h.extremes()
    assert hi == pytest.approx(np.sqrt(2) * rms) and lo == pytest.approx(-np.sqrt(2) * rms)
    # derivative against finite differences
    assert h(0.3, 1) == pytest.approx((h(0.3 + 1e-6) - h(0.3 - 1e-6)) / 2e-6, rel=1e-7)


def test_sampled_profile_reproduces_a_fourier_profile():
    W = 2.0
    ref = FourierProfile(W, a=(0.1, 0.02), b=(0.03, 0.0))
    x = np.arange(32) * W / 32
    fit = FourierProfile.from_samples(ref(x), W)
    xx = np.linspace(0, W, 77)
    assert np.allclose(fit(xx), ref(xx), atol=1e-12)


def test_body_areas_and_initial_touch():
    """Quadrature of the exact maps gives W·H per body; the master's lowest point
    rests on the slave's highest point (SPEC §2)."""
    cfg = Config().with_overrides({"master.texture.rms": 0.04}).resolve()
    smap, mmap = body_maps(cfg)
    for bmap, el in ((smap, cfg.slave.elements), (mmap, cfg.master.elements)):
        mesh = build_mesh(bmap, el, 2, 4)
        assert mesh.wdet.sum() == pytest.approx(cfg.cell.width * bmap.height, rel=1e-10)
    xi = np.linspace(0, 1, 2001)
    top_slave = smap.surface(xi)[:, 1].max()
    bottom_master = mmap.surface(xi)[:, 1].min()
    assert bottom_master == pytest.approx(top_slave, abs=1e-12)
    assert mmap.surface(np.array(0.5))[1] == pytest.approx(bottom_master, abs=1e-12)


@pytest.mark.parametrize("degree", [2, 3])
def test_periodic_shift_is_exact_for_whole_elements_and_high_order_otherwise(degree):
    """S(s) c represents the spline shifted by s (theory §7.6 eq. 7.3)."""
    n = 12
    b = Basis1D(degree, n, True)
    c = np.random.default_rng(1).standard_normal(n)
    assert np.allclose(periodic_shift(b, 3 / n) @ c, np.roll(c, -3), atol=1e-12)
    assert np.allclose(periodic_shift(b, -1 / n) @ c, np.roll(c, 1), atol=1e-12)
    # a smooth periodic function: the shift error falls like h^(p+1)
    errs = []
    for m in (16, 32):
        bm = Basis1D(degree, m, True)
        x, _, _ = gauss_points(m, degree + 1)
        A = bm.dense(x)
        f = np.sin(2 * np.pi * x)
        coef = np.linalg.lstsq(A, f, rcond=None)[0]
        s = 0.37 / m
        shifted = A @ (periodic_shift(bm, s) @ coef)
        errs.append(np.max(np.abs(shifted - np.sin(2 * np.pi * (x + s)))))
    assert errs[1] < errs[0] / 2 ** degree

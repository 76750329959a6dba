"""Inertia regularization: the Newmark step (theory §7.5) and the mass matrix."""

import numpy as np
import pytest
import scipy.sparse as sp

from tribocell.config import Config
from tribocell.model import Model
from tribocell.solver import Inertia


class _Ev:
    """The residual and tangent of a one-dof spring k q, as Inertia.add expects them."""

    def __init__(self, k, q):
        self.R = k * q
        self.K = sp.csr_matrix(np.array([[k]]))


def _oscillator(omega_dt, n_steps, q0=1.0, damping=0.0, v_ref=0.0):
    """m q'' + c m (q' − v_ref) + k q = 0 with the stepper's Newmark step (Inertia.add);
    returns q at every step."""
    m, k = 1.0, 1.0
    dt = omega_dt / np.sqrt(k / m)
    one = np.array([0]), np.array([0, 1])
    q, v, a = np.array([q0]), np.zeros(1), np.array([-k * q0 / m + damping * v_ref])
    out = [q[0]]
    for _ in range(n_steps):
        inert = Inertia(np.array([m]), *one, dt, q, v, a, damping=damping, v_ref=np.array([v_ref]))
        # linear problem: one Newton step from q_n with the tangent of add() is exact
        ev = _Ev(k, q)
        inert.add(ev, q)
        q_new = q - ev.R / ev.K.toarray()[0]
        a = inert.accel(q_new)
        v = inert.velocity(a)
        q = q_new
        out.append(q[0])
    return np.array(out)


def test_newmark_follows_slow_motion():
    # 400 steps per period: after one period the oscillator is back near its start
    n = 400
    q = _oscillator(2 * np.pi / n, n)
    assert abs(q[-1] - 1.0) < 0.02
    assert abs(q[n // 2] + 1.0) < 0.02


def test_newmark_damps_ringing_far_below_dt():
    # ω dt = 1e3: the mode is far faster than the step; it must die out, not ring
    # (the trapezoidal rule, γ = ½, would keep ringing at amplitude ≈ 1 here)
    q = _oscillator(1e3, 40)
    # double eigenvalue of modulus (3/2 − γ)/(γ + ½) = 2/3 at γ = 0.7: |q_n| ~ n (2/3)ⁿ
    assert np.max(np.abs(q[30:])) < 30 * (2 / 3) ** 30
    assert np.max(np.abs(q[30:])) < 1e-3


def test_damping_follows_the_closed_form_damped_oscillator():
    # eq. 7.6b with v_ref = 0 on a slow motion (400 steps per period), ζ = c/(2ω) = 0.1:
    # q = e^(−ζωt) (cos ω_d t + ζ/√(1−ζ²) sin ω_d t), ω_d = ω √(1 − ζ²)
    n, zeta = 400, 0.1
    w_dt = 2 * np.pi / n
    q = _oscillator(w_dt, n, damping=2 * zeta)
    t = w_dt * np.arange(n + 1)
    wd = np.sqrt(1 - zeta**2)
    exact = np.exp(-zeta * t) * (np.cos(wd * t) + zeta / wd * np.sin(wd * t))
    assert np.max(np.abs(q - exact)) < 0.01
    # the same run undamped keeps its amplitude: the decay above is the damping's
    assert abs(_oscillator(w_dt, n)[-1] - 1.0) < 0.02 and exact[-1] < 0.6


def test_damping_acts_on_the_motion_relative_to_v_ref():
    # at rest against a reference moving at v_ref, the damping is a drag c m v_ref: the
    # spring settles at q = c m v_ref / k (the lag of theory §7.8), not at 0 (c dt < 1: no cap)
    c, v_ref = 1.5, 0.2
    q = _oscillator(0.5, 200, q0=0.0, damping=c, v_ref=v_ref)
    assert abs(q[-1] - c * v_ref) < 1e-9
    # and a body that moves at v_ref, without spring or acceleration, feels no force
    one = np.array([0]), np.array([0, 1])
    dt, qn = 0.1, np.array([1.0])
    inert = Inertia(np.array([1.0]), *one, dt, qn, np.array([v_ref]), np.zeros(1),
                    damping=c, v_ref=np.array([v_ref]))
    ev = _Ev(0.0, qn)
    inert.add(ev, qn + v_ref * dt)
    assert abs(ev.R[0]) < 1e-12


@pytest.mark.parametrize("damping", [0.0, 2.3])
def test_inertia_tangent_is_derivative_of_inertial_force(damping):
    rng = np.random.default_rng(0)
    n = 5
    A = sp.random(n, n, density=0.6, random_state=1) + sp.eye(n)
    M = sp.csr_matrix(A + A.T)
    M.sort_indices()
    inert = Inertia(M.data.copy(), M.indices, M.indptr, 0.3, rng.normal(size=n), rng.normal(size=n),
                    rng.normal(size=n), damping=damping, v_ref=rng.normal(size=n))

    class Ev:
        def __init__(self):
            self.R = np.zeros(n)
            self.K = sp.csr_matrix((np.zeros_like(M.data), M.indices, M.indptr), shape=(n, n))

    q = rng.normal(size=n)
    ev = Ev()
    inert.add(ev, q)
    h = 1e-6
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        ep, em = Ev(), Ev()
        inert.add(ep, q + e)
        inert.add(em, q - e)
        fd = (ep.R - em.R) / (2 * h)
        assert np.allclose(fd, ev.K.toarray()[:, j], rtol=1e-7, atol=1e-9)


def test_mass_matrix_sums_to_body_masses():
    # a rigid vertical translation of everything free: uᵀ M u = ρ (area of the free part)
    cfg = Config().with_overrides({"slave.elements": [2, 3], "master.elements": [6, 6],
                                   "slave.texture.rms": 0.0}).resolve()
    model = Model(cfg, top="rigid")
    rho = 2.5
    M = sp.csr_matrix((model.mass_data(rho), model.indices, model.indptr), shape=(model.n, model.n))
    # unit x-translation of the master's free dofs plus V is not a rigid mode (top x prescribed),
    # but the y-translation of the master is: all its y dofs map to free dofs or V
    u = np.zeros(model.n_full)
    d0 = model.master.dof0
    u[d0 + 1 : d0 + model.master.n_dofs : 2] = 1.0
    q = model.reduce(u)
    area = cfg.cell.width * cfg.master.height
    assert np.isclose(q @ (M @ q), rho * area, rtol=1e-10)



@pytest.mark.parametrize("c", [0.0, 0.1, 10.0, 1e3])
@pytest.mark.parametrize("omega_dt", [0.1, 1.0, 10.0])
def test_a_damped_step_from_rest_does_not_gain_energy(c, omega_dt):
    # a spring released from rest can only move towards zero in its first step; with
    # c dt ≫ 1 the uncapped damping of eq. 7.6b pushed it outwards (q₁ = 1.01 at c = 1e3,
    # ω dt = 1; 2.4 at ω dt = 10), which the cap c ≤ 1/dt prevents
    q = _oscillator(omega_dt, 20, damping=c)
    assert q[1] <= 1.0
    assert np.max(np.abs(q)) <= 1.0 + 1e-12


def _one_step_from_exact(dt, t0=0.3):
    """One Newmark step of q'' + q = 0 from the exact state of q = cos t at t0: the
    step's q, its Zienkiewicz–Xie estimate (Inertia.local_error) and its true error."""
    one = np.array([0]), np.array([0, 1])
    q, v, a = np.array([np.cos(t0)]), np.array([-np.sin(t0)]), np.array([-np.cos(t0)])
    inert = Inertia(np.array([1.0]), *one, dt, q, v, a)
    ev = _Ev(1.0, q)
    inert.add(ev, q)
    q_new = q - ev.R / ev.K.toarray()[0]
    return q_new[0], inert.local_error(q_new)[0], q_new[0] - np.cos(t0 + dt)


def test_the_local_error_estimate_matches_the_true_error_of_one_step():
    # eq. 7.6c: (β − 1/6) dt² (a_{n+1} − a_n) against the error of one step from the
    # exact state of an oscillator in closed form; both are O(dt³), with the same lead
    rows = [_one_step_from_exact(dt) for dt in (0.04, 0.02, 0.01)]
    for _, est, err in rows:
        assert est == pytest.approx(err, rel=0.05)
    errs = [abs(err) for _, _, err in rows]
    assert errs[0] / errs[1] == pytest.approx(8.0, rel=0.1)  # third order
    assert errs[1] / errs[2] == pytest.approx(8.0, rel=0.05)


def test_error_control_holds_the_steps_to_the_tolerance_and_converges(monkeypatch):
    """``dynamics.error_tol`` (theory §7.8, eq. 7.6d) at the physical density of rubber,
    1000 kg/m³, undamped (so that the model does not depend on the step): the master
    starts sliding from rest and rings, which base steps do not resolve. With the control
    every kept dynamic step is within the tolerance, steps above it were cut back, and
    the MFC on the base-step grid comes 10× closer to that of a tighter tolerance
    (measured: 0.197 → 0.011 at tolerance 10⁻³, against 10⁻⁴)."""
    from conftest import GENTLE, cell

    from tribocell.simulate import simulate
    from tribocell.solver import Stepper

    kept = []
    commit = Stepper._commit

    def recording(self, out, cs, U, p, sliding, relaxed=False):
        if self.dynamic and sliding:
            kept.append(self.time_error)
        return commit(self, out, cs, U, p, sliding, relaxed)

    monkeypatch.setattr(Stepper, "_commit", recording)
    base = GENTLE["cell.width"] / GENTLE["loading.steps_per_pass"]

    def run(**over):
        kept.clear()
        r = simulate(cell(GENTLE, dynamics__density=1e3, dynamics__damping=0.0, loading__passes=0.5, **over))
        assert r.converged, r.status
        U, f = np.asarray(r["slide"]), np.asarray(r["mfc"])
        on_grid = r.sliding & (np.abs(U / base - np.round(U / base)) < 1e-9) & (U > 0)
        return r, list(kept), f[on_grid]

    free, free_errors, f_free = run(dynamics__error_tol=0.0)  # off: Newton's convergence alone
    held, held_errors, f_held = run(dynamics__error_tol=1e-3)
    _, _, f_ref = run(dynamics__error_tol=1e-4)
    assert free_errors and all(e is None for e in free_errors)  # not estimated when off
    assert max(held_errors) <= 1e-3 and held.timings["n_time_rejected"] > 0
    assert held.n_steps > 3 * free.n_steps
    assert len(f_free) == len(f_held) == len(f_ref) == 4
    assert np.max(np.abs(f_held - f_ref)) < 0.1 * np.max(np.abs(f_free - f_ref))

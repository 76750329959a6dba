"""Shared small cells: coarse enough for CI, the same physics as the defaults."""

import os

# Under pytest-xdist every worker is one process on one core: a sparse solver that
# spawns a thread per core on top of that only oversubscribes the machine. Set before
# MKL or OpenBLAS is loaded by any import below.
if "PYTEST_XDIST_WORKER" in os.environ:
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import pytest  # noqa: E402

from tribocell.config import Config

#: the gentle 10 µm × 6 µm cell of SPEC §3 on a coarse mesh, one quarter pass after
#: the transient pass
GENTLE = {
    "cell.width": 10.0,
    "slave.height": 6.0,
    "master.height": 6.0,
    "slave.elements": [3, 6],
    "master.elements": [8, 16],
    "loading.passes": 1.25,
    "loading.steps_per_pass": 8,
    "loading.ramp_steps": 4,
}

#: on the gentle cell, the near-void particle under p̄ = 2 MPa = 3.2 G_m without friction,
#: whose cavity the ramp closes (the hard-regime corner μ 0, MR 1e-4, p̄ 2, G_s 0.5)
NEAR_VOID = {
    "master.particle.vf": 0.25,
    "master.particle.shift": 2.5,
    "master.particle.mr": 1e-4,
    "interface.mu": 0.0,
    "loading.pressure": 2.0,
    "slave.shear_modulus": 0.5,
}

#: flat on flat, tiny mesh
FLAT = {
    "slave.texture.rms": 0.0,
    "slave.elements": [2, 3],
    "master.elements": [6, 6],
    "loading.passes": 1.5,
    "loading.steps_per_pass": 6,
    "loading.ramp_steps": 2,
}


def cell(base: dict, **over) -> Config:
    d = dict(base)
    d.update({k.replace("__", "."): v for k, v in over.items()})
    return Config().with_overrides(d)


def contact_fd_tangent(ct, u, st, h=1e-7):
    """Central finite differences of ``ct.evaluate(u, st).f`` over the contact dofs."""
    import numpy as np

    J = np.zeros((ct.n_c, ct.n_c))
    for j, d in enumerate(ct.cdofs):
        up, um = u.copy(), u.copy()
        up[d] += h
        um[d] -= h
        J[:, j] = (ct.evaluate(up, st.copy(), False).f - ct.evaluate(um, st.copy(), False).f) / (2 * h)
    return J


def model_fd_tangent(model, q, U, st, h=1e-7):
    """Central finite differences of the model residual ``R(q)`` at slide ``U`` and the
    stepper's pressure and contact states (copied for each evaluation)."""
    import numpy as np

    J = np.zeros((model.n, model.n))
    for j in range(model.n):
        e = np.zeros(model.n)
        e[j] = h
        Rp = model.evaluate(q + e, U, st.p, st.cs.copy(), False).R
        Rm = model.evaluate(q - e, U, st.p, st.cs.copy(), False).R
        J[:, j] = (Rp - Rm) / (2 * h)
    return J


def assert_fd_consistent(evaluate, u, dofs, seed, h=1e-7, n_dirs=4):
    """``evaluate(u, want_matrix)`` → (f on ``dofs``, K or None, energy): along random
    directions the force matches central differences of the energy (rel 1e-6) and the
    tangent those of the force; returns (f, K, energy) at ``u``."""
    import numpy as np

    f, K, e = evaluate(u, True)
    rng = np.random.default_rng(seed)
    for _ in range(n_dirs):
        d = np.zeros(len(u))
        d[dofs] = rng.standard_normal(len(dofs))
        fp, _, ep = evaluate(u + h * d, False)
        fm, _, em = evaluate(u - h * d, False)
        assert (ep - em) / (2 * h) == pytest.approx(f @ d[dofs], rel=1e-6)
        Kd = K @ d[dofs]
        assert np.linalg.norm((fp - fm) / (2 * h) - Kd) < 1e-6 * np.linalg.norm(Kd)
    return f, K, e


@pytest.fixture
def make_cell():
    return cell

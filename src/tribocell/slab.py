"""A contact-free periodic slab of the master's material holding one particle: the check of
how the discrete response depends on where the particle falls on the mesh (theory §10;
``benchmarks/phase_jitter.py``, ``tests/test_particles.py``).

The slab is W × H (the default 1 µm × 0.6 µm), flat, periodic along x; its bottom row of
control points is fixed and its top row moved by (u_x, u_y). It is translation invariant
along x, so the continuum reaction on its top does not depend on the particle's position
x_c at all: whatever varies as x_c moves is the discretization of the particle.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .bulk import assemble_bulk
from .config import graded_width
from .geometry import BodyMap, build_mesh
from .linsolve import LinearSolver
from .materials import MODELS
from .phase import Circle, build_phase, graded_phase
from .texture import FourierProfile

W, H = 1.0, 0.6
G_M, BULK_RATIO = 0.625, 12.0
RADIUS, Y_C = 0.2185, 0.3  # the default particle (VF 0.25), at mid-height
DEGREE = 2
_NONE = np.zeros((0, 0))  # no linear void (theory §10.5)


class Slab:
    """The periodic slab on an [ny, nx] mesh (quadratic B-splines), bottom fixed and top
    prescribed, with a particle of the default radius at mid-height."""

    def __init__(self, ny: int, nx: int, radius: float = RADIUS):
        self.radius = radius
        self.elements = (ny, nx)
        self.map = BodyMap(W, H, FourierProfile.sinusoid(0.0, W, peak_up=False), False)
        self.mesh = m = build_mesh(self.map, (ny, nx), DEGREE, DEGREE + 1)
        nd = 2 * m.n_cp
        eq = np.zeros(nd, np.int64)
        self.top = m.far_row
        for row in (m.surface_row, self.top):
            eq[2 * row] = eq[2 * row + 1] = -1
        self.free = eq == 0
        n = int(self.free.sum())
        eq[self.free] = np.arange(n)
        d = 2 * m.conn
        e = eq[np.stack([d, d + 1], -1).reshape(d.shape[0], -1)]
        r, c = np.broadcast_arrays(e[:, :, None], e[:, None, :])
        ok = (r >= 0) & (c >= 0)
        keys = np.unique((r * n + c)[ok])
        self.indices = (keys % n).astype(np.int32)
        self.indptr = np.zeros(n + 1, np.int32)
        np.cumsum(np.bincount(keys // n, minlength=n), out=self.indptr[1:])
        self.slots = np.where(ok, np.searchsorted(keys, r * n + c), -1).astype(np.int64)
        self.n, self.nd, self.nnz = n, nd, len(keys)
        self.ids = np.full(m.wdet.shape, MODELS["ogden_type"], np.int64)
        self.linear = LinearSolver()

    def phase(self, boundary: str, width: float, mr: float, xc: float):
        """The Phase of a particle with MR = ``mr`` centred at (x_c, H/2): ``boundary``
        "sharp" or "graded" (``width``: w/h, h the larger element size)."""
        circle = Circle(xc, Y_C, self.radius, mr * G_M, BULK_RATIO * mr * G_M, MODELS["ogden_type"])
        if boundary == "sharp":
            return build_phase([circle], self.map, self.elements, DEGREE + 1)
        return graded_phase([circle], self.mesh, graded_width(width, W, H, self.elements))

    def reaction(self, phase, ux: float, uy: float) -> tuple[float, float]:
        """(F_x, F_y) on the top row, N/m (MPa·µm), at equilibrium."""
        Kq, Gq, _ = phase.moduli(BULK_RATIO * G_M, G_M, MODELS["ogden_type"])
        m = self.mesh
        eta = np.repeat(np.linspace(0.0, 1.0, m.n_eta), m.n_xi)  # near the linear profile
        u = np.zeros(self.nd)
        u[0::2], u[1::2] = ux * eta, uy * eta
        self.linear.reanalyse()
        for _ in range(12):
            f, data = np.zeros(self.nd), np.zeros(self.nnz)
            assemble_bulk(u, m.conn, m.dNdX, m.wdet, self.ids, Kq, Gq, 0, True, f, self.slots, data, _NONE, _NONE)
            R = f[self.free]
            if np.max(np.abs(R)) < 1e-13 * np.max(np.abs(f)):
                break
            K = sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
            u[self.free] -= self.linear.solve(K, R)
        else:
            raise RuntimeError("Newton did not converge on the slab")
        return float(f[2 * self.top].sum()), float(f[2 * self.top + 1].sum())

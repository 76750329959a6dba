"""The discrete unit cell: bodies, dof numbering, plate coupling, residual and tangent.

Pure functions of the state: :meth:`Model.evaluate` maps (reduced dofs q, slide U,
pressure p, contact state) to the residual R and the consistent tangent K
(docs/theory.md §6–7). The solver owns the state and the step control.

Dof numbering: the full displacement vector holds the slave's dofs first, then the
master's. The reduced vector q holds the free dofs; the plate (theory §6):

* ``rigid`` top: the master's top control points share one vertical dof V (the last
  entry of q); their horizontal dofs are prescribed to U. The pressure enters as the
  force −p̄W conjugate to V.
* ``traction`` top: the top's horizontal dofs are prescribed to U, its vertical dofs are
  free and carry the dead load −p̄ ∫N_i dx.

The slave's bottom is fixed. Several full dofs map to one reduced dof (V), so
assembling straight into the reduced CSR pattern computes Tᵀ K T without forming T.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .bulk import assemble_bulk, scatter
from .contact import Contact, ContactEval, ContactState
from .geometry import BodyMap, BodyMesh, build_mesh
from .materials import MODELS
from .selfcontact import SelfContact
from .spline import gauss_points
from .texture import FourierProfile


#: ∂H_ij/∂F_kl of the 2D cofactor H = [[F₁₁, −F₁₀], [−F₀₁, F₀₀]]
_D_COFACTOR = np.zeros((2, 2, 2, 2))
_D_COFACTOR[0, 0, 1, 1] = _D_COFACTOR[1, 1, 0, 0] = 1.0
_D_COFACTOR[0, 1, 1, 0] = _D_COFACTOR[1, 0, 0, 1] = -1.0

@dataclass
class Body:
    mesh: BodyMesh
    dof0: int
    model: np.ndarray  # (n_el, n_q) material ids (materials.MODELS) per quadrature point
    Kq: np.ndarray
    Gq: np.ndarray
    #: (n_el, n_q) moduli of the linear fictitious share of each point (theory §10.5),
    #: or (0, 0) arrays where the body has none
    KLq: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    GLq: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def n_dofs(self) -> int:
        return 2 * self.mesh.n_cp


@dataclass
class Evaluation:
    R: np.ndarray
    K: sp.csr_matrix | None
    contact: ContactEval
    fx: float  # N/m, horizontal force on the master top
    fy: float  # N/m, compressive normal force on the master top
    jmin: float
    energy: float


@dataclass
class Compression:
    """The most compressed quadrature point of a state (:meth:`Model.compression`)."""

    det_f: float  # smallest det F
    part: str  # "slave", "master" (its matrix) or "particle"
    where: tuple[float, float]  # reference position, µm
    elsewhere: float  # smallest det F in the other parts

    def describe(self) -> str:
        part = {"slave": "the slave", "master": "the master", "particle": "a particle of the master"}[self.part]
        return (f"det F = {self.det_f:.3g} in {part} at ({self.where[0]:.3g}, {self.where[1]:.3g}) µm "
                f"(elsewhere ≥ {self.elsewhere:.3g})")


def body_maps(cfg) -> tuple[BodyMap, BodyMap]:
    """(slave, master) exact maps of a resolved config (textures as in SPEC §2)."""
    W = cfg.cell.width
    hs = FourierProfile.sinusoid(cfg.slave.texture.rms, W, peak_up=True)
    hm = FourierProfile.sinusoid(cfg.master.texture.rms, W, peak_up=False)
    offset = hs.extremes()[1] - hm.extremes()[0]
    return (BodyMap(W, cfg.slave.height, hs, True),
            BodyMap(W, cfg.master.height, hm, False, offset=offset, shift=cfg.mesh_shift))


class Model:
    """Discretized unit cell of a resolved :class:`tribocell.config.Config`."""

    def __init__(self, cfg, top: str | None = None, phase_fn=None):
        self.cfg = cfg
        self.top = top or cfg.loading.top
        p = cfg.solver.degree
        smap, mmap = body_maps(cfg)
        self.W = cfg.cell.width
        slave_mesh = build_mesh(smap, tuple(cfg.slave.elements), p, p + 3)
        regularized = cfg.solver.gradient_regularization > 0 and bool(cfg.master.all_particles)
        master_mesh = build_mesh(mmap, tuple(cfg.master.elements), p, p + 1, hessian=regularized)
        self.slave = self._body(slave_mesh, 0, cfg.slave)
        self.master = self._body(master_mesh, self.slave.n_dofs, cfg.master)
        if phase_fn is None and cfg.master.all_particles:
            from .phase import phase_fn as particle_phase  # theory §10

            phase_fn = particle_phase(cfg)
        self.particle_fraction = None  # (n_el, n_q) of the master, where it has particles
        self.softness = None  # (n_el, n_q): phase.Phase.softness, where it has particles
        if phase_fn is not None:  # heterogeneous master: moduli (and material ids) per point
            self.master.Kq, self.master.Gq, *extra = phase_fn(master_mesh)
            if extra:
                self.master.model = extra[0]
            if len(extra) > 1:
                self.particle_fraction = extra[1]
            if len(extra) > 2:
                self.softness = extra[2]
            if len(extra) > 4:  # the linear void (theory §10.5)
                self.master.KLq, self.master.GLq = extra[3], extra[4]
        #: the outlines of the particles softer than the matrix (theory §10.4), for the
        #: failure message of a collapsing cavity; None without such particles
        self.outlines = None
        soft = [i for i, pt in enumerate(cfg.master.all_particles) if pt.mr < 1]
        if soft and phase_fn is not None:
            from .cavity import Outlines
            from .phase import particle_circles

            self.outlines = Outlines(particle_circles(cfg, mmap), master_mesh, soft)
        self.n_full = self.slave.n_dofs + self.master.n_dofs
        h_m = self.W / cfg.master.elements[1]
        G_m = cfg.master.shear_modulus
        self.eps_n = cfg.solver.penalty * G_m / h_m
        self.eps_t = cfg.solver.penalty_tangent * G_m / h_m * self.W**2
        self.contact = Contact(master_mesh, slave_mesh, self.master.dof0, self.slave.dof0,
                               cfg.solver.contact_points, cfg.interface.mu, self.eps_n, self.eps_t,
                               cfg.solver.slip_smoothing, cfg.solver.penalty_gap, cfg.solver.projection,
                               cfg.solver.piercing_guard, cfg.solver.contact_reach)
        #: contact between the walls of soft particles' cavities (theory §10.6), or None
        self.cavity_contact = None
        if cfg.solver.cavity_contact > 0 and self.outlines is not None:
            from .cavity import CavityContact
            from .phase import particle_circles

            self.cavity_contact = CavityContact(particle_circles(cfg, mmap), master_mesh, self.outlines.indices,
                                                self.master.dof0, self.eps_n,
                                                cfg.solver.cavity_contact * self.contact.h_min)
        self.self_contact = None  # theory §5.10
        if cfg.solver.self_contact:
            self.self_contact = SelfContact(self.contact, cfg.solver.contact_points, self.eps_n)
        self._number_dofs()
        self._build_pattern()
        soft = self._soft_elements()
        self._gradient = None  # (elements, dofs, matrices, CSR values) of theory §10.2
        if regularized and soft is not None:
            self._gradient = self._gradient_term(cfg.solver.gradient_regularization * G_m, *soft)
        self._barrier = None  # (elements, dofs, weights κ_b G_m s w) of theory §10.3
        if cfg.solver.cavity_barrier > 0 and soft is not None:
            els, dofs = soft
            weights = cfg.solver.cavity_barrier * G_m * self.softness[els] * master_mesh.wdet[els]
            self._barrier = (els, dofs, weights)
        self.timings = {"bulk": 0.0, "contact": 0.0, "n_evaluations": 0, "n_bulk_reused": 0}
        self._bulk_last = None  # (u, f, data, energy, min J) of the last bulk evaluation

    @staticmethod
    def _body(mesh, dof0, bcfg):
        K = bcfg.bulk_ratio * bcfg.shear_modulus
        shape = mesh.wdet.shape
        return Body(mesh, dof0, np.full(shape, MODELS[bcfg.material], np.int64), np.full(shape, K),
                    np.full(shape, bcfg.shear_modulus))

    # ------------------------------------------------------------ numbering
    def _number_dofs(self):
        eq = np.zeros(self.n_full, np.int64)
        s, m = self.slave, self.master
        bottom = s.dof0 + 2 * s.mesh.far_row
        eq[bottom] = -1
        eq[bottom + 1] = -1
        top = m.dof0 + 2 * m.mesh.far_row
        self.top_x, self.top_y = top, top + 1
        eq[self.top_x] = -1
        if self.top == "rigid":
            eq[self.top_y] = -2  # numbered last, all to one dof
        elif self.top != "traction":
            raise ValueError(f"loading.top must be 'rigid' or 'traction', got {self.top!r}")
        free = eq == 0
        eq[free] = np.arange(free.sum())
        n = int(free.sum())
        if self.top == "rigid":
            eq[self.top_y] = n
            self.v_dof = n
            n += 1
        else:
            self.v_dof = None
        self.eq = eq
        self.n = n
        # consistent nodal loads of a unit pressure on the flat top (per control point)
        bx = m.mesh.bx
        xq, wq, eq_el = gauss_points(bx.n_elements, bx.degree + 1)
        Nq, iq = bx.eval(xq, 0, eq_el)
        load = np.zeros(bx.n_functions)
        np.add.at(load, iq, wq[:, None] * Nq * self.W)
        self.f_ext_unit = np.zeros(n)  # reduced external force per unit pressure (downward)
        np.add.at(self.f_ext_unit, eq[self.top_y], -load)

    def _element_eqs(self, body):
        d = body.dof0 + 2 * body.mesh.conn  # (n_el, n_loc)
        dofs = np.stack([d, d + 1], axis=-1).reshape(d.shape[0], -1)
        return self.eq[dofs]

    def _build_pattern(self):
        n = self.n
        keys = []
        self._bulk_eqs = []
        for body in (self.slave, self.master):
            e = self._element_eqs(body)
            self._bulk_eqs.append(e)
            r = np.broadcast_to(e[:, :, None], e.shape + (e.shape[1],))
            c = np.broadcast_to(e[:, None, :], e.shape + (e.shape[1],))
            ok = (r >= 0) & (c >= 0)
            keys.append((r * n + c)[ok])
        ceq = self.eq[self.contact.cdofs]
        self.contact_eq = ceq
        r, c = np.meshgrid(ceq, ceq, indexing="ij")
        ok = (r >= 0) & (c >= 0)
        keys.append((r * n + c)[ok])
        if self.cavity_contact is not None:  # any two of its outline's points may meet
            weq = self.eq[self.cavity_contact.dofs]
            r, c = np.meshgrid(weq, weq, indexing="ij")
            ok = (r >= 0) & (c >= 0)
            keys.append((r * n + c)[ok])
        keys.append(np.arange(n) * n + np.arange(n))  # keep the diagonal
        ukeys = np.unique(np.concatenate(keys))
        rows, cols = ukeys // n, ukeys % n
        self.indices = cols.astype(np.int32)
        self.indptr = np.zeros(n + 1, np.int32)
        np.cumsum(np.bincount(rows, minlength=n), out=self.indptr[1:])
        self.nnz = len(ukeys)

        def slots(r, c):
            k = r * n + c
            s = np.searchsorted(ukeys, k)
            return np.where((r >= 0) & (c >= 0), s, -1).astype(np.int64)

        self._bulk_slots = []
        self._no_data = np.zeros(0)  # the CSR values of a residual-only evaluation
        for e in self._bulk_eqs:
            self._bulk_slots.append(slots(e[:, :, None], e[:, None, :]))
        rr, cc = np.meshgrid(ceq, ceq, indexing="ij")
        self._contact_slots = slots(rr, cc)
        self._contact_ok = self._contact_slots >= 0
        self._contact_slots_ok = self._contact_slots[self._contact_ok]
        if self.cavity_contact is not None:
            ws = slots(weq[:, None], weq[None, :])
            self._cavity_slots = (ws >= 0, ws[ws >= 0])
        self.diag_slots = slots(np.arange(n), np.arange(n))
        # CSR entries of V's row and column (zeroed under displacement control of V)
        self.v_slots = np.flatnonzero((rows == self.v_dof) | (cols == self.v_dof)) \
            if self.v_dof is not None else np.zeros(0, np.int64)

    # ------------------------------------------------------------ maps
    def expand(self, q: np.ndarray, U: float) -> np.ndarray:
        """Full displacement vector from reduced dofs q and slide U."""
        u = np.zeros(self.n_full)
        free = self.eq >= 0
        u[free] = q[self.eq[free]]
        u[self.top_x] = U
        return u

    def reduce(self, u: np.ndarray) -> np.ndarray:
        """Reduced dofs of a full displacement vector (V = mean top displacement)."""
        q = np.zeros(self.n)
        free = self.eq >= 0
        q[self.eq[free]] = u[free]
        if self.v_dof is not None:
            q[self.v_dof] = u[self.top_y].mean()
        return q

    def normal_disp(self, q: np.ndarray) -> float:
        """V: vertical displacement of the master top (mean for a traction top), µm."""
        if self.v_dof is not None:
            return float(q[self.v_dof])
        return float(np.mean(q[self.eq[self.top_y]]))

    def compression(self, q: np.ndarray, U: float) -> Compression:
        """The smallest det F at the quadrature points of the state (q, U) and where it is
        (docs/theory.md §7.10, the compression clause of a failure)."""
        u = self.expand(q, U)
        parts = {}
        for name, body in (("slave", self.slave), ("master", self.master)):
            mesh = body.mesh
            ue = u[body.dof0 : body.dof0 + body.n_dofs].reshape(-1, 2)[mesh.conn]  # (n_el, n_loc, 2)
            F = np.eye(2) + np.einsum("eai,eqaj->eqij", ue, mesh.dNdX)
            J = F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]
            if name == "master" and self.particle_fraction is not None:
                inside = self.particle_fraction >= 0.5
                parts["particle"] = (J[inside], mesh.Xq[inside])
                J, X = J[~inside], mesh.Xq[~inside]
            else:
                X = mesh.Xq.reshape(-1, 2)
            parts[name] = (J.ravel(), X.reshape(-1, 2))
        mins = {k: (float(J.min()), X[np.argmin(J)]) for k, (J, X) in parts.items() if J.size}
        part = min(mins, key=lambda k: mins[k][0])
        others = [v[0] for k, v in mins.items() if k != part]
        return Compression(mins[part][0], part, tuple(float(x) for x in mins[part][1]),
                           min(others) if others else float("nan"))

    def outline_state(self, q: np.ndarray, U: float) -> list:
        """How far each soft particle's outline has closed in the state (q, U)
        (:class:`tribocell.cavity.Outline`; empty without soft particles)."""
        if self.outlines is None:
            return []
        return self.outlines.state(self._master_cp(self.expand(q, U)))

    def _master_cp(self, u: np.ndarray) -> np.ndarray:
        """(n_cp, 2): the master's control-point displacements in the full vector ``u``."""
        return u[self.master.dof0 : self.master.dof0 + self.master.n_dofs].reshape(-1, 2)

    def cavity_contact_state(self, q: np.ndarray, U: float) -> tuple[int, float]:
        """(pairs in contact, their closest distance in µm) of the cavity contact (theory
        §10.6) in the state (q, U); (0, inf) without contact there or without the option."""
        cc = self.cavity_contact
        if cc is None:
            return 0, float("inf")
        cc.evaluate(self._master_cp(self.expand(q, U)), False)
        return cc.n_active, cc.closest

    def initial_state(self) -> ContactState:
        return self.contact.initial_state()

    def mass_data(self, density: float) -> np.ndarray:
        """Consistent mass matrix ∫ρ N_a N_b dA (theory §7.8 eq. 7.5) in the reduced CSR pattern.

        ``density`` in MPa·µs²/µm² (units.density_to_internal). Rows and columns of
        prescribed dofs drop out: the plate's horizontal motion U(t) = v̄t has no
        acceleration; the rigid plate's vertical dof V collects the mass of its row.
        """
        data = np.zeros(self.nnz)
        for body, slots in zip((self.slave, self.master), self._bulk_slots):
            N, w = body.mesh.N, body.mesh.wdet
            m = density * np.einsum("eq,eqa,eqb->eab", w, N, N)
            n_el, n_loc = body.mesh.conn.shape
            me = np.zeros((n_el, 2 * n_loc, 2 * n_loc))
            me[:, 0::2, 0::2] = m
            me[:, 1::2, 1::2] = m
            scatter(me, slots, data)
        return data

    def _soft_elements(self):
        """(elements, their full dofs (n, 2 n_loc): x then y of each control point) of the master
        that hold particle softer than the matrix (softness > 0), the support of the
        regularizations of theory §10.2–10.3; None where there are none."""
        if self.softness is None or not np.any(self.softness > 0):
            return None
        els = np.flatnonzero(np.any(self.softness > 0, axis=1))
        d = self.master.dof0 + 2 * self.master.mesh.conn[els]
        return els, np.stack([d, d + 1], axis=-1).reshape(len(els), -1)

    def _gradient_term(self, k_scale: float, els, dofs):
        """The strain-gradient regularization of the soft particles' phase (theory §10.2,
        eq. 10.5): Ψ_r = ½ Σ_q k_r s_q w_q Σ_i |∇∇u_i|² with k_r = γ_r G_m h² and s_q the
        softness (Σ_c φ_c max(0, 1 − MR_c)), a quadratic energy, so its element matrices
        are assembled once, on the soft elements ``els`` with their full ``dofs``. Returns
        those, their matrices and the values in the CSR pattern."""
        mesh, phi = self.master.mesh, self.softness
        h = min(self.W / mesh.bx.n_elements, mesh.map.height / mesh.by.n_elements)
        H = mesh.d2NdX2[els]  # (n, n_q, n_loc, 3): XX, XY, YY
        w = k_scale * h * h * phi[els] * mesh.wdet[els]
        m = np.einsum("eq,eqac,eqbc,c->eab", w, H, H, np.array([1.0, 2.0, 1.0]))
        n_loc = m.shape[1]
        ke = np.zeros((len(els), 2 * n_loc, 2 * n_loc))
        ke[:, 0::2, 0::2] = m
        ke[:, 1::2, 1::2] = m
        data = np.zeros(self.nnz)
        scatter(ke, self._bulk_slots[1][els], data)
        return els, dofs, ke, data

    def _barrier_term(self, u, f, data) -> float:
        """Add the cavity barrier of theory §10.3, Ψ_b = Σ_q ½ c_q ⟨J_b − J_q⟩² with
        c_q = κ_b G_m s_q × (the point's weight × det J of the map), to the forces ``f``
        and (unless None) the CSR values ``data``; return its energy. Only the elements
        that hold soft particle count."""
        els, dofs, w = self._barrier
        mesh = self.master.mesh
        G = mesh.dNdX[els]  # (n, n_q, n_loc, 2)
        ue = u[dofs].reshape(len(els), -1, 2)
        F = np.eye(2) + np.einsum("eai,eqaj->eqij", ue, G)
        J = F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]
        g = np.maximum(0.0, self.cfg.solver.cavity_barrier_j - J)
        act = np.any(g > 0, axis=1)  # the elements with a point below J_b; the rest add exact zeros
        if not act.any():
            return 0.0
        els, dofs, w, G, F, J, g = els[act], dofs[act], w[act], G[act], F[act], J[act], g[act]
        # cofactor H = ∂J/∂F; P = ψ' H with ψ' = −w g; A = ψ'' H⊗H + ψ' ∂H/∂F, ψ'' = w [J < J_b]
        H = np.stack([np.stack([F[..., 1, 1], -F[..., 1, 0]], -1),
                      np.stack([-F[..., 0, 1], F[..., 0, 0]], -1)], -2)
        dpsi = -w * g
        fe = np.einsum("eq,eqij,eqaj->eai", dpsi, H, G).reshape(len(els), -1)
        np.add.at(f, dofs, fe)
        if data is not None:
            HH = np.einsum("eqij,eqkl->eqijkl", H, H)
            # in 2D the cofactor is linear in F, ∂H/∂F a constant (defined for every J, as
            # the linear void's inverted points need, theory §10.5)
            A = (w * (g > 0))[..., None, None, None, None] * HH + dpsi[..., None, None, None, None] * _D_COFACTOR
            ke = np.einsum("eqaj,eqijkl,eqbl->eaibk", G, A, G, optimize=True).reshape(fe.shape + fe.shape[-1:])
            scatter(ke, self._bulk_slots[1][els], data)
        return 0.5 * float(np.sum(w * g * g))

    # ------------------------------------------------------------ evaluation
    def _bulk(self, u, want_matrix):
        """Bulk forces, CSR tangent values (None without the matrix), strain energy and
        minimum J at the full displacement ``u``.

        The bulk depends on u alone, and u often repeats: each augmentation of a step
        starts where the last Newton solve ended, and the check of a held solution
        against the free contact states (theory §7.2) re-evaluates the same point. The
        last result is therefore kept and reused when u is bitwise the same (and it has
        the tangent if one is wanted). The caller must not modify the returned arrays.
        """
        last = self._bulk_last
        if last is not None and (last[2] is not None or not want_matrix) and np.array_equal(last[0], u):
            self.timings["n_bulk_reused"] += 1
            return last[1:]
        f = np.zeros(self.n_full)
        data = np.zeros(self.nnz) if want_matrix else None
        energy, jmin = 0.0, np.inf
        for body, slots in zip((self.slave, self.master), self._bulk_slots):
            e, j = assemble_bulk(u, body.mesh.conn, body.mesh.dNdX, body.mesh.wdet, body.model,
                                 body.Kq, body.Gq, body.dof0, want_matrix, f, slots,
                                 data if want_matrix else self._no_data, body.KLq, body.GLq)
            energy += e
            jmin = min(jmin, j)
        if self._gradient is not None:
            _, dofs, ke, reg = self._gradient
            fe = np.einsum("eab,eb->ea", ke, u[dofs])
            np.add.at(f, dofs, fe)
            energy += 0.5 * float(np.sum(fe * u[dofs]))
            if want_matrix:
                data += reg
        if self._barrier is not None:
            energy += self._barrier_term(u, f, data)
        if self.cavity_contact is not None:
            fc, Kc, ec = self.cavity_contact.evaluate(self._master_cp(u), want_matrix)
            if ec > 0:
                f[self.cavity_contact.dofs] += fc
                energy += ec
                if want_matrix:
                    ok, s = self._cavity_slots
                    data += np.bincount(s, weights=Kc[ok], minlength=self.nnz)
        self._bulk_last = (u.copy(), f, data, energy, jmin)
        return f, data, energy, jmin

    def evaluate(self, q, U, pressure, cstate: ContactState, want_matrix=True) -> Evaluation:
        u = self.expand(q, U)
        t0 = time.perf_counter()
        f, data, energy, jmin = self._bulk(u, want_matrix)
        f = f.copy()
        t1 = time.perf_counter()
        cev = self.contact.evaluate(u, cstate, want_matrix)
        f[self.contact.cdofs] += cev.f
        Kc = cev.K
        if self.self_contact is not None:
            fs, Ks, es = self.self_contact.evaluate(u, want_matrix)
            if es > 0:
                f[self.contact.cdofs] += fs
                energy += es
                if want_matrix:
                    Kc = Kc + Ks
        if want_matrix:  # a new array: the bulk values stay as they were for reuse
            data = data + np.bincount(self._contact_slots_ok, weights=Kc[self._contact_ok],
                                      minlength=self.nnz)
        self.timings["bulk"] += t1 - t0
        self.timings["contact"] += time.perf_counter() - t1
        self.timings["n_evaluations"] += 1
        free = self.eq >= 0
        R = np.bincount(self.eq[free], weights=f[free], minlength=self.n) - pressure * self.f_ext_unit
        K = sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n)) if want_matrix else None
        fx = float(np.sum(f[self.top_x]))
        fy = float(-np.sum(f[self.top_y]))
        return Evaluation(R, K, cev, fx, fy, jmin, energy)

"""Particles → material phase at the master's quadrature points (docs/theory.md §10).

Each Gauss point q of the master owns a *tile* of its element: the tensor product of
the intervals that the cumulative Gauss weights cut out of the element's parameter
ranges (the tile's parametric area is exactly w_q, and it holds its Gauss point).
The particle volume fraction of a tile,

    φ_q = |tile ∩ particles| / |tile|        (physical areas, µm²),

is integrated exactly up to round-off, not sampled: for fixed x the master map is
affine in η, so the length of a vertical tile column inside a circle is a closed-form
expression of x; the remaining integral over x is done in the angle θ of the
substitution x = x_c + r sin θ (which removes the square-root end points), split at
every kink (where the circle crosses a tile edge), with Gauss points on each smooth
piece. Hence the particle area is πr² to round-off and φ depends smoothly on the
particle position (α, d): nothing hops from one point to the next.

The moduli at q mix the phases arithmetically,

    G_q = G_m + Σ_c φ_{c,q} (G_c − G_m),   K_q likewise,

which is the exact tile integral of the strain energy when F is uniform over the tile:
both energies of :mod:`tribocell.materials` are linear in (K, G). With MR = 1 the
difference G_c − G_m is exactly 0, so the homogeneous moduli come back bit for bit.
A point mixing two different material models takes the model of its largest phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erfc

from .config import graded_min_radius
from .materials import MODELS

#: Gauss points on each smooth piece of the θ-integral (the pieces are short)
_PIECE_POINTS = 8
#: samples of θ over the circle to bracket the crossings of arcs and tile edges
_BRACKET_SAMPLES = 4001


@dataclass(frozen=True)
class Circle:
    """A particle in the master's physical reference frame (µm, MPa)."""

    x: float  # centre, before periodic wrapping (0 ≤ x ≤ W)
    y: float  # centre height in the cell frame (the master's mean contact line is at map.offset)
    r: float
    shear_modulus: float
    bulk_modulus: float
    model: int  # materials.MODELS id


@dataclass
class Phase:
    """Particle fractions at the master's quadrature points."""

    circles: list[Circle]
    phi: np.ndarray  # (n_circles, n_el, n_q) fraction of each quadrature tile inside circle c
    area: np.ndarray  # (n_circles,) µm², exact particle area inside the master (integrated)
    tile_area: np.ndarray  # (n_el, n_q) µm², physical area of each tile
    #: True: φ is a graded boundary sampled at the points (:func:`graded_phase`), not
    #: the tiles' exact fractions of the sharp circle
    graded: bool = False

    @property
    def fraction(self) -> np.ndarray:
        """(n_el, n_q) total particle fraction of each tile."""
        return self.phi.sum(axis=0)

    def softness(self, G_m: float) -> np.ndarray:
        """(n_el, n_q) Σ_c φ_c max(0, 1 − G_c/G_m): where the particles are softer than the
        matrix, and by how much (the weight of the regularization of theory §10.2; 0 for
        MR ≥ 1, so MR = 1 stays the homogeneous master)."""
        out = np.zeros(self.phi.shape[1:])
        for c, phi in zip(self.circles, self.phi):
            out += phi * max(0.0, 1.0 - c.shear_modulus / G_m)
        return out

    def quadrature_area(self, wdet: np.ndarray) -> np.ndarray:
        """(n_circles,) µm², particle areas as the bulk quadrature sees them: Σ_q wdet φ."""
        return np.einsum("ceq,eq->c", self.phi, wdet)

    def moduli(self, K_m: float, G_m: float, model_m: int):
        """(Kq, Gq, model_q) arrays of shape (n_el, n_q); MR = 1 gives K_m, G_m exactly.

        Sharp tiles mix the moduli arithmetically (the exact tile integral for a uniform
        F). A graded boundary (:func:`graded_phase`) mixes by the Wiener bound nearer
        the matrix: the moduli for a particle softer than the matrix, the compliances
        for a stiffer one (theory §10, eq. 10.8)."""
        Kq, Gq = mixed_moduli(self.circles, self.phi, K_m, G_m, self.graded)
        return Kq, Gq, mixed_models(self.circles, self.phi, model_m)

    def linear_split(self, K_m: float, G_m: float, bound: float):
        """(Kq, Gq, KLq, GLq) of the linear void (theory §10.5): the particles with
        MR ≤ ``bound`` leave the hyperelastic moduli (Kq, Gq) with their share and carry
        it as the moduli (KLq, GLq) of a small-strain linear energy. Where they fill a
        tile (to 1e-9) its hyperelastic moduli are exactly 0, so its J is not checked."""
        void = [i for i, c in enumerate(self.circles) if c.shear_modulus <= bound * G_m]
        rest = [i for i in range(len(self.circles)) if i not in void]
        K, G = mixed_moduli([self.circles[i] for i in rest], self.phi[rest], K_m, G_m, self.graded)
        fv = self.phi[void].sum(axis=0)
        K = np.maximum(K - fv * K_m, 0.0)
        G = np.maximum(G - fv * G_m, 0.0)
        full = fv > 1.0 - 1e-9
        K[full], G[full] = 0.0, 0.0
        KL = sum(self.phi[i] * self.circles[i].bulk_modulus for i in void)
        GL = sum(self.phi[i] * self.circles[i].shear_modulus for i in void)
        return K, G, KL * np.ones_like(K), GL * np.ones_like(G)


def particle_circles(cfg, master_map) -> list[Circle]:
    """Circles of a resolved config's particles (SPEC §2): centre x = W/2 (1 + α),
    y = mean contact line + 0.3 µm + d; K_p = bulk_ratio · G_p, G_p = MR · G_m."""
    m = cfg.master
    W = cfg.cell.width
    out = []
    for p in m.all_particles:
        x, y_rel = p.centre(W)
        G = p.mr * m.shear_modulus
        material = p.material or m.material
        out.append(Circle(x, master_map.offset + y_rel, p.radius_in(W, m.height), G,
                          m.bulk_ratio * G, MODELS[material]))
    return out


def _tile_edges(n_elements: int, n_gauss: int) -> np.ndarray:
    """Parameter values of the tile edges on [0, 1] (n_elements · n_gauss + 1)."""
    _, w = np.polynomial.legendre.leggauss(n_gauss)
    cum = np.concatenate([[0.0], np.cumsum(w) / 2.0])
    cum[-1] = 1.0
    e = np.arange(n_elements)[:, None]
    edges = ((e + cum[None, :-1]) / n_elements).ravel()
    return np.append(edges, 1.0)


def _gauss_on(a: np.ndarray, b: np.ndarray, n: int):
    """Points and weights of an n-point Gauss rule on each interval [a_i, b_i]."""
    g, w = np.polynomial.legendre.leggauss(n)
    half = 0.5 * (b - a)
    pts = 0.5 * (a + b)[:, None] + half[:, None] * g[None, :]
    return pts, half[:, None] * w[None, :]


def _crossings(bmap, eta_edges, xc, yc, r, th_lo, th_hi) -> np.ndarray:
    """θ where the circle's upper or lower arc crosses a tile edge η = const."""
    th = np.linspace(th_lo, th_hi, _BRACKET_SAMPLES)
    x = xc + r * np.sin(th)
    hx = bmap.profile(x)
    # edge curves Y_e(x) = c + h(x)(1 − η_e) + H η_e, shape (n_theta, n_edges)
    Ye = bmap.offset + hx[:, None] * (1.0 - eta_edges[None, :]) + bmap.height * eta_edges[None, :]
    roots = []
    for sign in (1.0, -1.0):
        f = yc + sign * r * np.cos(th)[:, None] - Ye
        i, j = np.nonzero(np.signbit(f[:-1]) != np.signbit(f[1:]))
        if i.size == 0:
            continue
        a, b = th[i], th[i + 1]
        fa = f[i, j]
        eta = eta_edges[j]
        for _ in range(60):  # bisection: robust and, vectorized, cheap
            mid = 0.5 * (a + b)
            xm = xc + r * np.sin(mid)
            fm = yc + sign * r * np.cos(mid) - (bmap.offset + bmap.profile(xm) * (1.0 - eta)
                                                + bmap.height * eta)
            left = np.signbit(fm) == np.signbit(fa)
            a = np.where(left, mid, a)
            fa = np.where(left, fm, fa)
            b = np.where(left, b, mid)
        roots.append(0.5 * (a + b))
    return np.concatenate(roots) if roots else np.zeros(0)


def _circle_tiles(bmap, x_edges, eta_edges, xc, yc, r) -> np.ndarray:
    """∫ of the circle's indicator over each tile (n_xtiles, n_etatiles), µm²."""
    x0, x1 = x_edges[0], x_edges[-1]  # the mesh's period [s, s + W)
    out = np.zeros((len(x_edges) - 1, len(eta_edges) - 1))
    if xc + r <= x0 or xc - r >= x1:
        return out
    th_lo = np.arcsin(np.clip((x0 - xc) / r, -1.0, 1.0))
    th_hi = np.arcsin(np.clip((x1 - xc) / r, -1.0, 1.0))
    inside = x_edges[(x_edges > xc - r) & (x_edges < xc + r)]
    breaks = np.concatenate([[th_lo, th_hi], np.arcsin(np.clip((inside - xc) / r, -1.0, 1.0)),
                             _crossings(bmap, eta_edges, xc, yc, r, th_lo, th_hi)])
    breaks = np.unique(np.clip(breaks, th_lo, th_hi))
    a, b = breaks[:-1], breaks[1:]
    keep = b > a
    a, b = a[keep], b[keep]
    th, w = _gauss_on(a, b, _PIECE_POINTS)  # (n_pieces, n_points)
    x = xc + r * np.sin(th)
    half = r * np.cos(th)  # half chord; also dx/dθ
    hx = bmap.profile(x)
    Ye = (bmap.offset + hx[..., None] * (1.0 - eta_edges) + bmap.height * eta_edges)
    lo = np.maximum(Ye[..., :-1], (yc - half)[..., None])
    hi = np.minimum(Ye[..., 1:], (yc + half)[..., None])
    L = np.clip(hi - lo, 0.0, None)  # (n_pieces, n_points, n_etatiles)
    piece = np.einsum("pk,pk,pkj->pj", w, half, L)
    col = np.clip(np.searchsorted(x_edges, xc + r * np.sin(0.5 * (a + b))) - 1, 0, len(x_edges) - 2)
    np.add.at(out, col, piece)
    return out


def tile_areas(bmap, x_edges, eta_edges) -> np.ndarray:
    """(n_xtiles, n_etatiles) µm², ∫ (H − h(x)) dx · Δη over each tile."""
    x, w = _gauss_on(x_edges[:-1], x_edges[1:], _PIECE_POINTS)
    col = np.sum(w * (bmap.height - bmap.profile(x)), axis=1)
    return col[:, None] * np.diff(eta_edges)[None, :]


def _to_quadrature(tiles: np.ndarray, nx: int, ny: int, ng: int) -> np.ndarray:
    """(nx·ng, ny·ng) tile array → (n_el, n_q) with el = a + nx b, q = qa + ng qb."""
    t = tiles.reshape(nx, ng, ny, ng).transpose(2, 0, 3, 1)
    return t.reshape(ny * nx, ng * ng)


def build_phase(circles: list[Circle], bmap, elements: tuple[int, int], n_gauss: int) -> Phase:
    """Particle fractions of the quadrature tiles of the master mesh ``build_mesh(bmap,
    elements, degree, n_gauss)``; a circle crossing the mesh's ends x = s, s + W wraps
    around."""
    ny, nx = elements
    W = bmap.width
    x_edges = W * _tile_edges(nx, n_gauss) + bmap.shift
    eta_edges = _tile_edges(ny, n_gauss)
    area_t = tile_areas(bmap, x_edges, eta_edges)
    phis, areas = [], []
    for c in circles:
        inside = np.zeros_like(area_t)
        for k in (-1, 0, 1):  # periodic images
            inside += _circle_tiles(bmap, x_edges, eta_edges, c.x + k * W, c.y, c.r)
        areas.append(inside.sum())
        phis.append(_to_quadrature(np.clip(inside / area_t, 0.0, 1.0), nx, ny, n_gauss))
    phi = np.array(phis).reshape(len(circles), nx * ny, n_gauss * n_gauss)
    return Phase(list(circles), phi, np.array(areas), _to_quadrature(area_t, nx, ny, n_gauss))


def mixed_moduli(circles, phi: np.ndarray, K_m: float, G_m: float, graded: bool):
    """(K, G) where the particles ``circles`` have the fractions ``phi`` (n_circles, ...):
    arithmetic mixing (eq. 10.4), or with ``graded`` the Wiener bound nearer the
    matrix (eq. 10.8): the softer particles' terms in the moduli, then the stiffer
    ones' in the compliances."""
    K = np.full(phi.shape[1:], K_m)
    G = np.full(phi.shape[1:], G_m)
    stiff = []
    for c, f in zip(circles, phi):
        if graded and c.shear_modulus > G_m:
            stiff.append((c, f))
            continue
        K += f * (c.bulk_modulus - K_m)
        G += f * (c.shear_modulus - G_m)
    if stiff:
        Kc, Gc = 1.0 / K, 1.0 / G
        for c, f in stiff:
            Kc += f * (1.0 / c.bulk_modulus - 1.0 / K_m)
            Gc += f * (1.0 / c.shear_modulus - 1.0 / G_m)
        K, G = 1.0 / Kc, 1.0 / Gc
    return K, G


def mixed_models(circles, phi: np.ndarray, model_m: int) -> np.ndarray:
    """Material ids where the particles have the fractions ``phi``: the model of the
    largest phase (the matrix's, ``model_m``, where every particle has its model)."""
    model = np.full(phi.shape[1:], model_m, np.int64)
    if any(c.model != model_m for c in circles):
        weights = np.concatenate([(1.0 - phi.sum(axis=0))[None], phi])
        ids = np.array([model_m] + [c.model for c in circles], np.int64)
        model = ids[np.argmax(weights, axis=0)]
    return model


def graded_fractions(circles, X: np.ndarray, W: float, width: float) -> np.ndarray:
    """(n_circles, ...) the graded phase of eq. 10.7 at the reference points X (..., 2),
    summed over the periodic images (W the cell width, ``width`` w in µm)."""
    out = []
    for c in circles:
        if not c.r > graded_min_radius(width):
            raise ValueError(f"a graded boundary {width:.3g} µm wide needs particle radii above "
                             f"{graded_min_radius(width):.3g} µm; this particle's is {c.r:.3g} µm "
                             "(solver.particle_boundary_width)")
        rg = np.sqrt(c.r * c.r - width * width / (2.0 * np.pi))
        phi = np.zeros(X.shape[:-1])
        for k in (-1, 0, 1):  # periodic images
            rho = np.hypot(X[..., 0] - (c.x + k * W), X[..., 1] - c.y)
            phi += graded_profile((rho - rg) / width)
        out.append(np.clip(phi, 0.0, 1.0))
    return np.array(out)


def graded_profile(s: np.ndarray) -> np.ndarray:
    """S(s) = ½ erfc(√π s): the phase at s widths outside the boundary (S(0) = ½, slope
    −1 there, S(s) + S(−s) = 1; theory eq. 10.7)."""
    return 0.5 * erfc(np.sqrt(np.pi) * s)


def graded_phase(circles: list[Circle], mesh, width: float) -> Phase:
    """Particle fractions of a graded boundary of width ``width`` (µm) at the master's
    quadrature points (theory §10, eq. 10.7): φ = S((ρ − r_g)/w), ρ the distance to the
    centre, summed over the periodic images, with r_g² = r² − w²/(2π), so that
    ∫φ dA = πr² for a particle whose band (about 3 w beyond r) clears the master's
    boundary.

    φ is a smooth function of the position, so the quadrature samples it, and the
    response depends on the particle's position on the mesh only through the
    B-splines' approximation of a boundary layer w wide, which falls off exponentially
    in w/h (docs/verification.md §6, benchmarks/phase_jitter.py)."""
    phi = graded_fractions(circles, mesh.Xq, mesh.map.width, width)
    area = np.einsum("ceq,eq->c", phi, mesh.wdet)
    return Phase(list(circles), phi, area, mesh.wdet.copy(), graded=True)


def master_phase(cfg, master_map=None, n_gauss: int | None = None, mesh=None) -> Phase:
    """The Phase of a resolved config's particles on its master mesh (``mesh``: that
    mesh, where the caller has it; a graded boundary needs its quadrature points)."""
    if master_map is None:
        from .model import body_maps

        master_map = mesh.map if mesh is not None else body_maps(cfg)[1]
    if n_gauss is None:
        n_gauss = cfg.solver.degree + 1  # as Model builds the master mesh
    circles = particle_circles(cfg, master_map)
    if cfg.solver.particle_boundary == "graded":
        if mesh is None:
            from .geometry import build_mesh

            mesh = build_mesh(master_map, tuple(cfg.master.elements), cfg.solver.degree, n_gauss)
        return graded_phase(circles, mesh, cfg.boundary_width)
    return build_phase(circles, master_map, tuple(cfg.master.elements), n_gauss)


def phase_fn(cfg):
    """``Model``'s hook: mesh → (Kq, Gq, model_q, fraction, softness) for the particles of
    ``cfg`` (fraction: the particle fraction of each quadrature tile; softness:
    :meth:`Phase.softness`), and the linear void's (KLq, GLq) after them where
    ``solver.linear_void`` takes a particle (with Kq, Gq the matrix's share)."""
    m = cfg.master

    def fn(mesh):
        n_gauss = math.isqrt(mesh.wdet.shape[1])
        ph = master_phase(cfg, mesh.map, n_gauss, mesh)
        K_m, G_m = m.bulk_ratio * m.shear_modulus, m.shear_modulus
        Kq, Gq, model = ph.moduli(K_m, G_m, MODELS[m.material])
        linear = ()
        bound = cfg.solver.linear_void
        if bound > 0 and any(p.mr <= bound for p in m.all_particles):
            Kq, Gq, *linear = ph.linear_split(K_m, G_m, bound)
        return (Kq, Gq, model, ph.fraction, ph.softness(G_m), *linear)

    return fn

"""Deformed-state pictures of stored steps: snapshots and animations (SPEC §5 study 3).

A run with ``solver.store_fields = true`` writes the control-point displacements of
its steps to ``result.nc`` (``snapshot_u``, see :mod:`tribocell.store`). Everything
else is rebuilt from the resolved config stored with them: the exact body maps, the
B-spline bases and the particles. On a fine (ξ, η) grid of each body this module
evaluates the reference position X, the displacement u = Σ N_i M_j u_ij, the
deformation gradient F = I + ∂u/∂(ξ,η) J⁻¹ and the Cauchy stress
σ = P Fᵀ / J of the body's material (plane strain: σ₃₃ = (2ψ₁ + J ψ_J)/J,
docs/theory.md §1). The colour of the pictures is the von Mises stress of σ, in MPa.

Moduli on the grid use the sharp particle indicator (a grid point is in a particle
or not): a picture shows the particle as it is, while the solver uses the tile
fractions of :mod:`tribocell.phase`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, tomllib
from .materials import MODELS, energy_derivatives

#: samples per element along ξ and η on the picture grid
SAMPLES_PER_ELEMENT = (6, 3)


@dataclass
class CellView:
    """What is needed to evaluate the fields of a stored result."""

    config: Config
    maps: dict  # "slave" / "master" -> BodyMap
    bases: dict  # name -> (Basis1D along ξ, Basis1D along η)
    dof0: dict  # name -> offset of the body's dofs in the full vector
    circles: list  # tribocell.phase.Circle


def cell_view(config: Config) -> CellView:
    """Maps, bases and particles of a resolved config (as :class:`tribocell.model.Model`)."""
    from .model import body_maps
    from .phase import particle_circles
    from .spline import Basis1D

    cfg = config.resolve()
    smap, mmap = body_maps(cfg)
    p = cfg.solver.degree
    bases = {name: (Basis1D(p, body.elements[1], periodic=True), Basis1D(p, body.elements[0], periodic=False))
             for name, body in (("slave", cfg.slave), ("master", cfg.master))}
    n_slave = 2 * bases["slave"][0].n_functions * bases["slave"][1].n_functions
    return CellView(cfg, {"slave": smap, "master": mmap}, bases, {"slave": 0, "master": n_slave},
                    particle_circles(cfg, mmap))


def view_of(ds) -> CellView:
    """The CellView of a result Dataset (config from its attributes)."""
    return cell_view(Config.model_validate(tomllib.loads(ds.attrs["config"])))


def grid_params(view: CellView, body: str, samples=SAMPLES_PER_ELEMENT):
    """(ξ, η) sample values of a body's picture grid (element edges included)."""
    bx, by = view.bases[body]
    xi = np.linspace(0.0, 1.0, bx.n_elements * samples[0] + 1)
    eta = np.linspace(0.0, 1.0, by.n_elements * samples[1] + 1)
    return xi, eta


def body_fields(view: CellView, body: str, u_full: np.ndarray, xi=None, eta=None) -> dict:
    """Fields of one body on the tensor grid ``xi`` × ``eta`` (arrays (n_eta, n_xi, ...)).

    Keys: ``X`` reference position (µm), ``u`` displacement (µm), ``x`` = X + u,
    ``F``, ``J``, ``sigma`` (Cauchy stress, MPa: xx, yy, zz, xy), ``von_mises`` (MPa),
    ``particle`` (index of the particle holding the point, −1 for the matrix).
    """
    if xi is None or eta is None:
        xi, eta = grid_params(view, body)
    bx, by = view.bases[body]
    bmap = view.maps[body]
    n_xi, n_eta = bx.n_functions, by.n_functions
    d0 = view.dof0[body]
    U = np.asarray(u_full, float)[d0 : d0 + 2 * n_xi * n_eta].reshape(n_eta, n_xi, 2)
    Bx, dBx = bx.dense(xi), bx.dense(xi, 1)
    By, dBy = by.dense(eta), by.dense(eta, 1)
    u = np.einsum("ej,jic,xi->exc", By, U, Bx)
    du_dxi = np.einsum("ej,jic,xi->exc", By, U, dBx)
    du_deta = np.einsum("ej,jic,xi->exc", dBy, U, Bx)
    XI, ETA = np.meshgrid(xi, eta)
    X, jac = bmap(XI, ETA)
    grad = np.stack([du_dxi, du_deta], axis=-1) @ np.linalg.inv(jac)  # ∂u_i/∂X_j
    F = grad + np.eye(2)
    K, G, model, particle = _moduli(view, body, X)
    sigma, J = _cauchy(F, K, G, model)
    s11, s22, s33, s12 = sigma
    vm = np.sqrt(0.5 * ((s11 - s22) ** 2 + (s22 - s33) ** 2 + (s33 - s11) ** 2) + 3.0 * s12**2)
    return {"X": X, "u": u, "x": X + u, "F": F, "J": J, "sigma": np.stack(sigma, axis=-1),
            "von_mises": vm, "particle": particle}


def _moduli(view: CellView, body: str, X: np.ndarray):
    cfg = view.config
    b = cfg.slave if body == "slave" else cfg.master
    shape = X.shape[:-1]
    K = np.full(shape, b.bulk_ratio * b.shear_modulus)
    G = np.full(shape, b.shear_modulus)
    model = np.full(shape, MODELS[b.material])
    particle = np.full(shape, -1)
    if body == "master" and view.circles and cfg.solver.particle_boundary == "graded":
        # the graded boundary's moduli at the picture's points (theory eq. 10.7–10.8)
        from .phase import graded_fractions, mixed_models, mixed_moduli

        phi = graded_fractions(view.circles, X, cfg.cell.width, cfg.boundary_width)
        K, G = mixed_moduli(view.circles, phi, b.bulk_ratio * b.shear_modulus, b.shear_modulus, True)
        model = mixed_models(view.circles, phi, MODELS[b.material])
        particle = np.where(phi.max(axis=0) >= 0.5, np.argmax(phi, axis=0), -1)
    elif body == "master":
        W = cfg.cell.width
        for k, c in enumerate(view.circles):
            dx = X[..., 0] - c.x
            dx -= W * np.round(dx / W)  # nearest periodic image
            inside = dx**2 + (X[..., 1] - c.y) ** 2 < c.r**2
            K[inside], G[inside], model[inside], particle[inside] = c.bulk_modulus, c.shear_modulus, c.model, k
    return K, G, model, particle


def _cauchy(F, K, G, model):
    """Cauchy stress components (xx, yy, zz, xy) in MPa and J, plane strain."""
    J = F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0]
    I1 = np.sum(F * F, axis=(-1, -2)) + 1.0
    p1 = np.zeros_like(J)
    pJ = np.zeros_like(J)
    ok = J > 0
    for m in np.unique(model):
        sel = ok & (model == m)
        # the scalar derivatives of materials.py, evaluated on arrays (plain-Python body)
        _, a, b, *_ = energy_derivatives.py_func(int(m), K[sel], G[sel], I1[sel], J[sel])
        p1[sel], pJ[sel] = a, b
    H = np.stack([np.stack([F[..., 1, 1], -F[..., 1, 0]], -1), np.stack([-F[..., 0, 1], F[..., 0, 0]], -1)], -2)
    P = 2.0 * p1[..., None, None] * F + pJ[..., None, None] * H
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.einsum("...ik,...jk->...ij", P, F) / J[..., None, None]
        s33 = (2.0 * p1 + pJ * J) / J
    nan = ~ok
    out = [s[..., 0, 0], s[..., 1, 1], s33, s[..., 0, 1]]
    for a in out:
        a[nan] = np.nan
    return out, J


# ------------------------------------------------------------------ choosing steps


def default_steps(ds) -> list[int]:
    """Stored steps at the max and the min of the MFC in the steady part (else all sliding)."""
    steps = ds["snapshot_step"].values
    mask = ds["steady"].values[steps]
    if not mask.any():
        mask = ds["sliding"].values[steps]
    if not mask.any():
        return [int(steps[-1])]
    cand = steps[mask]
    mfc = ds["mfc"].values[cand]
    return list(dict.fromkeys([int(cand[np.nanargmax(mfc)]), int(cand[np.nanargmin(mfc)])]))


def steps_at(ds, t_over_T) -> list[int]:
    """The stored sliding steps nearest to the given t/T values."""
    steps = ds["snapshot_step"].values
    sliding = steps[ds["sliding"].values[steps]]
    if sliding.size == 0:
        raise ValueError("the result holds no stored sliding step")
    t = ds["t_over_T"].values[sliding]
    return [int(sliding[np.argmin(np.abs(t - float(a)))]) for a in t_over_T]


def _field(ds, step: int) -> np.ndarray:
    steps = ds["snapshot_step"].values
    k = np.flatnonzero(steps == step)
    if k.size == 0:
        raise ValueError(f"step {step} has no stored field (stored: {steps.tolist()})")
    return ds["snapshot_u"].values[k[0]].astype(np.float64)


# ------------------------------------------------------------------ drawing


def draw_cell(ax, view: CellView, u_full: np.ndarray, *, vmax: float | None = None, title: str = "",
              zoom: tuple[float, float, float] | None = None):
    """Draw the deformed cell into ``ax``: both bodies coloured by von Mises stress
    (MPa) over one period centred on the master (periodic images fill the window),
    particle outlines (red), the contact surfaces (master white, slave black).
    ``zoom`` = (x, y, half): only the square of half-width ``half`` µm around (x, y),
    in the picture's coordinates, with the master's surface drawn point by point (so
    that a fold of it shows). Returns the colour mesh (for a colour bar)."""
    W = view.config.cell.width
    m = body_fields(view, "master", u_full)
    s = body_fields(view, "slave", u_full)
    if vmax is None:
        vmax = float(np.nanpercentile(np.concatenate([m["von_mises"].ravel(), s["von_mises"].ravel()]), 99.5))
    x0 = float(np.mean(m["x"][0, :-1, 0])) - 0.5 * W  # left end of the master's window
    shift = W * np.floor(x0 / W)
    kw = {"shading": "gouraud", "cmap": "viridis", "vmin": 0.0, "vmax": vmax, "rasterized": True}
    for k in range(-1, 3):
        ax.pcolormesh(s["x"][..., 0] + k * W - shift, s["x"][..., 1], s["von_mises"], **kw)
        ax.plot(s["x"][-1, :, 0] + k * W - shift, s["x"][-1, :, 1], color="k", lw=0.8)
    outlines = particle_outlines(view, u_full)
    for k in (-1, 0, 1):  # the master is periodic too: its images fill the window
        mesh = ax.pcolormesh(m["x"][..., 0] + k * W - shift, m["x"][..., 1], m["von_mises"], **kw)
        ax.plot(m["x"][0, :, 0] + k * W - shift, m["x"][0, :, 1], "-" if zoom is None else ".-", color="w",
                lw=1.0, ms=2)
        for outline in outlines:
            ax.plot(outline[:, 0] + k * W - shift, outline[:, 1], color="tab:red", lw=1.2)
    if zoom is None:
        ax.set_xlim(x0 - shift - 0.02 * W, x0 - shift + 1.02 * W)
        ax.set_ylim(float(np.nanmin(s["x"][..., 1])), float(np.nanmax(m["x"][..., 1])))
    else:
        x, y, half = zoom
        ax.set_xlim(x - half, x + half)
        ax.set_ylim(y - half, y + half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    if title:
        ax.set_title(title, fontsize="medium")
    return mesh


def particle_outlines(view: CellView, u_full: np.ndarray, n: int = 361) -> list[np.ndarray]:
    """Deformed particle boundaries, (n, 2) each, continuous across x = 0 ≡ W."""
    bmap = view.maps["master"]
    W, H = bmap.width, bmap.height
    out = []
    for c in view.circles:
        t = np.linspace(0.0, 2.0 * np.pi, n)
        x, y = c.x + c.r * np.cos(t), c.y + c.r * np.sin(t)
        k = np.floor((x - bmap.shift) / W)  # into the mesh's period [s, s + W)
        xw = x - k * W
        h = bmap.profile(xw)
        eta = (y - bmap.offset - h) / (H - h)
        xi = np.clip((xw - bmap.shift) / W, 0.0, 1.0)
        X, _ = bmap(xi, eta)
        pts = X + displacement_at(view, "master", u_full, xi, eta)
        pts[:, 0] += k * W
        out.append(pts)
    return out


def displacement_at(view: CellView, body: str, u_full: np.ndarray, xi, eta) -> np.ndarray:
    """(n, 2) displacement at scattered parameter points (ξ_k, η_k) of a body, µm."""
    bx, by = view.bases[body]
    d0 = view.dof0[body]
    U = np.asarray(u_full, float)[d0 : d0 + 2 * bx.n_functions * by.n_functions]
    U = U.reshape(by.n_functions, bx.n_functions, 2)
    Bx, By = bx.dense(np.asarray(xi, float)), by.dense(np.asarray(eta, float))
    return np.einsum("pj,jic,pi->pc", By, U, Bx)


def _figure(n_panels: int, view: CellView, square: bool = False):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cfg = view.config
    aspect = 1.0 if square else (cfg.master.height + cfg.slave.height) / cfg.cell.width
    fig = Figure(figsize=(7.2, min(1.5 + 4.6 * aspect * n_panels, 18)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(n_panels, 1, squeeze=False)[:, 0]
    return fig, axes


def _title(ds, step: int) -> str:
    return (f"step {step}, t/T = {ds['t_over_T'].values[step]:.3f}, U = {ds['slide'].values[step]:.6g} µm, "
            f"MFC = {ds['mfc'].values[step]:.4g}")


def save_snapshots(ds, out: str | Path, at=None, steps=None, zoom=None) -> tuple[Path, list[int]]:
    """A figure of the deformed cell at ``at`` (t/T values), explicit ``steps`` (stored
    step indices), or by default at the max and min MFC of the steady part, the whole
    cell or the ``zoom`` window of :func:`draw_cell`; returns (path, steps drawn)."""
    if "snapshot_u" not in ds:
        raise ValueError("the result holds no displacement fields: run with solver.store_fields = true")
    view = view_of(ds)
    if at and steps is not None:
        raise ValueError("give the instants by --at (t/T) or by --steps (stored step indices), not both")
    if steps is None:
        steps = steps_at(ds, at) if at else default_steps(ds)
    else:
        stored = ds["snapshot_step"].values
        missing = [int(s) for s in steps if int(s) not in stored]
        if missing:
            raise ValueError(f"--steps: step(s) {missing} hold no stored field; stored are {len(stored)} steps "
                             f"from {int(stored.min())} to {int(stored.max())} (solver.snapshot_every)")
    if zoom is not None and not zoom[2] > 0:
        raise ValueError(f"--zoom: the half-width must be > 0 µm (got {zoom[2]:g})")
    fields = [_field(ds, s) for s in steps]
    vmax = max(_vmax(view, u) for u in fields)
    fig, axes = _figure(len(steps), view, square=zoom is not None)
    mesh = None
    for ax, step, u in zip(axes, steps, fields):
        mesh = draw_cell(ax, view, u, vmax=vmax, title=_title(ds, step), zoom=zoom)
    fig.colorbar(mesh, ax=list(axes), label="von Mises stress of the Cauchy stress (MPa)", shrink=0.8)
    fig.savefig(out, dpi=150)
    return Path(out), list(steps)


def _vmax(view, u):
    vm = np.concatenate([body_fields(view, b, u)["von_mises"].ravel() for b in ("slave", "master")])
    return float(np.nanpercentile(vm, 99.5))


def save_animation(ds, out: str | Path, max_frames: int = 48, fps: int = 8) -> tuple[Path, list[int]]:
    """GIF (Pillow) or MP4 (ffmpeg, by the suffix) of the sliding steps that hold a field."""
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    if "snapshot_u" not in ds:
        raise ValueError("the result holds no displacement fields: run with solver.store_fields = true")
    out = Path(out)
    mp4 = out.suffix.lower() == ".mp4"
    if mp4 and not FFMpegWriter.isAvailable():
        raise ValueError(f"writing {out.name} needs ffmpeg, which is not installed: use a .gif name")
    view = view_of(ds)
    stored = ds["snapshot_step"].values
    steps = stored[ds["sliding"].values[stored]]
    if steps.size == 0:
        steps = stored
    if steps.size > max_frames:
        steps = steps[np.unique(np.linspace(0, steps.size - 1, max_frames).round().astype(int))]
    steps = [int(s) for s in steps]
    fields = {s: _field(ds, s) for s in steps}
    vmax = max(_vmax(view, fields[s]) for s in (steps[0], steps[len(steps) // 2], steps[-1]))
    fig, (ax,) = _figure(1, view)
    mesh = draw_cell(ax, view, fields[steps[0]], vmax=vmax, title=_title(ds, steps[0]))
    fig.colorbar(mesh, ax=ax, label="von Mises stress (MPa)", shrink=0.8)

    def frame(i):
        ax.clear()
        draw_cell(ax, view, fields[steps[i]], vmax=vmax, title=_title(ds, steps[i]))
        return ()

    anim = FuncAnimation(fig, frame, frames=len(steps), blit=False)
    writer = FFMpegWriter(fps=fps) if mp4 else PillowWriter(fps=fps)
    anim.save(out, writer=writer, dpi=100)
    return out, steps

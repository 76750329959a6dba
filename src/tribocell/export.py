"""VTK (ParaView) export of the stored displacement fields (meshio).

One ``.vtu`` per stored step and a ``.pvd`` collection whose time is t/T. Each file
holds both bodies on the picture grid of :mod:`tribocell.snapshot` as quadrilaterals
(points at the *reference* positions, z = 0; apply ParaView's "Warp By Vector" with
``displacement`` to see the deformed cell). Point data:

* ``displacement`` (µm, 3 components, z = 0)
* ``cauchy_stress`` (MPa, symmetric tensor in VTK order xx, yy, zz, xy, yz, xz)
* ``von_mises`` (MPa)
* ``body`` (0 slave, 1 master), ``particle`` (particle index, −1 matrix and slave)
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from .snapshot import body_fields, view_of

BODY_IDS = {"slave": 0, "master": 1}


def _quads(n_eta: int, n_xi: int, start: int) -> np.ndarray:
    j, i = np.meshgrid(np.arange(n_eta - 1), np.arange(n_xi - 1), indexing="ij")
    p = start + i + n_xi * j
    return np.stack([p, p + 1, p + 1 + n_xi, p + n_xi], axis=-1).reshape(-1, 4)


def cell_mesh(view, u_full: np.ndarray):
    """meshio.Mesh of both bodies for one displacement vector."""
    import meshio

    pts, quads, data = [], [], {k: [] for k in ("displacement", "cauchy_stress", "von_mises", "body", "particle")}
    start = 0
    for name in ("slave", "master"):
        f = body_fields(view, name, u_full)
        n_eta, n_xi = f["X"].shape[:2]
        n = n_eta * n_xi
        pts.append(np.column_stack([f["X"].reshape(n, 2), np.zeros(n)]))
        quads.append(_quads(n_eta, n_xi, start))
        start += n
        data["displacement"].append(np.column_stack([f["u"].reshape(n, 2), np.zeros(n)]))
        s = f["sigma"].reshape(n, 4)  # xx, yy, zz, xy
        data["cauchy_stress"].append(np.column_stack([s[:, 0], s[:, 1], s[:, 2], s[:, 3], np.zeros(n), np.zeros(n)]))
        data["von_mises"].append(f["von_mises"].ravel())
        data["body"].append(np.full(n, BODY_IDS[name], np.int32))
        data["particle"].append(f["particle"].ravel().astype(np.int32))
    return meshio.Mesh(np.concatenate(pts), [("quad", np.concatenate(quads))],
                       point_data={k: np.concatenate(v) for k, v in data.items()})


def export_vtk(ds, out_dir: str | Path, stem: str = "cell") -> tuple[Path, list[Path]]:
    """Write ``<stem>_<step>.vtu`` for every stored step and ``<stem>.pvd``; returns
    (pvd path, vtu paths)."""
    if "snapshot_u" not in ds:
        raise ValueError("the result holds no displacement fields: run with solver.store_fields = true")
    view = view_of(ds)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    steps = ds["snapshot_step"].values.astype(int)
    fields = ds["snapshot_u"].values
    t = ds["t_over_T"].values
    paths, entries = [], []
    for k, step in enumerate(steps):
        path = out / f"{stem}_{step:05d}.vtu"
        cell_mesh(view, fields[k].astype(np.float64)).write(path)
        paths.append(path)
        # t/T is 0 for every pressure-ramp step: offset those so ParaView keeps them apart
        time = float(t[step]) if ds["sliding"].values[step] else -1e-6 * (len(steps) - k)
        entries.append(f'    <DataSet timestep="{time:.9g}" part="0" file={quoteattr(path.name)}/>')
    pvd = out / f"{stem}.pvd"
    pvd.write_text('<?xml version="1.0"?>\n'
                   '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                   "  <Collection>\n" + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n")
    return pvd, paths

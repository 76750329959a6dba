"""Stored displacement fields, deformed-cell pictures, animation and VTK export on one
short bilateral + particle run of the gentle cell."""

import json

import meshio
import numpy as np
import pytest
from conftest import GENTLE, cell
from matplotlib.image import imread
from PIL import Image

from tribocell.cli import main
from tribocell.config import Config
from tribocell.export import export_vtk
from tribocell.materials import stress
from tribocell.result import Result
from tribocell.simulate import simulate
from tribocell.snapshot import (
    _cauchy,
    body_fields,
    cell_view,
    default_steps,
    grid_params,
    particle_outlines,
    save_animation,
    save_snapshots,
    steps_at,
    view_of,
)
from tribocell.store import read_result, result_to_dataset, snapshot_steps, write_result

PARTICLE = {"mr": 8.0, "shift": 2.7, "vf": 0.25}


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    cfg = cell(GENTLE, master__particle=PARTICLE, master__texture__rms=0.04, loading__passes=0.5,
               solver__store_fields=True)
    r = simulate(cfg)
    assert r.converged
    out = tmp_path_factory.mktemp("snap") / "run"
    write_result(r, out)
    return out


@pytest.fixture(scope="module")
def ds(run_dir):
    return read_result(run_dir)


def test_fields_are_stored_compactly(ds):
    n = ds.sizes["step"]
    view = view_of(ds)
    n_dofs = view.dof0["master"] + 2 * view.bases["master"][0].n_functions * view.bases["master"][1].n_functions
    assert ds["snapshot_u"].dtype == np.float32
    assert ds["snapshot_u"].shape == (n, n_dofs)
    np.testing.assert_array_equal(ds["snapshot_step"].values, np.arange(n))


def test_snapshot_every_keeps_every_kth_step_and_the_last():
    assert snapshot_steps(10, 3).tolist() == [0, 3, 6, 9]
    assert snapshot_steps(11, 3).tolist() == [0, 3, 6, 9, 10]
    cfg = Config().with_overrides({"solver.store_fields": True, "solver.snapshot_every": 4}).resolve()
    n = 9
    steps = {k: np.zeros(n) for k in ("time", "t_over_T", "slide", "normal_disp", "fx", "fy", "mfc",
                                      "newton_iterations", "contact_fraction", "pressure", "dissipation",
                                      "regularized", "relaxed", "penetration", "projection_jumps",
                                      "guarded")}
    u = np.arange(n * 5, dtype=float).reshape(n, 5)
    data = result_to_dataset(Result(cfg, steps, np.ones(n, bool), snapshots={"u": u}))
    assert data["snapshot_step"].values.tolist() == [0, 4, 8]
    np.testing.assert_array_equal(data["snapshot_u"].values, u[[0, 4, 8]].astype(np.float32))


def test_no_fields_by_default(run_dir):
    from test_store_cli import fake_result

    assert not Config().solver.store_fields
    assert not any(name.startswith("snapshot") for name in result_to_dataset(fake_result()).variables)
    assert json.loads((run_dir / "summary.json").read_text())["converged"] is True


def test_reconstructed_fields_follow_the_plate_and_the_base(ds):
    """Top row of the master: u = (U, V) of the step; slave bottom fixed."""
    view = view_of(ds)
    xi = np.linspace(0.0, 1.0, 41)
    for k, step in enumerate(ds["snapshot_step"].values):
        u = ds["snapshot_u"].values[k].astype(np.float64)
        top = body_fields(view, "master", u, xi=xi, eta=np.array([1.0]))
        np.testing.assert_allclose(top["u"][0, :, 0], ds["slide"].values[step], atol=1e-6)
        np.testing.assert_allclose(top["u"][0, :, 1], ds["normal_disp"].values[step], atol=1e-6)
        # deformed top height: H_m + offset + V
        H = view.maps["master"].height + view.maps["master"].offset
        np.testing.assert_allclose(top["x"][0, :, 1], H + ds["normal_disp"].values[step], atol=1e-6)
        bottom = body_fields(view, "slave", u, xi=xi, eta=np.array([0.0]))
        np.testing.assert_allclose(bottom["u"], 0.0, atol=1e-12)


def test_surfaces_touch_without_penetrating(ds):
    view = view_of(ds)
    W = view.config.cell.width
    step = default_steps(ds)[0]
    u = ds["snapshot_u"].values[list(ds["snapshot_step"].values).index(step)].astype(np.float64)
    xi = np.linspace(0.0, 1.0, 801)
    m = body_fields(view, "master", u, xi=xi, eta=np.array([0.0]))["x"][0]
    s = body_fields(view, "slave", u, xi=xi, eta=np.array([1.0]))["x"][0]
    xs = np.concatenate([s[:-1, 0] + k * W for k in range(-1, 3)])
    ys = np.concatenate([s[:-1, 1]] * 4)
    gap = m[:, 1] - np.interp(m[:, 0], xs, ys)
    amplitude = np.sqrt(2) * 0.3
    assert gap.min() > -0.01 * amplitude  # penalty-sized penetration at most
    in_contact = np.mean(gap < 0.01 * amplitude)
    assert in_contact == pytest.approx(ds["contact_fraction"].values[step], abs=0.15)


def test_cauchy_stress_matches_the_material_law():
    rng = np.random.default_rng(0)
    F = np.eye(2) + 0.2 * rng.standard_normal((5, 2, 2))
    for name, mid in (("ogden_type", 0), ("neo_hookean", 1)):
        sig, J = _cauchy(F, np.full(5, 7.5), np.full(5, 0.625), np.full(5, mid))
        for i in range(5):
            P, _ = stress(name, 7.5, 0.625, F[i])
            s = P @ F[i].T / J[i]
            np.testing.assert_allclose([sig[0][i], sig[1][i], sig[3][i]], [s[0, 0], s[1, 1], s[0, 1]], rtol=1e-12)
        # plane strain, pure dilatation: σ_zz equals the in-plane pressure
        sig, _ = _cauchy(np.array([1.05 * np.eye(2)]), np.array([7.5]), np.array([0.625]), np.array([mid]))
        assert sig[0][0] == pytest.approx(sig[1][0]) and sig[3][0] == pytest.approx(0.0, abs=1e-14)


def test_top_traction_carries_the_normal_force(ds):
    """∫ σ_yy dx along the deformed top ≈ −F_y, ∫ σ_xy dx ≈ F_x (point stresses of a coarse mesh)."""
    view = view_of(ds)
    xi = np.linspace(0.0, 1.0, 2001)
    step = int(ds["snapshot_step"].values[-1])
    u = ds["snapshot_u"].values[-1].astype(np.float64)
    top = body_fields(view, "master", u, xi=xi, eta=np.array([1.0]))
    x, sig = top["x"][0, :, 0], top["sigma"][0]
    assert -np.trapezoid(sig[:, 1], x) == pytest.approx(ds["fy"].values[step], rel=0.15)
    assert np.trapezoid(sig[:, 3], x) == pytest.approx(ds["fx"].values[step], rel=0.15)


def test_particle_is_stiffer_in_the_picture(ds):
    view = view_of(ds)
    xi, eta = grid_params(view, "master")
    f = body_fields(view, "master", ds["snapshot_u"].values[-1].astype(np.float64), xi, eta)
    inside = f["particle"] == 0
    c = view.circles[0]
    assert inside.sum() > 0
    area = inside.mean() * view.config.cell.width * view.config.master.height
    assert area == pytest.approx(np.pi * c.r**2, rel=0.1)  # a sharp indicator on the picture grid
    assert np.all(np.isfinite(f["von_mises"])) and f["von_mises"].min() >= 0.0


def test_snapshot_figure_at_max_and_min_mfc(ds, tmp_path):
    steps = default_steps(ds)
    steady = ds["steady"].values
    assert ds["mfc"].values[steps[0]] == ds["mfc"].values[steady].max()
    assert ds["mfc"].values[steps[1]] == ds["mfc"].values[steady].min()
    path, drawn = save_snapshots(ds, tmp_path / "s.png")
    assert drawn == steps
    img = imread(path)
    assert img.shape[0] > 600 and img.shape[1] > 600  # two panels
    assert img[..., :3].std() > 0.05  # not blank
    # every step is stored here: the nearest sliding step by brute force
    t_all, sliding = ds["t_over_T"].values, ds["sliding"].values
    expect = [int(np.flatnonzero(sliding)[np.argmin(np.abs(t_all[sliding] - t))]) for t in (0.25, 0.5)]
    assert steps_at(ds, [0.25, 0.5]) == expect


def test_animation_gif(ds, tmp_path):
    path, steps = save_animation(ds, tmp_path / "a.gif", max_frames=3)
    assert len(steps) == 3 and all(ds["sliding"].values[s] for s in steps)
    with Image.open(path) as im:
        assert im.format == "GIF" and im.n_frames == 3


def test_vtk_export(ds, tmp_path):
    pvd, paths = export_vtk(ds, tmp_path / "vtk")
    n = ds.sizes["snapshot"]
    assert len(paths) == n and all(p.is_file() for p in paths)
    text = pvd.read_text()
    assert text.count("<DataSet") == n and all(p.name in text for p in paths)
    view = view_of(ds)
    n_pts = sum(len(a) * len(b) for a, b in (grid_params(view, "slave"), grid_params(view, "master")))
    m = meshio.read(paths[-1])
    assert m.points.shape == (n_pts, 3)
    assert m.cells[0].type == "quad"
    assert set(m.point_data) == {"displacement", "cauchy_stress", "von_mises", "body", "particle"}
    step = int(ds["snapshot_step"].values[-1])
    H = view.maps["master"].height + view.maps["master"].offset
    top = (m.point_data["body"] == 1) & np.isclose(m.points[:, 1], H)
    assert top.sum() == len(grid_params(view, "master")[0])
    np.testing.assert_allclose(m.point_data["displacement"][top, 0], ds["slide"].values[step], atol=1e-6)
    np.testing.assert_allclose(m.point_data["displacement"][top, 1], ds["normal_disp"].values[step], atol=1e-6)
    assert np.any(m.point_data["particle"] == 0)


def test_cli_snapshot_animation_export(run_dir, tmp_path, capsys):
    assert main(["plot", str(run_dir), "--kind", "snapshot", "--at", "0.5", "--out", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").stat().st_size > 0
    assert main(["plot", str(run_dir), "--kind", "animation", "--frames", "2", "--out", str(tmp_path / "a.gif")]) == 0
    assert main(["export", str(run_dir), "--vtk", "--out", str(tmp_path / "vtk")]) == 0
    assert (tmp_path / "vtk" / "cell.pvd").is_file()
    out = capsys.readouterr().out
    assert "t/T = 0.500" in out and "wrote" in out


def test_cli_without_fields_is_an_input_error(tmp_path, capsys):
    from test_store_cli import fake_result

    write_result(fake_result(), tmp_path / "plain")
    assert main(["plot", str(tmp_path / "plain"), "--kind", "snapshot"]) == 1
    assert main(["export", str(tmp_path / "plain")]) == 1
    assert "solver.store_fields=true" in capsys.readouterr().err


def test_mp4_animation_or_a_clear_error_without_ffmpeg(ds, tmp_path):
    from matplotlib.animation import FFMpegWriter

    if FFMpegWriter.isAvailable():
        path, steps = save_animation(ds, tmp_path / "a.mp4", max_frames=2)
        assert path.stat().st_size > 0 and len(steps) == 2
    else:
        with pytest.raises(ValueError, match="needs ffmpeg"):
            save_animation(ds, tmp_path / "a.mp4", max_frames=2)
        assert not (tmp_path / "a.mp4").exists()


def test_snapshot_of_chosen_steps_zoomed_on_a_point(ds, run_dir, tmp_path, capsys):
    """``--steps`` draws stored steps by index and ``--zoom X Y HALF`` only the square
    around (X, Y): what one needs to see how a surface gives way at one place."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from tribocell.snapshot import _field, draw_cell

    stored = ds["snapshot_step"].values
    view = view_of(ds)
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    draw_cell(ax, view, _field(ds, int(stored[-1])), zoom=(5.0, 0.1, 0.75))
    assert ax.get_xlim() == pytest.approx((4.25, 5.75)) and ax.get_ylim() == pytest.approx((-0.65, 0.85))
    out = tmp_path / "z.png"
    chosen = [str(int(stored[1])), str(int(stored[-1]))]
    assert main(["plot", str(run_dir), "--kind", "snapshot", "--steps", *chosen, "--zoom", "5", "0.1", "0.75",
                 "--out", str(out)]) == 0
    assert "2 step(s)" in capsys.readouterr().out
    assert main(["plot", str(run_dir), "--kind", "snapshot", "--steps", *chosen, "--out", str(tmp_path / "c.png")]) == 0
    (h, w), (hc, wc) = imread(out).shape[:2], imread(tmp_path / "c.png").shape[:2]
    assert h / w < 0.95 * hc / wc  # square panels, not the cell's shape (12 µm high, 10 wide)
    # bad choices are input errors that say what is allowed
    assert main(["plot", str(run_dir), "--kind", "snapshot", "--steps", str(int(stored.max()) + 5)]) == 1
    err = capsys.readouterr().err
    assert "--steps" in err and f"to {int(stored.max())}" in err
    assert main(["plot", str(run_dir), "--kind", "snapshot", "--zoom", "5", "0", "0"]) == 1
    assert "--zoom" in capsys.readouterr().err
    assert main(["plot", str(run_dir), "--kind", "snapshot", "--at", "0.5", "--steps", chosen[0]]) == 1
    assert "not both" in capsys.readouterr().err


def test_particle_outline_follows_knots_offset_with_the_particle():
    """With the master's knots offset by s (solver.mesh_follows_particle, theory §10) the
    drawn outline is still the particle's circle: moved rigidly with the master, every
    point stays at r from the moved centre, across x = 0 ≡ W too."""
    for alpha in (0.3, 0.93):  # inside; partly wrapped
        view = cell_view(Config().with_overrides({"master.particle": {"mr": 8.0, "alpha": alpha}}))
        assert view.config.mesh_shift != 0.0
        bx, by = view.bases["master"]
        u = np.zeros(view.dof0["master"] + 2 * bx.n_functions * by.n_functions)
        u[view.dof0["master"]::2] = 0.37  # the master slid rigidly by 0.37 µm
        (pts,) = particle_outlines(view, u)
        c = view.circles[0]
        np.testing.assert_allclose(np.hypot(pts[:, 0] - c.x - 0.37, pts[:, 1] - c.y), c.r, rtol=0, atol=1e-12)

"""Result files and the command line, with a hand-made Result (no solver)."""

import json
import sys
import types

import numpy as np
import pytest

from tribocell import __version__
from tribocell.cli import main
from tribocell.config import Config
from tribocell.plot import plot_signal
from tribocell.result import STEP_FIELDS, Result
from tribocell.store import SUMMARY_KEYS, read_result, result_to_dataset, write_result
from tribocell.units import UNITS, density_to_internal


def fake_result(config=None, status="converged", n_ramp=3, per_pass=16, snapshots=None, trend=0.0):
    config = (config or Config()).resolve()
    passes = config.loading.passes
    n_slide = int(round(passes * per_pass)) + 1
    t_over_T = np.concatenate([np.zeros(n_ramp), np.linspace(0, passes, n_slide)])
    sliding = np.arange(t_over_T.size) >= n_ramp
    T = config.period
    fy = np.full(t_over_T.size, config.loading.pressure * config.cell.width)
    mfc = np.where(sliding, 0.1 + 0.02 * np.sin(2 * np.pi * t_over_T) + trend * t_over_T, 0.0)
    steps = {
        "time": t_over_T * T,
        "t_over_T": t_over_T,
        "slide": t_over_T * config.cell.width,
        "normal_disp": np.full(t_over_T.size, -0.1),
        "fx": mfc * fy,
        "fy": fy,
        "mfc": mfc,
        "newton_iterations": np.full(t_over_T.size, 5, dtype=np.int64),
        "contact_fraction": np.full(t_over_T.size, 0.42),
        "pressure": np.full(t_over_T.size, config.loading.pressure),
        "dissipation": np.full(t_over_T.size, 1e-3),
        "regularized": np.zeros(t_over_T.size, dtype=np.int64),
        "relaxed": np.zeros(t_over_T.size, dtype=np.int64),
        "penetration": np.full(t_over_T.size, 1e-4),
        "projection_jumps": (np.arange(t_over_T.size) % 7 == 3).astype(np.int64),
        "guarded": np.zeros(t_over_T.size, dtype=np.int64),
    }
    return Result(config=config, steps=steps, sliding=sliding, status=status, wall_seconds=1.5,
                  timings={"assembly": 0.5}, snapshots=snapshots or {})


def test_units_cover_step_fields():
    assert set(UNITS) == set(STEP_FIELDS)
    assert density_to_internal(1.0) == 1e-6
    assert density_to_internal(1e-6) == pytest.approx(1e-12, rel=1e-15)


def test_dataset_contents():
    r = fake_result()
    ds = result_to_dataset(r)
    assert ds.sizes["step"] == r.n_steps
    for name in STEP_FIELDS:
        np.testing.assert_array_equal(ds[name].values, r.steps[name])
        assert ds[name].attrs["units"] == UNITS[name]
    assert ds["sliding"].dtype == bool
    assert Config.from_toml(ds.attrs["config"]) == r.config
    assert ds.attrs["tribocell_version"] == __version__
    assert ds.attrs["status"] == "converged"
    assert "um" in ds.attrs["units"] and "MPa" in ds.attrs["units"]
    assert ds.attrs["afc"] == pytest.approx(0.1, abs=1e-12)  # whole periods 1..3
    assert ds.attrs["p2p"] == pytest.approx(0.04, rel=1e-2)


def test_write_and_read_back(tmp_path):
    snaps = {"x_max": np.arange(12.0).reshape(3, 4)}
    r = fake_result(snapshots=snaps)
    paths = write_result(r, tmp_path / "run")
    assert {p.name for p in paths.values()} == {"result.nc", "summary.json", "mfc.png"}
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths.values())
    for source in (tmp_path / "run", paths["result"]):
        ds = read_result(source)
        assert set(STEP_FIELDS) <= set(ds.data_vars)
        assert ds["sliding"].dtype == bool
        np.testing.assert_array_equal(ds["sliding"].values, r.sliding)
        np.testing.assert_array_equal(ds["snapshot_x_max"].values, snaps["x_max"])
        np.testing.assert_allclose(ds["mfc"].values, r.steps["mfc"])
        assert Config.from_toml(ds.attrs["config"]) == r.config
        assert ds.attrs["wall_seconds"] == 1.5
    summary = json.loads(paths["summary"].read_text())
    assert tuple(summary) == SUMMARY_KEYS
    assert summary["converged"] is True
    assert summary["n_steps"] == r.n_steps
    assert summary["newton_iterations"] == 5 * r.n_steps
    assert summary["projection_jump_steps"] == len(range(3, r.n_steps, 7))
    assert summary["afc"] == pytest.approx(0.1, abs=1e-12)
    assert summary["status"] == "converged"


def test_early_stop_without_steady_steps(tmp_path):
    r = fake_result(status="step size below solver.min_step at t/T = 0.4")
    keep = r.steps["t_over_T"] < 0.5
    r = Result(config=r.config, steps={k: v[keep] for k, v in r.steps.items()},
               sliding=r.sliding[keep], status=r.status)
    paths = write_result(r, tmp_path)
    summary = json.loads(paths["summary"].read_text())
    assert summary["afc"] is None and summary["p2p"] is None
    assert summary["converged"] is False
    assert read_result(tmp_path).attrs["status"].startswith("step size")


def test_plot_from_result_and_dataset(tmp_path):
    r = fake_result(Config().with_overrides({"interface.mu": 0.2}))
    ax = plot_signal(r)
    assert "μ = 0.2" in ax.get_title() and "converged" in ax.get_title()
    assert "t/T" in ax.get_xlabel()
    write_result(r, tmp_path)
    ax2 = plot_signal(read_result(tmp_path))
    assert ax2.get_title() == ax.get_title()
    long = "step cut below the minimum with inertia regularization at step 640; " * 4
    title = plot_signal(fake_result(Config(), status=long)).get_title()
    assert len(title.splitlines()) == 2 and title.endswith("…")  # not cut off by the frame


def test_the_signal_plot_marks_regularized_steps_and_projection_jumps(tmp_path):
    """The sliding steps solved with inertia, and those with closest-point jumps, are
    drawn on the MFC curve and counted in the legend, from a Result and from result.nc;
    a run with neither gets no markers."""
    r = fake_result(Config())
    n = r.n_steps
    r.steps["regularized"] = (np.arange(n) % 5 == 0).astype(np.int64)
    reg, jumps = (r.steps["regularized"] > 0) & r.sliding, (r.steps["projection_jumps"] > 0) & r.sliding
    assert 0 < reg.sum() < r.sliding.sum() and 0 < jumps.sum()
    write_result(r, tmp_path)
    for src in (r, read_result(tmp_path)):
        ax = plot_signal(src)
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert f"inertia-regularized ({reg.sum()} steps)" in labels
        assert f"closest-point jumps ({jumps.sum()} steps)" in labels
        marked = {ln.get_label(): ln for ln in ax.get_lines()}
        np.testing.assert_array_equal(marked[f"inertia-regularized ({reg.sum()} steps)"].get_xdata(),
                                      r.steps["t_over_T"][reg])
        assert "piercing guard on" not in labels
    r.steps["regularized"][:] = 0
    r.steps["projection_jumps"][:] = 0
    labels = [t.get_text() for t in plot_signal(r).get_legend().get_texts()]
    assert not any("steps)" in lab for lab in labels)


def test_the_signal_plot_marks_where_the_guard_was_switched_on_midway(tmp_path):
    """A guard switched on as the last resort (theory §5.11) gets a line at its first
    guarded sliding step; a guard on throughout (solver.piercing_guard) gets none."""
    r = fake_result(Config())
    k = int(np.flatnonzero(r.sliding)[20])
    r.steps["guarded"][k:] = 1
    write_result(r, tmp_path)
    for src in (r, read_result(tmp_path)):
        lines = {ln.get_label(): ln for ln in plot_signal(src).get_lines()}
        assert np.allclose(lines["piercing guard on"].get_xdata(), r.steps["t_over_T"][k])
    r.steps["guarded"][:] = 1
    assert "piercing guard on" not in {ln.get_label() for ln in plot_signal(r).get_lines()}


# --- command line -------------------------------------------------------------


@pytest.fixture
def fake_simulate(monkeypatch):
    """Replace the numerical core by a fake module, whether or not it exists yet."""
    calls = []

    def simulate(config, progress=True, **checkpointing):
        calls.append((config, progress))
        status = "converged" if config.interface.mu < 0.25 else "Newton did not converge"
        # μ 0.15: a signal that still climbs by 0.01 a pass, 7 % of |AFC| + P2P
        return fake_result(config, status=status, trend=0.01 if config.interface.mu == 0.15 else 0.0)

    module = types.ModuleType("tribocell.simulate")
    module.simulate = simulate
    monkeypatch.setitem(sys.modules, "tribocell.simulate", module)
    return calls


def test_run_default(tmp_path, fake_simulate, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--quiet"]) == 0
    config, progress = fake_simulate[0]
    assert config == Config().resolve() and progress is False
    out = capsys.readouterr().out
    assert "AFC" in out and "converged" in out
    assert (tmp_path / "runs" / "default" / "result.nc").is_file()
    assert (tmp_path / "runs" / "default" / "summary.json").is_file()
    assert (tmp_path / "runs" / "default" / "mfc.png").is_file()


def test_run_with_config_and_overrides(tmp_path, fake_simulate, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cell.toml").write_text("[interface]\nmu = 0.05\n")
    code = main(["run", "cell.toml", "--set", "interface.mu=0.2", "--set", "master.texture.rms=0.04"])
    assert code == 0
    config, progress = fake_simulate[0]
    assert config.interface.mu == 0.2 and config.master.texture.rms == 0.04 and progress is True
    assert (tmp_path / "runs" / "cell" / "result.nc").is_file()


def test_run_stopped_early_exit_2(tmp_path, fake_simulate):
    assert main(["run", "--set", "interface.mu=0.3", "--out", str(tmp_path / "r"), "--quiet"]) == 2
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["converged"] is False and summary["status"] == "Newton did not converge"


@pytest.mark.parametrize(
    "args, key",
    [
        (["--set", "interface.mu=-1"], "interface.mu"),
        (["--set", "slave.shear_modulus=-5"], "slave.shear_modulus"),
        (["--set", "slave.texture.rms=0.5"], "slave.texture.rms"),
        (["--set", "cell.depth=1"], "cell.depth"),
        (["--set", "nonsense"], "nonsense"),
        (["missing.toml"], "missing.toml"),
    ],
)
def test_run_config_error_exit_1(tmp_path, fake_simulate, capsys, args, key):
    assert main(["run", *args, "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert key in err and "Traceback" not in err
    assert not fake_simulate  # nothing was computed


def test_plot_command(tmp_path, capsys):
    write_result(fake_result(), tmp_path / "run")
    assert main(["plot", str(tmp_path / "run" / "result.nc"), "--out", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").stat().st_size > 0
    assert main(["plot", str(tmp_path / "run"), "--kind", "scan"]) == 1
    assert "not yet available" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "nowhere")]) == 1
    assert "cannot read result" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["plot", "--help"], ["--version"]])
def test_help_and_version(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert ("usage" in out) or (__version__ in out)


def test_a_signal_that_still_drifts_is_reported(tmp_path, fake_simulate, capsys, monkeypatch):
    """A run whose last two passes differ (a transient outlasting the first pass) says so
    on the command line, in summary.json, in result.nc and in a study's record; a
    periodic one does not."""
    from tribocell.study import DONE_FILE, read_case

    monkeypatch.chdir(tmp_path)
    assert main(["run", "--quiet", "--out", "flat"]) == 0
    assert "drifts" not in capsys.readouterr().out
    flat = json.loads((tmp_path / "flat" / "summary.json").read_text())
    assert flat["drifting"] is False and abs(flat["afc_drift"]) < 1e-12 and abs(flat["p2p_drift"]) < 1e-12
    assert main(["run", "--quiet", "--out", "climb", "--set", "interface.mu=0.15"]) == 0
    out = capsys.readouterr().out
    assert "still drifts" in out and "+0.01 in AFC" in out
    assert "tribocell run --resume climb --set loading.passes=5 --set loading.steady_from=2" in out
    climb = json.loads((tmp_path / "climb" / "summary.json").read_text())
    assert climb["drifting"] is True and climb["afc_drift"] == pytest.approx(0.01, rel=1e-9)
    assert abs(climb["p2p_drift"]) < 1e-9  # the same oscillation in both passes
    assert read_result(tmp_path / "climb").attrs["afc_drift"] == pytest.approx(0.01, rel=1e-9)
    for run, label in (("flat", "AFC = 0.1"), ("climb", "AFC = 0.12 (still drifting, +0.01 a pass)")):
        labels = [t.get_text() for t in plot_signal(read_result(tmp_path / run)).get_legend().get_texts()]
        assert label in labels, labels
    (tmp_path / "climb" / DONE_FILE).touch()
    rec = read_case(tmp_path / "climb")
    assert rec["drifting"] is True and rec["afc_drift"] == pytest.approx(0.01, rel=1e-9)


def test_a_plot_that_cannot_be_drawn_loses_no_data(tmp_path, fake_simulate, capsys, monkeypatch):
    """Where matplotlib fails (a broken install on a cluster node), result.nc and
    summary.json are still written, a warning names the plot and the reason, and the
    run's summary and exit code are those of the run."""
    import tribocell.plot

    def broken(*args, **kwargs):
        raise RuntimeError("no usable font")

    monkeypatch.setattr(tribocell.plot, "save_signal_plot", broken)
    monkeypatch.chdir(tmp_path)
    with pytest.warns(UserWarning, match=r"could not draw .*mfc\.png.*RuntimeError: no usable font"):
        assert main(["run", "--quiet", "--out", "run"]) == 0
    assert "AFC" in capsys.readouterr().out
    assert read_result(tmp_path / "run").sizes["step"] == json.loads(
        (tmp_path / "run" / "summary.json").read_text())["n_steps"]
    assert not (tmp_path / "run" / "mfc.png").exists()
    monkeypatch.undo()
    assert main(["plot", str(tmp_path / "run")]) == 0  # drawn later from the data
    assert (tmp_path / "run" / "mfc.png").is_file()

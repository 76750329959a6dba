"""Studies: loading and validation, sweeps on a real dask LocalCluster (a worker killed
mid-sweep, a failing case, resume without recomputation), study.nc, the CLI, and every
file in examples/."""

import json
import os
import re
import signal
import threading
import time
from pathlib import Path

import dask
import numpy as np
import pytest
import xarray as xr
from conftest import FLAT

from tribocell.cli import main
from tribocell.config import load_config
from tribocell.study import (
    DONE_FILE,
    FAILED_FILE,
    PARTIAL_DIR,
    StudyError,
    is_finished,
    load_study,
    run_study,
    study_from_dict,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def client():
    """Two worker processes of one thread, as `tribocell sweep --workers 2` starts them.
    A worker that dies fails its task at once (no silent retry on the other worker), so
    the test sees the killed case as failed and the rerun has to pick it up."""
    from distributed import Client, LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
        c = Client(cluster)
        try:
            yield c
        finally:
            c.close()
            cluster.close()


def _mu_study(mus):
    return study_from_dict({"set": FLAT, "grid": {"interface.mu": list(mus)}}, name="mu")


# --- loading -----------------------------------------------------------------------


def test_grid_is_cartesian_product_in_file_order(tmp_path):
    (tmp_path / "base.toml").write_text("[interface]\nmu = 0.05\n[loading]\npressure = 0.5\n")
    (tmp_path / "s.toml").write_text(
        'base = "base.toml"\n[set]\n"master.texture.rms" = 0.04\n'
        '[grid]\n"interface.mu" = [0.1, 0.2, 0.3]\n"cell.width" = [1.0, 2.0]\n')
    s = load_study(tmp_path / "s.toml")
    assert s.kind == "grid" and s.keys == ["interface.mu", "cell.width"]
    assert [(c.params["interface.mu"], c.params["cell.width"]) for c in s.cases] == [
        (0.1, 1.0), (0.1, 2.0), (0.2, 1.0), (0.2, 2.0), (0.3, 1.0), (0.3, 2.0)]
    c = s.cases[3].config
    assert c.interface.mu == 0.2 and c.cell.width == 2.0
    assert c.master.texture.rms == 0.04 and c.loading.pressure == 0.5  # set + base
    assert c.master.elements == (45, 162)  # resolved: element size kept at W = 2
    assert len({c.key for c in s.cases}) == 6 and all(len(c.key) == 12 for c in s.cases)


def test_case_key_is_the_resolved_config():
    """Giving a default explicitly, or the resolved mesh, does not change the case."""
    a = study_from_dict({"grid": {"interface.mu": [0.1]}}).cases[0]
    b = study_from_dict({"set": {"master.elements": [45, 81]}, "grid": {"interface.mu": [0.1]}}).cases[0]
    c = study_from_dict({"grid": {"interface.mu": [0.1000001]}}).cases[0]
    assert a.key == b.key != c.key


def test_cases_with_labels_and_nested_tables():
    s = study_from_dict({"cases": [
        {"label": "flat", "interface": {"mu": 0.2}},
        {"label": "rough", "master.texture.rms": 0.04},
    ]})
    assert s.kind == "cases" and s.keys == ["interface.mu", "master.texture.rms"]
    assert s.cases[0].params == {"interface.mu": 0.2} and s.cases[0].label == "flat"
    assert s.cases[1].config.master.texture.rms == 0.04


@pytest.mark.parametrize("data, words", [
    ({"grid": {"interface.muu": [0.1]}}, ["case 0", "interface.muu"]),
    ({"grid": {"interface.mu": [0.1, 5.0]}}, ["1 of 2 cases", "case 1", "interface.mu", "5.0"]),
    ({"cases": [{"label": "a"}, {"label": "b", "master.particle.alpha": 0.5}]},
     ["case 1 'b'", "master.particle.mr"]),
    ({"grid": {"interface.mu": 0.1}}, ["grid key 'interface.mu'", "list"]),
    ({"grid": {"interface.mu": [0.1]}, "cases": [{}]}, ["not both"]),
    ({"gird": {"interface.mu": [0.1]}}, ["'gird'"]),
    ({"base": "missing.toml"}, ["missing.toml"]),
    ({"cases": [{"label": "a"}], "superpose": {"mean": "a", "asperity": "a", "particle": "z"}},
     ["superpose.particle", "'z'"]),
])
def test_bad_study_fails_before_anything_runs(data, words):
    with pytest.raises(StudyError) as err:
        study_from_dict(data)
    for w in words:
        assert w in str(err.value)


# --- sweeps ------------------------------------------------------------------------


def test_killed_worker_then_rerun_skips_finished_cases(tmp_path, client):
    """Kill the worker process that runs one case while another case has finished;
    that case is recorded failed and nothing half-written looks finished. The rerun
    computes only what is missing: every case ends up in study.nc exactly once and the
    finished ones keep their files and their single attempt."""
    study = _mu_study([0.1, 0.2, 0.3])
    out, marks = tmp_path / "sweep", tmp_path / "marks"
    marks.mkdir()
    slow = study.cases[2].key

    def runner(config, case_dir, marks=str(marks), slow=slow):
        import os
        import time
        from pathlib import Path

        from tribocell.study import case_key, run_case

        key, m = case_key(config), Path(marks)
        with open(m / f"{key}.attempts", "a") as f:
            f.write(f"{os.getpid()}\n")
        if key == slow and not (m / "killed").exists():
            (case_dir / "result.nc").write_text("half written")  # what a dying run leaves
            (m / "slow.pid").write_text(str(os.getpid()))
            time.sleep(120)
        return run_case(config, case_dir)

    box = {}
    sweep = threading.Thread(target=lambda: box.update(
        report=run_study(study, out, client=client, progress=False, runner=runner)))
    sweep.start()
    deadline = time.monotonic() + 90
    others = [c.key for c in study.cases[:2]]
    while not ((marks / "slow.pid").exists() and any(is_finished(out / k) for k in others)):
        assert time.monotonic() < deadline, "the sweep did not get going"
        time.sleep(0.2)
    (marks / "killed").touch()
    os.kill(int((marks / "slow.pid").read_text()), signal.SIGKILL)
    sweep.join(120)
    assert not sweep.is_alive()
    first = box["report"]

    assert slow in first.failed and "KilledWorker" in first.failed[slow]
    assert not is_finished(out / slow)
    assert "KilledWorker" in json.loads((out / slow / FAILED_FILE).read_text())["reason"]
    assert not (out / slow / "result.nc").exists()  # the half-written file stayed in .partial
    finished = [k for k in others if is_finished(out / k)]
    assert finished and not first.complete
    stamps = {k: [(out / k / n).stat().st_mtime_ns for n in (DONE_FILE, "result.nc")] for k in finished}
    with xr.open_dataset(first.study_nc, engine="h5netcdf") as ds:
        st = dict(zip(ds["case_dir"].values, ds["status"].values))
    assert st[slow].startswith("failed: KilledWorker")

    second = run_study(study, out, client=client, progress=False, runner=runner)
    assert second.complete and sorted(second.skipped) == sorted(finished)
    assert slow in second.done and not set(second.done) & set(finished)
    for k in finished:
        assert (marks / f"{k}.attempts").read_text().count("\n") == 1
        assert [(out / k / n).stat().st_mtime_ns for n in (DONE_FILE, "result.nc")] == stamps[k]
    assert (marks / f"{slow}.attempts").read_text().count("\n") == 2
    assert not (out / slow / FAILED_FILE).exists()

    case_dirs = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert case_dirs == sorted(c.key for c in study.cases)  # no .partial, no duplicates
    ds = xr.open_dataset(second.study_nc, engine="h5netcdf").load()
    assert ds.sizes["interface.mu"] == 3
    assert sorted(ds["case_dir"].values) == sorted(c.key for c in study.cases)
    assert ds["finished"].values.all() and ds["converged"].values.all()
    assert list(ds["status"].values) == ["converged"] * 3
    np.testing.assert_allclose(ds["afc"].values, [0.1, 0.2, 0.3], atol=1e-8)  # flat: MFC = μ
    # signals padded to one step axis, values as in the run's own result.nc
    run = xr.open_dataset(out / slow / "result.nc", engine="h5netcdf").load()
    np.testing.assert_array_equal(ds["mfc"].sel({"interface.mu": 0.3}).values[: run.sizes["step"]],
                                  run["mfc"].values)


def test_failing_case_is_recorded_and_the_others_finish(tmp_path, client):
    study = study_from_dict({"set": FLAT, "cases": [
        {"label": "low", "interface.mu": 0.1},
        {"label": "boom", "interface.mu": 0.2},
        {"label": "high", "loading.pressure": 0.5, "interface.mu": 0.3},
    ]}, name="labels")
    bad = study.cases[1].key

    def runner(config, case_dir, bad=bad):
        from tribocell.study import case_key, run_case

        if case_key(config) == bad:
            raise RuntimeError("no convergence model for this case")
        return run_case(config, case_dir)

    report = run_study(study, tmp_path, client=client, progress=False, runner=runner)
    assert report.failed == {bad: "RuntimeError: no convergence model for this case"}
    assert sorted(report.done) == sorted(c.key for c in study.cases if c.key != bad)
    rec = json.loads((tmp_path / bad / FAILED_FILE).read_text())
    assert "no convergence model" in rec["reason"] and "Traceback" in rec["details"]
    assert not (tmp_path / PARTIAL_DIR).exists()
    ds = xr.open_dataset(report.study_nc, engine="h5netcdf").load()
    assert ds.sizes["case"] == 3
    assert list(ds["label"].values) == ["low", "boom", "high"]
    np.testing.assert_allclose(ds["loading.pressure"].values, [1.0, 1.0, 0.5])  # resolved where unset
    assert list(ds["finished"].values) == [True, False, True]
    assert ds["status"].values[1] == "failed: RuntimeError: no convergence model for this case"
    assert np.isnan(ds["afc"].values[1]) and np.isnan(ds["mfc"].values[1]).all()
    np.testing.assert_allclose(ds["afc"].values[[0, 2]], [0.1, 0.3], atol=1e-8)

    # the failed case is retried by a rerun with a working runner; the others are not
    again = run_study(study, tmp_path, client=client, progress=False)
    assert again.done == [bad] and sorted(again.skipped) == sorted(report.done) and again.complete


# --- command line ------------------------------------------------------------------


def test_sweep_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "--workers" in text and "--scheduler" in text and "STUDY.toml" in text


def test_sweep_bad_study_exit_1_names_case_and_key(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text('[grid]\n"interface.mu" = [0.1, 0.2]\n"loading.presure" = [1.0]\n')
    assert main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "tribocell sweep: error" in err and "loading.presure" in err and "case 0" in err
    assert not (tmp_path / "o").exists()  # nothing ran, nothing written


def test_sweep_cli_on_its_own_local_cluster_then_plots(tmp_path, capsys):
    f = tmp_path / "one.toml"
    f.write_text("[set]\n" + "".join(f'"{k}" = {json.dumps(v)}\n' for k, v in FLAT.items())
                 + '[grid]\n"interface.mu" = [0.15, 0.25]\n')
    out = tmp_path / "o"
    assert main(["sweep", str(f), "--workers", "1", "--quiet", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 done now, 0 skipped" in text and str(out / "study.nc") in text
    # each finished case took its checkpoint along (to be extended with run --resume)
    cases = load_study(out / "study.toml").cases
    assert all((out / c.key / "checkpoint.npz").is_file() for c in cases)
    assert not any((out / ".checkpoints").iterdir())
    assert main(["sweep", str(f), "--workers", "1", "--quiet", "--out", str(out)]) == 0
    assert "0 done now, 2 skipped" in capsys.readouterr().out  # nothing to do: no cluster started
    assert load_study(out / "study.toml").cases[1].key == load_study(f).cases[1].key
    assert main(["plot", str(out), "--kind", "scan", "--out", str(tmp_path / "scan.svg")]) == 0
    svg = (tmp_path / "scan.svg").read_text()
    assert "<svg" in svg and "P2P-MFC" in svg
    assert main(["plot", str(out), "--kind", "scan", "--cases", "0,1", "--out", str(tmp_path / "s.pdf")]) == 0
    assert (tmp_path / "s.pdf").read_bytes().startswith(b"%PDF")
    assert main(["plot", str(out), "--kind", "scan", "--cases", "7"]) == 1
    assert "out of range" in capsys.readouterr().err


# --- examples ----------------------------------------------------------------------


def _example_files():
    return sorted(EXAMPLES.glob("*.toml"))


def test_every_study_of_spec_5_has_an_example():
    names = [p.name for p in _example_files()]
    for item in range(1, 9):
        assert any(re.match(f"study{item}[a-z]?_", n) for n in names), f"no example for SPEC §5 item {item}"


@pytest.mark.parametrize("path", _example_files(), ids=lambda p: p.name)
def test_example_parses_and_resolves(path):
    if path.name.startswith("study"):
        s = load_study(path)
        assert s.cases
        for c in s.cases:
            assert c.config.resolve() == c.config
    else:
        cfg = load_config(path).resolve()
        assert cfg.resolve() == cfg


def test_superpose_table_predicts_from_its_three_cases(tmp_path, client, capsys):
    """A [superpose] study writes superpose.nc from its labelled cases (synthetic
    signals here: the runner writes known sinusoids instead of simulating)."""
    study = study_from_dict({"set": {"loading.steps_per_pass": 40}, "cases": [
        {"label": "uni"},
        {"label": "bi", "master.texture.rms": 0.04},
        {"label": "par", "master.particle.mr": 8.0},
    ], "superpose": {"mean": "uni", "asperity": "bi", "particle": "par"}}, name="sp")

    def runner(config, case_dir):
        import numpy as np

        from tribocell.result import STEP_FIELDS, Result
        from tribocell.store import summary_dict, write_result

        n = config.loading.steps_per_pass
        t = np.arange(int(config.loading.passes * n) + 1) / n
        amp = 0.0 if config.master.particle is None and config.master.texture.rms == 0 else (
            0.02 if config.master.particle is None else 0.01)
        steps = {k: np.zeros(t.size) for k in STEP_FIELDS}
        steps.update(t_over_T=t, mfc=0.12 + amp * np.sin(2 * np.pi * t), fy=np.ones(t.size))
        result = Result(config=config, steps=steps, sliding=t > 0)
        write_result(result, case_dir)
        return summary_dict(result)

    report = run_study(study, tmp_path, client=client, progress=False, runner=runner)
    assert report.complete and report.superpose_nc == tmp_path / "superpose.nc", report.superpose_error
    sp = xr.open_dataset(report.superpose_nc, engine="h5netcdf").load()
    alpha = sp["alpha"].values
    np.testing.assert_allclose(sp["p2p_pred"].values,
                               2 * np.sqrt(0.02**2 + 0.01**2 + 2 * 0.02 * 0.01 * np.cos(np.pi * alpha)),
                               rtol=5e-3)
    assert sp.attrs["f_bar"] == pytest.approx(0.12)
    assert main(["superpose", str(tmp_path), "--alphas", "5", "--out", str(tmp_path / "again")]) == 0
    assert "smallest at α = -1" in capsys.readouterr().out
    assert main(["plot", str(tmp_path), "--kind", "scan", "--cases", "1", "--alpha", "0",
                 "--out", str(tmp_path / "overlay.png")]) == 0


def test_a_second_ctrl_c_while_the_workers_shut_down_still_writes_study_nc(tmp_path, monkeypatch):
    """Ctrl-C pressed twice: the second arrives while the sweep's own cluster closes.
    The sweep still counts its finished cases and writes study.nc from them."""
    import tribocell.study as study_mod

    close = study_mod._close

    def interrupted_close(client):
        close(client)
        raise KeyboardInterrupt

    monkeypatch.setattr(study_mod, "_close", interrupted_close)
    study = _mu_study([0.1])
    report = run_study(study, tmp_path / "o", workers=1, progress=False)
    assert report.interrupted and report.done == [study.cases[0].key]
    with xr.open_dataset(report.study_nc, engine="h5netcdf") as ds:
        assert bool(ds["finished"].values.all()) and np.isfinite(ds["afc"].values).all()

"""`tribocell run` with the real solver on a tiny flat cell: files, values, exit code,
and a run that stops early keeps what converged."""

import json

import numpy as np
import pytest

from tribocell.cli import main
from tribocell.store import read_result


def test_cli_run_writes_result_summary_and_plot(tmp_path, capsys):
    out = tmp_path / "flat"
    argv = ["run", "--quiet", "--out", str(out),
            "--set", "slave.texture.rms=0", "--set", "slave.elements=[2, 3]",
            "--set", "master.elements=[6, 6]", "--set", "loading.passes=1.5",
            "--set", "loading.steps_per_pass=6", "--set", "interface.mu=0.15"]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is True and summary["status"] == "converged"
    assert summary["afc"] == pytest.approx(0.15, abs=1e-8)
    assert summary["p2p"] < 1e-8
    ds = read_result(out)
    for name in ("time", "t_over_T", "slide", "normal_disp", "fx", "fy", "mfc",
                 "newton_iterations", "contact_fraction"):
        assert name in ds
    assert ds.attrs["status"] == "converged"
    assert "mu = 0.15" in ds.attrs["config"]
    sliding = ds["sliding"].values.astype(bool)
    assert np.allclose(ds["fy"].values[sliding], 1.0, rtol=1e-8)  # p̄·W = 1 MPa·µm = 1 N/m
    assert np.allclose(np.diff(ds["slide"].values[sliding]), 1 / 6)
    assert (out / "mfc.png").stat().st_size > 1000
    assert "AFC" in capsys.readouterr().out


def test_run_that_stops_early_keeps_its_steps(tmp_path):
    """A step control that cannot cut any further stops the run with the reason and
    the converged steps kept, written with exit code 2."""
    out = tmp_path / "stopped"
    argv = ["run", "--quiet", "--out", str(out),
            "--set", "slave.texture.rms=0", "--set", "slave.elements=[2, 3]",
            "--set", "master.elements=[6, 6]", "--set", "loading.passes=1",
            "--set", "loading.steps_per_pass=6",
            # Newton allowed a single iteration: the ramp's first increment cannot converge
            # quasi-statically (inertia would carry it: the fallback is off)
            "--set", "solver.max_newton=1", "--set", "solver.min_step=0.5",
            "--set", "dynamics.fallback=false"]
    assert main(argv) == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] is False
    assert "step cut below the minimum" in summary["status"]
    ds = read_result(out)
    assert ds.sizes["step"] == summary["n_steps"] > 0
    assert ds.attrs["status"] == summary["status"]

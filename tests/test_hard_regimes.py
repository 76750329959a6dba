"""benchmarks/hard_regimes.py as a study: the box written for `tribocell sweep` is the
box the script runs in-process, case for case."""

import sys
from pathlib import Path

import pytest

from tribocell.config import load_config
from tribocell.study import load_study

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import hard_regimes  # noqa: E402


@pytest.mark.parametrize("homogeneous", [False, True])
def test_the_study_file_holds_the_cases_the_script_runs(tmp_path, homogeneous):
    base = load_config(None, ["master.particle.mr=8", "master.particle.shift=-0.02", "loading.passes=3"]
                       if not homogeneous else ["loading.passes=3"])
    cases = hard_regimes.corner_cases(homogeneous)
    hard_regimes.write_study(tmp_path / "box" / "box.toml", base, cases)
    study = load_study(tmp_path / "box" / "box.toml")
    assert [c.label for c in study.cases] == [label for label, _ in cases]
    for c, (_, over) in zip(study.cases, cases):
        assert c.config == base.with_overrides(over).resolve()


def test_the_verdict_is_read_from_the_status():
    v = hard_regimes._file_verdict
    assert v({"converged": True, "status": "converged"}) == "-"
    stop = "step cut below the minimum at U = 0.4 µm: Newton stagnates"
    for tail, verdict in (("; the last converged state is near inversion: det F = 0.01", "collapse"),
                          ("; no unstable mode …: a numerical failure, not a snap", "numerical"),
                          ("; the sliding state is stable only while …: a stick-slip snap", "stick-slip"),
                          ("; the state is unstable even as it stands (lowest ω² = -1): a snap", "snap"),
                          ("", "-")):
        assert v({"converged": False, "status": stop + tail}) == verdict


def test_the_table_of_a_sweep_reads_its_cases(tmp_path, capsys):
    """``--table`` after ``tribocell sweep`` of a ``--study`` file: a row per case with
    the figures of its summary.json, and for a case not finished how far its checkpoint
    got."""
    import json
    import shutil

    from conftest import FLAT
    from tribocell.cli import main

    base = load_config(None, [f"{k}={json.dumps(v)}" for k, v in FLAT.items()])
    cases = [("mu = 0.1", {"interface.mu": 0.1}), ("mu = 0.3", {"interface.mu": 0.3})]
    hard_regimes.write_study(tmp_path / "box.toml", base, cases)
    assert main(["sweep", str(tmp_path / "box.toml"), "--workers", "1", "--quiet", "--out", str(tmp_path / "run")]) == 0
    study = load_study(tmp_path / "box.toml")
    # the second case as if its job had run out of time: its directory gone, a checkpoint left
    key = study.cases[1].key
    (tmp_path / "run" / ".checkpoints").mkdir(exist_ok=True)
    shutil.copy(tmp_path / "run" / key / "checkpoint.npz", tmp_path / "run" / ".checkpoints" / f"{key}.npz")
    shutil.rmtree(tmp_path / "run" / key)
    capsys.readouterr()
    hard_regimes.print_table(tmp_path / "run")
    rows = {ln.split("  ")[0].strip(): ln for ln in capsys.readouterr().out.splitlines()[1:] if ln.startswith("mu")}
    first = json.loads((tmp_path / "run" / study.cases[0].key / "summary.json").read_text())
    assert rows["mu = 0.1"].split()[3] == "yes" and f"{first['afc']:9.5f}".strip() in rows["mu = 0.1"]
    assert "unfinished:" in rows["mu = 0.3"] and "steps to U = " in rows["mu = 0.3"]


def test_the_cavity_column_says_closed_below_one_element():
    c = hard_regimes._cavity
    assert c(None, None) == "-"  # no soft particle
    assert c(0.37, True) == "closed" and c(1.59, False) == "1.59"

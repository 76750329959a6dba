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

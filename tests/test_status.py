"""``tribocell status``: where runs and sweeps stand, read from their files."""

import json
import shutil

import numpy as np
from conftest import FLAT, cell

from tribocell.checkpoint import load_checkpoint, save_checkpoint
from tribocell.cli import main
from tribocell.model import Model
from tribocell.solver import Stepper
from tribocell.status import format_rows, status
from tribocell.study import load_study

SETS = [arg for k, v in FLAT.items() for arg in ("--set", f"{k}={json.dumps(v)}")]


def _rows(capsys):
    """The printed table as {label: the row's fields after the label}, and its last line."""
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:3] == ["case", "state", "passes"]
    w = lines[0].index("state")  # the labels' column, padded
    return {ln[:w].strip(): ln[w:] for ln in lines[1:-1]}, lines[-1]


def test_a_run_directory_reads_as_its_summary_then_as_a_newer_checkpoint(tmp_path, capsys):
    out = tmp_path / "flat"
    assert main(["run", "--quiet", "--out", str(out), *SETS]) == 0
    summary = json.loads((out / "summary.json").read_text())
    capsys.readouterr()
    assert main(["status", str(out)]) == 0
    rows, count = _rows(capsys)
    f = rows["flat"].split()
    assert f[0] == "converged" and f[1] == "1.5/1.5" and int(f[2]) == summary["n_steps"]
    assert f"{summary['afc']:.5f}" == f[5] and count == "1 run: 1 converged"
    # a resume under way: its checkpoint (saved while it slides) is newer than the summary
    cfg = cell(FLAT).resolve()
    st = Stepper(Model(cfg, top="rigid"), cfg)
    st.approach()
    st.ramp(cfg.loading.ramp_steps)
    st.slide(0.5 * cfg.cell.width, cfg.loading.steps_per_pass)
    save_checkpoint(st, out / "checkpoint.npz", 12.0, "running")
    row = status(out)[0]
    assert row.state == "unfinished" and row.steps == len(st.history["time"]) and row.wall_seconds == 12.0
    assert row.passes == abs(st.U) / cfg.cell.width and row.total == cfg.loading.passes
    assert row.afc is None and row.saved_ago is not None and 0 <= row.saved_ago < 60
    text = format_rows([row])
    assert "checkpoint saved" in text and f"{row.passes:.3g}/1.5" in text and text.endswith("1 run: 1 unfinished")


def test_an_interrupted_run_is_told_apart_from_a_stop(tmp_path, capsys, monkeypatch):
    orig, calls = Stepper.advance, [0]

    def advance(self, U, p, sliding, v_fixed=None, probe=False):
        calls[0] += sliding
        if calls[0] == 4:
            raise KeyboardInterrupt
        return orig(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(Stepper, "advance", advance)
    out = tmp_path / "stopped"
    assert main(["run", "--quiet", "--out", str(out), *SETS]) == 2
    ck = load_checkpoint(out)
    row = status(out)[0]
    assert row.state == "interrupted" and row.note.startswith("interrupted by the user at U = ")
    assert row.steps == ck.n_steps and np.isclose(row.passes, abs(ck.slide) / 1.0) and row.passes < 1.5
    # the same run stopped by the solver instead reads as stopped, with its reason
    s = json.loads((out / "summary.json").read_text())
    s["status"] = "step cut below the minimum at step 9, U = 0.5 µm: Newton stagnates"
    (out / "summary.json").write_text(json.dumps(s))
    assert status(out)[0].state == "stopped" and status(out)[0].note == s["status"]


def test_a_sweep_directory_has_a_row_per_case(tmp_path, capsys):
    """A real sweep, then the states a cluster leaves behind: a case whose job ran out of
    time (its checkpoint only; ``run --resume`` takes it only with ``--out``), one whose
    task failed, one not started."""
    study_file = tmp_path / "s.toml"
    lines = ['[set]', *(f'"{k}" = {json.dumps(v)}' for k, v in FLAT.items()),
             '[[cases]]', 'label = "mu 0.1"', '"interface.mu" = 0.1',
             '[[cases]]', 'label = "mu 0.3"', '"interface.mu" = 0.3']
    study_file.write_text("\n".join(lines) + "\n")
    run = tmp_path / "run"
    assert main(["sweep", str(study_file), "--workers", "1", "--quiet", "--out", str(run)]) == 0
    assert f"tribocell status {run}" in capsys.readouterr().out  # the sweep says how to watch it
    study = load_study(study_file)
    first = json.loads((run / study.cases[0].key / "summary.json").read_text())
    # the second case as if its job had run out of time: its directory gone, a checkpoint left
    key = study.cases[1].key
    (run / ".checkpoints").mkdir(exist_ok=True)
    shutil.copy(run / key / "checkpoint.npz", run / ".checkpoints" / f"{key}.npz")
    ck = load_checkpoint(run / ".checkpoints" / f"{key}.npz")
    shutil.rmtree(run / key)
    # resumed by hand, such a case needs a directory of its own: the sweep's files stay as they are
    assert main(["run", "--resume", str(run / ".checkpoints" / f"{key}.npz"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "checkpoint of a sweep case" in err and "--out" in err
    assert sorted(p.name for p in (run / ".checkpoints").iterdir()) == [f"{key}.npz"]
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["cases"] += [{"index": 2, "label": "broken", "params": {}, "dir": "000000000001"},
                          {"index": 3, "label": "queued", "params": {}, "dir": "000000000002"}]
    (run / "manifest.json").write_text(json.dumps(manifest))
    (run / "000000000001").mkdir()
    (run / "000000000001" / "failed.json").write_text(json.dumps({"reason": "MemoryError: out of memory"}))
    capsys.readouterr()
    assert main(["status", str(run)]) == 0
    rows, count = _rows(capsys)
    assert rows["mu 0.1"].split()[0] == "converged" and rows["mu 0.1"].split()[5] == f"{first['afc']:.5f}"
    r = rows["mu 0.3"].split()
    assert r[0] == "unfinished" and r[1] == f"{abs(ck.slide):.3g}/1.5" and int(r[2]) == ck.n_steps
    assert "checkpoint saved" in rows["mu 0.3"]
    assert rows["broken"].split()[0] == "failed" and rows["broken"].endswith("MemoryError: out of memory")
    assert rows["queued"].split() == ["not", "started", *["-"] * 6]
    assert count == "4 runs: 1 converged, 1 failed, 1 unfinished, 1 not started"
    # the same rows for scripts
    assert main(["status", str(run), "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert [r["state"] for r in js] == ["converged", "unfinished", "failed", "not started"]
    assert js[0]["afc"] == first["afc"] and js[1]["steps"] == ck.n_steps and js[1]["slide"] == ck.slide
    # a damaged checkpoint is reported on its row; the other rows still stand
    (run / ".checkpoints" / f"{key}.npz").write_bytes(b"not a checkpoint")
    assert main(["status", str(run)]) == 0
    rows, count = _rows(capsys)
    assert rows["mu 0.3"].split()[:2] == ["unfinished", "-"] and "checkpoint unreadable: " in rows["mu 0.3"]
    assert rows["mu 0.1"].split()[0] == "converged" and count.startswith("4 runs: 1 converged")


def test_a_path_that_is_no_run_is_refused_by_name(tmp_path, capsys):
    assert main(["status", str(tmp_path / "missing")]) == 1
    assert "no directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["status", str(tmp_path / "empty")]) == 1
    err = capsys.readouterr().err
    assert "empty" in err and "summary.json" in err and "manifest.json" in err

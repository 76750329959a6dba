"""benchmarks/attempts.py: its attempt log, grouped into steps, is the run's own steps."""

import sys
from pathlib import Path

import numpy as np
from conftest import GENTLE, cell

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import attempts  # noqa: E402

#: the slide cuts its step back to 1/16 of the base step and grows it again (the
#: exact Coulomb law under a bilateral texture, a soft particle at 2 MPa; test_checkpoint)
HARD = {"interface.mu": 0.3, "master.texture.rms": 0.04, "master.particle.mr": 0.25,
        "loading.pressure": 2.0, "solver.slip_smoothing": 0.0}


def _a(U, length, ok, seconds=1.0, mode="quasi-static"):
    return dict(phase="slide", U=U, length=length, ok=ok, seconds=seconds, solves=2, mode=mode)


def test_attempts_are_grouped_into_steps_and_sorted_by_length():
    log = [dict(phase="ramp", U=0.0, length=0.0, ok=True, seconds=5.0, solves=3, mode="quasi-static"),
           _a(1.0, 1.0, True),  # first
           _a(2.0, 1.0, False), _a(2.0, 1.0, False, 2.0),  # the same length: fails with two attempts
           _a(1.5, 0.5, False), _a(1.5, 0.5, True),  # cut back: passes at its second attempt
           _a(2.0, 0.5, True),  # the same again
           _a(3.0, 1.0, True, mode="inertia")]  # doubled
    steps = attempts.steps_of(log)
    assert [(s["kind"], s["ok"], s["attempts"]) for s in steps] == [
        ("first", True, 1), ("same", False, 2), ("shorter", True, 2), ("same", True, 1), ("longer", True, 1)]
    assert steps[1]["seconds"] == 3.0 and steps[1]["solves"] == 4 and steps[-1]["mode"] == "inertia"
    table = attempts.step_table(steps)
    shares = [float(line.split()[-1].rstrip("%")) for line in table[1:]]
    assert len(table) == 1 + 5 and abs(sum(shares) - 100) <= 3  # each rounded to a percent
    failed = next(line for line in table if " failed " in line).split()
    assert failed[:5] == ["quasi-static", "failed", "same", "1", "2"] and float(failed[5]) == 3.0


def test_the_steps_that_passed_are_the_runs_sliding_steps():
    """On a slide that cuts back and grows again, the lengths of the passed steps are
    the run's increments of U, in order, and the failed ones are each followed by a
    shorter try."""
    cfg = cell(GENTLE, **HARD).resolve()
    r, log = attempts.run(cfg)
    assert r.converged
    steps = attempts.steps_of(log)
    passed = [s["length"] for s in steps if s["ok"]]
    U = r["slide"][r.sliding]
    assert np.allclose(passed, np.abs(np.diff(np.concatenate([[0.0], U]))), rtol=0, atol=1e-12)
    kinds = {s["kind"] for s in steps}
    assert {"shorter", "longer"} <= kinds
    for s, nxt in zip(steps, steps[1:]):
        if not s["ok"]:
            assert nxt["length"] < s["length"]
    assert sum(s["attempts"] for s in steps) == sum(a["phase"] == "slide" for a in log)


def test_a_time_limit_stops_the_run_as_ctrl_c_does():
    r, log = attempts.run(cell(GENTLE).resolve(), seconds=0.0)
    assert r.status.startswith("interrupted after 0 s (--seconds)") and log == []


def test_targets_are_grouped_with_their_lengths_and_costliest_first():
    log = [dict(phase="ramp", U=0.0, length=0.0, base=None, ok=True, seconds=9.0),
           # the last of these from a slide that drifted 2e-13 µm off the grid: the same target
           *[dict(phase="slide", U=2.0 + d, length=L, base=1.0, ok=False, seconds=3.0)
             for L, d in ((1.0, 0.0), (0.5, 0.0), (0.25, 2e-13))],
           dict(phase="slide", U=1.5, length=0.5, base=1.0, ok=True, seconds=1.0),
           dict(phase="slide", U=1.75, length=0.25, base=1.0, ok=True, seconds=2.0)]
    lines = attempts.target_table(log)
    rows = [line.split() for line in lines[1:]]
    # the wall: three attempts at ever shorter lengths, never passed, 9 of the 12 s
    assert rows[0] == ["2.000000000", "3", "no", "9.0", "75%", "1.00e+00", "2.50e-01"]
    assert [r[0] for r in rows] == ["2.000000000", "1.750000000", "1.500000000"]
    assert [r[2] for r in rows[1:]] == ["yes", "yes"]
    assert len(attempts.target_table(log, top=1)) == 2


def test_each_uzawa_augmentation_is_recorded_with_the_change_that_decides_it():
    """The change recorded for each augmentation is the one the augmentation loop tests
    (eq. 7.2): in an attempt that converged, above aug_tol at every augmentation but the
    last, at most aug_tol at the last; one record per augmentation."""
    cfg = cell(GENTLE, **HARD).resolve()
    r, log = attempts.run(cfg, augmentations=True)
    assert r.converged
    tol = cfg.solver.aug_tol
    uzawa = [a for a in log if a["solver"] == "uzawa"]
    converged = [a for a in uzawa if a["ok"]]
    assert converged and all(len(a["augs"]) == a["augmentations"] for a in uzawa)
    for a in converged:
        changes = [x["change"] for x in a["augs"]]
        assert changes[-1] <= tol and all(c > tol for c in changes[:-1])
    assert any(len(a["augs"]) > 1 for a in converged)
    x = converged[-1]["augs"][-1]
    assert x["which"] in ("lambda", "t") and x["limit"] >= 0.0
    assert all("augs" not in a for a in log if a["solver"] != "uzawa")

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

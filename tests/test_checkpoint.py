"""Checkpoints: a stopped run resumes where it stopped and repeats the uninterrupted run."""

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import GENTLE, cell
from tribocell.checkpoint import CHECKPOINT_FILE, load_checkpoint
from tribocell.cli import main
from tribocell.config import ConfigError
from tribocell.signal import steady_afc, summarize
from tribocell.simulate import simulate
from tribocell.solver import Stepper
from tribocell.store import read_result
from tribocell.study import run_case

#: a soft particle under a bilateral texture at 2 MPa and μ 0.3, with the exact
#: (unrounded) Coulomb law: the slide cuts its step back to 1/16 of the base step and
#: grows it again (25 sliding steps for 10 base steps)
HARD = {"interface.mu": 0.3, "master.texture.rms": 0.04, "master.particle.mr": 0.25,
        "loading.pressure": 2.0, "solver.slip_smoothing": 0.0}


@pytest.fixture(scope="module")
def uninterrupted():
    # with the fields of every step (they do not change the computation)
    return simulate(cell(GENTLE, **HARD, **{"solver.store_fields": True}))


def interrupt_at(monkeypatch, when):
    """Ctrl-C in a sliding attempt (as a user or a scheduler would stop a run): the
    ``when``-th one, or the first for which ``when(stepper)`` holds."""
    orig, calls = Stepper.advance, [0]

    def advance(self, U, p, sliding, v_fixed=None, probe=False):
        if sliding:
            calls[0] += 1
            if (when(self) if callable(when) else calls[0] == when):
                raise KeyboardInterrupt
        return orig(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(Stepper, "advance", advance)


def regrowing(stepper):
    """Inside the cut-back stretch, one success into the regrowth of the step."""
    loop = stepper.loop
    return loop is not None and loop.dU < loop.base and loop.streak == 1


def assert_same_run(steps, ref):
    # the same steps and Newton iterations, and the signal bit for bit: every step
    # attempt analyses its own first matrix (theory §7.7), so no round-off of the steps
    # before the checkpoint reaches the resumed run's linear solves
    np.testing.assert_array_equal(steps["slide"], ref.steps["slide"])
    np.testing.assert_array_equal(steps["newton_iterations"], ref.steps["newton_iterations"])
    for k in ("mfc", "fx", "fy", "normal_disp", "dissipation", "projection_jumps"):
        np.testing.assert_array_equal(steps[k], ref.steps[k], err_msg=k)


def test_an_interrupted_run_resumed_from_its_checkpoint_repeats_the_uninterrupted_run(
        uninterrupted, tmp_path, monkeypatch):
    ref = uninterrupted
    assert ref.converged
    du = np.diff(ref.steps["slide"][ref.sliding])
    assert du.min() < 0.2 * du.max()  # the slide does cut its steps back: the step control matters
    cfg = cell(GENTLE, **HARD)
    path = tmp_path / CHECKPOINT_FILE
    interrupt_at(monkeypatch, regrowing)
    stopped = simulate(cfg, checkpoint=path)
    monkeypatch.undo()
    assert stopped.status.startswith("interrupted by the user at U = ")  # a bare Ctrl-C says who
    ck = load_checkpoint(path)
    assert ck.n_steps == stopped.n_steps < ref.n_steps
    assert ck.meta["status"] == stopped.status
    loop = ck.meta["loop"]
    assert loop["dU"] < loop["base"] and loop["streak"] == 1  # stopped with the step cut back
    # stopped again before its slide begins, the resumed run leaves the same checkpoint
    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(Stepper, "slide", stop)
    again = simulate(resume=path, checkpoint=path)
    monkeypatch.undo()
    assert again.status.startswith("interrupted") and again.n_steps == ck.n_steps
    assert load_checkpoint(path).meta["loop"] == loop
    resumed = simulate(resume=path)
    assert resumed.converged
    assert_same_run(resumed.steps, ref)
    # the run's count of closest-point jumps goes on from the checkpoint
    assert 0 < stopped.timings["n_projection_jumps"] < ref.timings["n_projection_jumps"]
    assert resumed.timings["n_projection_jumps"] == ref.timings["n_projection_jumps"]
    assert resumed.wall_seconds > stopped.wall_seconds  # wall time adds up over the pieces


def test_the_cli_extends_a_finished_run_and_refuses_a_changed_cell(uninterrupted, tmp_path, capsys):
    ref = uninterrupted
    out = tmp_path / "run"
    sets = [a for k, v in {**GENTLE, **HARD}.items() for a in ("--set", f"{k}={v}")]
    # 0.5 passes end on the step grid (4 base steps), so the longer run takes the same steps
    assert main(["run", *sets, "--set", "loading.passes=0.5", "--out", str(out), "--quiet"]) == 0
    first = load_checkpoint(out)
    assert first.meta["status"] == "converged" and abs(first.slide) == pytest.approx(0.5 * 10.0)

    # a changed physical key, or fewer passes than already slid: refused before any computation
    for bad, key in (("interface.mu=0.2", "interface.mu"), ("master.elements=[8, 18]", "master.elements"),
                     ("loading.passes=0.4", "loading.passes")):
        assert main(["run", "--resume", str(out), "--set", bad, "--quiet"]) == 1
        assert key in capsys.readouterr().err
    assert load_checkpoint(out).n_steps == first.n_steps

    assert main(["run", "--resume", str(out), "--set", "loading.passes=1.25", "--quiet"]) == 0
    ds = read_result(out)
    assert ds.attrs["status"] == "converged"
    assert_same_run({k: ds[k].values for k in ref.steps}, ref)
    # the steady window and AFC follow the resumed run's 1.25 passes
    assert ds.attrs["afc"] == pytest.approx(summarize(ref)["afc"], rel=1e-10)
    # a later window (a transient that outlasted the first one) needs no more sliding
    assert main(["run", "--resume", str(out), "--set", "loading.steady_from=1", "--quiet"]) == 0
    late = read_result(out)
    assert late.sizes["step"] == ds.sizes["step"] and late["steady"].values.sum() < ds["steady"].values.sum()
    t, s = ref.steps["t_over_T"], ref.sliding
    assert late.attrs["afc"] == pytest.approx(steady_afc(t, ref.steps["mfc"], s, 1.25, start=1.0), rel=1e-12)
    assert late["steady"].values.tolist() == (s & (t >= 1.0 - 1e-9)).tolist()

    # no stored fields, but the checkpoint holds the last state: a snapshot draws it
    assert main(["plot", str(out), "--kind", "snapshot"]) == 0
    assert "the last step" in capsys.readouterr().out and (out / "snapshot.png").is_file()
    np.testing.assert_allclose(load_checkpoint(out).last_field(), ref.snapshots["u"][-1], rtol=0, atol=1e-10)


def test_a_sweep_case_whose_attempt_was_stopped_resumes_on_the_retry(uninterrupted, tmp_path, monkeypatch):
    cfg = cell(GENTLE, **HARD)
    ck = tmp_path / "checkpoints" / "case.npz"
    interrupt_at(monkeypatch, 29)
    with pytest.raises(KeyboardInterrupt):
        run_case(cfg, tmp_path / "attempt1", checkpoint=ck)
    monkeypatch.undo()
    n_stopped = load_checkpoint(ck).n_steps
    assert 0 < n_stopped < uninterrupted.n_steps
    # a stale checkpoint of another cell is not resumed (the retry starts over) ...
    with pytest.raises(ConfigError):
        load_checkpoint(ck).check(cell(GENTLE, **{**HARD, "interface.mu": 0.2}))
    # ... this one is: the retry repeats the uninterrupted run and keeps the checkpoint
    summary = run_case(cfg, tmp_path / "attempt2", checkpoint=ck)
    assert summary["converged"] and summary["n_steps"] == uninterrupted.n_steps
    assert not ck.exists() and (tmp_path / "attempt2" / CHECKPOINT_FILE).is_file()
    ds = read_result(tmp_path / "attempt2")
    assert_same_run({k: ds[k].values for k in uninterrupted.steps}, uninterrupted)


def test_sigterm_stops_a_cli_run_with_its_steps_and_checkpoint_written(tmp_path):
    """A cluster scheduler's wall-time limit sends SIGTERM: the run must end as after
    Ctrl-C (exit code 2, status says why, result and checkpoint written), not vanish."""
    out = tmp_path / "run"
    sets = [a for k, v in {**GENTLE, **HARD}.items() for a in ("--set", f"{k}={v}")]
    proc = subprocess.Popen([sys.executable, "-m", "tribocell.cli", "run", *sets, "--out", str(out), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ck = out / CHECKPOINT_FILE
    t0 = time.monotonic()
    while not ck.is_file() and proc.poll() is None and time.monotonic() - t0 < 300:
        time.sleep(0.05)  # the first checkpoint: the ramp is done, the slide begins
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 2, stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"].startswith("interrupted by SIGTERM at U = ")
    assert load_checkpoint(out).meta["status"] == summary["status"]
    assert read_result(out).sizes["step"] == summary["n_steps"] == load_checkpoint(out).n_steps


def test_the_progress_bar_shows_the_step_while_it_is_cut_back(capsys, monkeypatch):
    """A hard slide can stay at one U for a long time while its step is cut back; the
    bar then still refreshes after each failed step and says how small the step is."""
    import tqdm.auto

    class Unthrottled(tqdm.auto.tqdm):
        # tqdm prints an update only 0.1 s after the last print, so on a fast machine
        # the count of lines would depend on the speed; with no throttle every update
        # prints once, and a failed step adds a line only if the bar refreshes on it
        def __init__(self, *args, **kwargs):
            super().__init__(*args, mininterval=0, miniters=0, **kwargs)

    monkeypatch.setattr(tqdm.auto, "tqdm", Unthrottled)
    r = simulate(cell(GENTLE, **HARD), progress=True)
    assert r.converged
    lines = capsys.readouterr().err.replace("\r", "\n").splitlines()
    steps = [float(ln.split("step ")[1].split(" base")[0]) for ln in lines if " base, quasi-static" in ln]
    du = np.diff(r.steps["slide"][r.sliding])
    assert min(steps) == pytest.approx(du.min() / du.max(), rel=0.05)  # the deepest cut-back shows
    # one line per converged sliding step and one as the bar closes; more only if the
    # bar also refreshed after the failed steps (without that refresh: exactly these)
    assert len(steps) > int(r.sliding.sum()) + 1


def test_the_ramp_has_a_bar_that_shows_the_pressure_and_its_cut_back(capsys, monkeypatch):
    """The pressure ramp can take minutes (a collapsing near-void cuts it back for long);
    its bar shows the pressure reached, never going back, up to p̄, and the increment
    below a ramp step exactly when the ramp cut back."""
    import tqdm.auto

    class Unthrottled(tqdm.auto.tqdm):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, mininterval=0, miniters=0, **kwargs)

    monkeypatch.setattr(tqdm.auto, "tqdm", Unthrottled)
    for over in ({"loading.passes": 0.05, "loading.pressure": 0.1},
                 {"loading.passes": 0.05, "loading.pressure": 2.0, "loading.ramp_steps": 2}):
        cfg = cell(GENTLE, **over)
        r = simulate(cfg, progress=True)
        assert r.converged
        lines = [ln for ln in capsys.readouterr().err.replace("\r", "\n").splitlines() if "pressure ramp" in ln]
        shown = [float(re.search(r"([0-9.e+-]+)/[0-9.e+-]+ MPa", ln).group(1)) for ln in lines]
        cuts = [float(ln.split("increment ")[1].split(" step")[0]) for ln in lines if "increment" in ln]
        assert np.all(np.diff(shown) >= 0) and shown[-1] == pytest.approx(cfg.loading.pressure, rel=1e-3)
        n_ramp = int((~r.sliding).sum()) - 2  # the converged ramp increments (less the start and the approach)
        assert (min(cuts) < 1) == (n_ramp > cfg.loading.ramp_steps), (n_ramp, cuts)


def test_a_run_resumed_with_the_closest_point_projection_goes_on_from_its_state(tmp_path):
    """``solver.projection`` may change on resume (theory §5.9): the saved state's points
    are projected anew, the slip of the next step starts there, and the slide goes on to
    the AFC of a run with the vertical projection throughout (they differ by 1.7e-5 on
    this cell when run apart)."""
    from test_physics import REL_PROJECTION

    path = tmp_path / CHECKPOINT_FILE
    vertical = {"solver.projection": "vertical"}
    first = simulate(cell(GENTLE, **{"loading.passes": 0.5}, **vertical), checkpoint=path)
    assert first.converged, first.status
    ck = load_checkpoint(path)
    cfg = ck.config.with_overrides({"solver.projection": "normal", "loading.passes": 1.25})
    # restored: the last step's slave coordinates are the closest points of its state
    from tribocell.model import Model

    model = Model(cfg.resolve(), top=cfg.loading.top)
    st = Stepper(model, cfg.resolve())
    ck.restore(st)
    ct = model.contact
    u = model.expand(st.q, st.U)
    um, us = ct._surface_dofs(u)
    a = ct.A0 + np.einsum("qa,qak->qk", ct.Nm, um[ct.im])
    (c, c1), _, _ = ct._slave_curve(st.cs.zeta_n, us, upto=1)
    assert np.max(np.abs(np.sum((a - c) * c1, axis=1))) < 1e-10
    assert np.max(np.abs(st.cs.zeta_n - ck.arrays["zeta_n"])) > 1e-6  # not the vertical roots
    resumed = simulate(cfg, resume=ck)
    assert resumed.converged, resumed.status
    assert resumed.n_steps > first.n_steps
    whole = simulate(cell(GENTLE, **vertical))
    assert summarize(resumed)["afc"] == pytest.approx(summarize(whole)["afc"], rel=REL_PROJECTION)
    # the first resumed step starts from the saved state: no jump in the signal
    k = first.n_steps
    assert abs(resumed.steps["mfc"][k] - whole.steps["mfc"][k]) < 1e-3


def test_a_run_resumed_with_another_slip_smoothing_goes_on_to_the_same_afc(tmp_path):
    """``solver.slip_smoothing`` may change on resume: a run that cycles between stick and
    slip can be retried with another δ. AFC does not depend on δ above round-off
    (verification §3), so the resumed run ends on the AFC of a run with δ = 1e-3 throughout."""
    path = tmp_path / CHECKPOINT_FILE
    first = simulate(cell(GENTLE, **{"loading.passes": 0.5, "solver.slip_smoothing": 0.01}), checkpoint=path)
    assert first.converged, first.status
    ck = load_checkpoint(path)
    resumed = simulate(ck.config.with_overrides({"solver.slip_smoothing": 0.0, "loading.passes": 1.25}), resume=ck)
    assert resumed.converged, resumed.status
    assert resumed.config.solver.slip_smoothing == 0.0
    whole = simulate(cell(GENTLE))
    assert summarize(resumed)["afc"] == pytest.approx(summarize(whole)["afc"], rel=1e-9)


def test_a_run_held_by_its_error_control_resumes_as_it_would_have_gone_on(tmp_path, monkeypatch):
    """Whether a dynamic step may double is decided by the local error of the step just
    converged (``dynamics.error_tol``, theory §7.8), not by state a checkpoint would
    have to keep: a run stopped where that error holds the step back goes on with the
    same steps."""
    cfg = cell(GENTLE, **{"dynamics.density": 1e3, "dynamics.error_tol": 1e-3, "loading.passes": 0.25})
    ref = simulate(cfg)
    assert ref.converged and ref.timings["n_time_rejected"] > 0

    def held(st):  # the step is short, the streak would let it double, the error does not
        L = st.loop
        return (L is not None and st.dynamic and L.dU < L.base and L.streak >= L.patience
                and st.time_error is not None and 8 * st.time_error > 1e-3)

    path = tmp_path / CHECKPOINT_FILE
    interrupt_at(monkeypatch, held)
    stopped = simulate(cfg, checkpoint=path)
    monkeypatch.undo()
    assert stopped.status.startswith("interrupted") and stopped.n_steps < ref.n_steps
    resumed = simulate(resume=path)
    assert resumed.converged
    assert_same_run(resumed.steps, ref)


def test_a_checkpoint_from_before_the_knots_followed_the_particle_keeps_its_mesh(tmp_path):
    """A checkpoint written before solver.mesh_follows_particle (no "mesh_shift" in its
    metadata) holds a state on knots at x = 0, h, 2h, …: it reads back with the option
    off, and resuming it with the option on is refused naming the key, instead of
    carrying the state onto moved knots."""
    cfg = cell(GENTLE, master__particle={"mr": 8.0, "shift": 2.7, "vf": 0.25, "alpha": 0.05},
               loading__passes=0.25)
    path = tmp_path / CHECKPOINT_FILE
    assert simulate(cfg, checkpoint=path).converged
    ck = load_checkpoint(path)
    assert ck.meta["mesh_shift"] == pytest.approx(cfg.resolve().mesh_shift) and ck.meta["mesh_shift"] != 0.0
    assert ck.config.solver.mesh_follows_particle
    ck.check(cfg.with_overrides({"loading.passes": 0.5}))  # the same knots: may go on

    with np.load(path) as z:  # the same checkpoint as an earlier version wrote it
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop("meta").tobytes().decode())
    del meta["mesh_shift"]
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    ck_old = load_checkpoint(old)
    assert not ck_old.config.solver.mesh_follows_particle and ck_old.config.resolve().mesh_shift == 0.0
    with pytest.raises(ConfigError, match="solver.mesh_follows_particle"):
        ck_old.check(cfg.with_overrides({"loading.passes": 0.5}))
    ck_old.check(cfg.with_overrides({"loading.passes": 0.5, "solver.mesh_follows_particle": False}))


def test_a_checkpoint_from_before_the_jump_record_resumes_with_its_steps_marked_unrecorded(tmp_path):
    """A checkpoint written before result.nc had ``projection_jumps`` has no history of
    it: it resumes (no long run is lost), its steps get −1 (not recorded), and the steps
    after the resume are counted (0 or more)."""
    cfg = cell(GENTLE, loading__passes=0.25)
    path = tmp_path / CHECKPOINT_FILE
    first = simulate(cfg, checkpoint=path)
    assert first.converged and np.all(first.steps["projection_jumps"] >= 0)
    with np.load(path) as z:  # the same checkpoint as an earlier version wrote it
        arrays = {k: z[k] for k in z.files if k != "h_projection_jumps"}
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    r = simulate(cfg.with_overrides({"loading.passes": 0.5}), resume=old)
    assert r.converged and r.n_steps > first.n_steps
    jumps = r.steps["projection_jumps"]
    assert np.all(jumps[: first.n_steps] == -1) and np.all(jumps[first.n_steps :] >= 0)


def test_a_guard_switched_on_as_the_last_resort_stays_on_in_the_resumed_run(tmp_path, monkeypatch):
    """The guard the run switched on by itself (``solver.piercing_guard_fallback``,
    theory §5.11) is part of the state: the resumed run goes on with it, and a resumed
    config that sets ``solver.piercing_guard`` anew takes its place."""
    from test_failures import _blocked_unguarded

    from tribocell.model import Model

    _blocked_unguarded(monkeypatch, 0.5)  # past 0.5 W only the guard passes
    cfg = cell(GENTLE, solver__piercing_guard_fallback=1e-4, loading__passes=0.75)
    path = tmp_path / CHECKPOINT_FILE
    first = simulate(cfg, checkpoint=path)
    assert first.converged and first["guarded"][-1], first.status
    ck = load_checkpoint(path)
    more = cfg.with_overrides({"loading.passes": 1.0})
    for guard, depth in ((0.0, 1e-4), (0.2, 0.2)):  # as saved; set anew
        c = more.with_overrides({"solver.piercing_guard": guard}).resolve()
        st = Stepper(Model(c, top=c.loading.top), c)
        ck.restore(st)
        h = st.model.contact.h_min
        assert st.model.contact.guard_depth == pytest.approx(depth * h)
        assert st.guard_switched_at == pytest.approx(0.5 * cfg.cell.width)
    r = simulate(more, resume=ck)
    assert r.converged and r.n_steps > first.n_steps, r.status
    new = slice(first.n_steps, None)
    # guarded from the first resumed step, which needed no fallback: the guard was on
    assert r["guarded"][new].all() and not r["regularized"][new].any()


def test_a_checkpoint_from_before_the_guard_record_resumes_with_its_steps_marked_by_its_config(tmp_path):
    cfg = cell(GENTLE, loading__passes=0.25, solver__piercing_guard=0.1)
    path = tmp_path / CHECKPOINT_FILE
    first = simulate(cfg, checkpoint=path)
    assert first.converged and first["guarded"].all()
    with np.load(path) as z:  # the same checkpoint as an earlier version wrote it
        arrays = {k: z[k] for k in z.files if k != "h_guarded"}
    meta = json.loads(arrays["meta"].tobytes().decode())
    del meta["guard"], meta["guard_switched_at"]
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    r = simulate(cfg.with_overrides({"loading.passes": 0.5}), resume=old)
    assert r.converged and r.n_steps > first.n_steps
    assert r["guarded"].all()  # the guard of its config, on throughout


def test_a_run_that_stopped_is_retried_from_the_step_that_last_passed(tmp_path, monkeypatch):
    """A run that stopped (step cut below the minimum) and is resumed with other settings
    starts from the length of its last step that passed (at least 16 minimum steps, where
    a fallback starts), not from the step below the minimum where it stopped (one more
    failure there would end the retry at once)."""
    from tribocell.solver import StepOutcome

    path = tmp_path / CHECKPOINT_FILE
    cfg = cell(GENTLE, **{"dynamics.fallback": False, "solver.piercing_guard_fallback": 0.0})
    orig = Stepper.advance

    def failing(self, U, p, sliding, v_fixed=None, probe=False):
        if sliding and abs(U) > 3.0:  # a hard point past U = 3 µm (0.3 passes)
            return StepOutcome(self.q, None, 0, False, "made to fail", [])
        return orig(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(Stepper, "advance", failing)
    stopped = simulate(cfg, checkpoint=path)
    assert stopped.status.startswith("step cut below the minimum") and "made to fail" in stopped.status
    ck = load_checkpoint(path)
    assert ck.meta["loop"]["dU"] < cfg.resolve().solver.min_step * ck.meta["loop"]["base"]
    U = ck.arrays["h_slide"]
    last = abs(U[-1] - U[-2])
    monkeypatch.setattr(Stepper, "advance", orig)
    tried = []

    def logged(self, U, p, sliding, v_fixed=None, probe=False):
        if sliding:
            tried.append(abs(U - self.U))
        return orig(self, U, p, sliding, v_fixed, probe)

    monkeypatch.setattr(Stepper, "advance", logged)
    retried = simulate(cfg, resume=ck)  # the hard point is gone: as with settings that pass it
    assert retried.converged, retried.status
    base, min_step = ck.meta["loop"]["base"], cfg.resolve().solver.min_step
    assert tried[0] == pytest.approx(max(last, 16 * min_step * base), rel=1e-12)
    assert tried[0] > 2 * ck.meta["loop"]["dU"]
    assert retried.n_steps > ck.n_steps

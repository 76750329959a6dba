"""simulate(config) -> Result: the one entry point of a single run (DESIGN data flow).

    config → Model (geometry, spaces, materials, contact, plate) → Stepper
      (approach, pressure ramp, sliding) → history → Result
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from .checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from .config import Config
from .model import Model
from .result import STEP_FIELDS, Result
from .solver import RESTART_STEPS, SolverFailure, Stepper


def simulate(config: Config | None = None, progress: bool = False, threads: int = 1,
             checkpoint: str | Path | None = None, checkpoint_seconds: float = 60.0,
             resume: str | Path | Checkpoint | None = None) -> Result:
    """Run one unit cell through pressure loading and sliding; never loses what converged.

    ``progress`` shows a bar over the pressure ramp, then one over the sliding passes.
    BLAS/MKL threads are pinned to ``threads`` (one is fastest at these sizes). A run
    that stops early returns the steps converged so far with ``status`` saying why.

    ``checkpoint``: a file the run's state is saved to (:mod:`tribocell.checkpoint`)
    after the ramp, every ``checkpoint_seconds`` while it slides, and at its end.
    ``resume``: a checkpoint (file, run directory or :class:`Checkpoint`) to go on from,
    with ``config`` (None: the checkpoint's own) up to its ``loading.passes``; it is
    checked against the checkpoint (:class:`~tribocell.config.ConfigError`) before
    anything is computed. The returned result holds every step, the checkpoint's too.
    """
    ck = None
    if resume is not None:
        ck = resume if isinstance(resume, Checkpoint) else load_checkpoint(resume)
        config = config or ck.config
    cfg = (config or Config()).resolve()
    if ck is not None:
        ck.check(cfg)
    t0 = time.perf_counter()
    wall0 = ck.meta["wall_seconds"] if ck is not None else 0.0
    bar = ramp_bar = None
    slid = False  # past the ramp: a state worth a checkpoint
    last_save = [time.perf_counter()]

    def save(status="running"):
        last_save[0] = time.perf_counter()
        try:
            save_checkpoint(stepper, checkpoint, wall0 + time.perf_counter() - t0, status)
        except OSError as exc:  # the run goes on; its result is still returned and written
            warnings.warn(f"could not write the checkpoint {str(checkpoint)!r}: {exc}", stacklevel=2)

    def periodic():
        if time.perf_counter() - last_save[0] >= checkpoint_seconds:
            save()

    with threadpool_limits(limits=threads):
        model = Model(cfg, top="rigid" if ck is None else cfg.loading.top)
        stepper = Stepper(model, cfg)
        status = "converged"
        try:
            loop = None
            if ck is None:
                stepper.approach()
                if progress:
                    ramp_bar = _RampBar(cfg.loading.pressure)
                stepper.ramp(cfg.loading.ramp_steps, progress=None if ramp_bar is None else
                             lambda p, cut: ramp_bar.show(p, cut, stepper.dynamic))
                if ramp_bar is not None:
                    ramp_bar.close()
                if cfg.loading.top == "traction":
                    stepper.switch_model(Model(cfg, top="traction"))
                    stepper.equilibrate()
                stepper.set_dynamic(cfg.dynamics.density)  # None: quasi-static (fallback aside)
            else:
                loop = stepper.loop = ck.restore(stepper)  # (the first save below keeps it)
                # inside a fallback, it goes on (unless a density is given for the whole run)
                in_fallback = (loop is not None and loop.release_at is not None
                               and cfg.dynamics.density is None and cfg.dynamics.fallback)
                if cfg.dynamics.density is not None:
                    stepper.set_dynamic(cfg.dynamics.density)
                elif in_fallback:
                    stepper.set_dynamic(cfg.dynamics.fallback_density)
                if loop is not None and not in_fallback:
                    loop.release_at = None
                status0 = ck.meta["status"]
                if loop is not None and status0 not in ("running", "converged") \
                        and not status0.startswith("interrupted"):
                    # a run that stopped: its step control ended below the minimum step, where
                    # one more failure would end the retry at once; the retry (with other
                    # settings) starts from the length of the last step that passed, and at
                    # least from where a fallback starts (RESTART_STEPS minimum quasi-static steps)
                    U_h = stepper.history["slide"]
                    last = abs(U_h[-1] - U_h[-2]) if len(U_h) >= 2 else 0.0
                    loop.dU = min(max(last, RESTART_STEPS * cfg.solver.min_step * loop.base), loop.base)
                    loop.streak, loop.patience, loop.grown, loop.reset = 0, 2, False, False
                    loop.recent.clear()
            slid = True
            if checkpoint is not None:
                save()
            if progress:
                from tqdm.auto import tqdm

                bar = tqdm(total=float(cfg.loading.passes), initial=abs(stepper.U) / cfg.cell.width,
                           unit="pass", desc="sliding",
                           bar_format="{l_bar}{bar}| {n:.2f}/{total:g} passes [{elapsed}<{remaining}{postfix}]")

            def tick(d):
                # the step and the mode, so that a run that cuts its step back (and
                # slides little for a long time) shows what it is doing
                L = stepper.loop
                mode = "inertia" if stepper.dynamic else "quasi-static"
                bar.set_postfix_str(f"step {L.dU / L.base:.2g} base, {mode}", refresh=False)
                if d > 0:
                    bar.update(d)
                else:
                    bar.refresh()

            # to U = passes·W, or to the step grid's next point past it (Config.slide_end)
            distance = cfg.slide_end - stepper.U
            stepper.slide(distance, cfg.loading.steps_per_pass, progress=tick if bar is not None else None, loop=loop,
                          checkpoint=periodic if checkpoint is not None else None)
        except SolverFailure as err:
            status = err.reason
        except KeyboardInterrupt as exc:  # Ctrl-C, or a signal the CLI turns into one (SIGTERM)
            status = f"interrupted {str(exc) or 'by the user'} at {stepper.where()}"
        finally:
            for b in (ramp_bar, bar):
                if b is not None:
                    b.close()
            if checkpoint is not None and slid:
                save(status)
    h = stepper.history
    steps = {k: np.asarray(h[k], float) for k in STEP_FIELDS}
    for k in ("newton_iterations", "regularized", "relaxed", "projection_jumps", "guarded"):  # counts and flags
        steps[k] = steps[k].astype(int)
    timings = dict(stepper.model.timings)
    timings.update(stepper.newton.timings)
    timings["n_projection_jumps"] = stepper.model.contact.n_jumps
    snapshots = {"u": np.asarray(stepper.fields)} if stepper.fields else {}
    return Result(config=cfg, steps=steps, sliding=np.asarray(h["sliding"], bool), status=status,
                  wall_seconds=wall0 + time.perf_counter() - t0, timings=timings, snapshots=snapshots,
                  diagnostics={"last_residuals": stepper.residuals, "stability": stepper.stability,
                               "compression": stepper.compression,
                               "relaxations": stepper.relaxations,
                               # how far each soft particle's cavity has closed in the last
                               # converged state (theory §10.4), against the master's h_min
                               "outlines": stepper.model.outline_state(stepper.q, stepper.U),
                               "h_min": stepper.model.contact.h_min,
                               # µm, the clearance of the cavity contact (theory §10.6); 0: off
                               "cavity_contact": (stepper.model.cavity_contact.delta
                                                  if stepper.model.cavity_contact is not None else 0.0)})


class _RampBar:
    """A bar over the pressure ramp: the pressure reached (MPa) and, while the ramp cuts
    back, the size of its increment as a fraction of a ramp step; ", inertia" while the
    ramp is in its inertia fallback."""

    def __init__(self, pressure: float):
        from tqdm.auto import tqdm

        self.bar = tqdm(total=float(pressure), unit="MPa", desc="pressure ramp",
                        bar_format="{l_bar}{bar}| {n:.3g}/{total:g} MPa [{elapsed}{postfix}]")

    def show(self, p: float, cut: float, inertia: bool = False):
        self.bar.n = min(float(p), self.bar.total)
        self.bar.set_postfix_str(f"increment {cut:.2g} step" + (", inertia" if inertia else ""), refresh=False)
        self.bar.refresh()

    def close(self):
        self.bar.close()

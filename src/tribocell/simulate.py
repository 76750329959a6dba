"""simulate(config) -> Result: the one entry point of a single run (DESIGN data flow).

    config → Model (geometry, spaces, materials, contact, plate) → Stepper
      (approach, pressure ramp, sliding) → history → Result
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from .config import Config
from .model import Model
from .result import STEP_FIELDS, Result
from .solver import SolverFailure, Stepper


def simulate(config: Config | None = None, progress: bool = False, threads: int = 1) -> Result:
    """Run one unit cell through pressure loading and sliding; never loses what converged.

    ``progress`` shows a bar over the sliding passes. BLAS/MKL threads are pinned to
    ``threads`` (one is fastest at these sizes). A run that stops early returns the
    steps converged so far with ``status`` saying why.
    """
    cfg = (config or Config()).resolve()
    t0 = time.perf_counter()
    bar = None
    with threadpool_limits(limits=threads):
        model = Model(cfg, top="rigid")
        stepper = Stepper(model, cfg)
        status = "converged"
        try:
            stepper.approach()
            stepper.ramp(cfg.loading.ramp_steps)
            if cfg.loading.top == "traction":
                stepper.switch_model(Model(cfg, top="traction"))
                stepper.equilibrate()
            if progress:
                from tqdm.auto import tqdm

                bar = tqdm(total=float(cfg.loading.passes), unit="pass", desc="sliding",
                           bar_format="{l_bar}{bar}| {n:.2f}/{total:g} passes [{elapsed}<{remaining}]")
            tick = (lambda d: bar.update(d)) if bar is not None else None
            distance = cfg.loading.direction * cfg.loading.passes * cfg.cell.width
            stepper.set_dynamic(cfg.dynamics.density)  # None: quasi-static (fallback aside)
            stepper.slide(distance, cfg.loading.steps_per_pass, progress=tick)
        except SolverFailure as err:
            status = err.reason
        except KeyboardInterrupt:
            status = f"interrupted by the user at {stepper.where()}"
        finally:
            if bar is not None:
                bar.close()
    h = stepper.history
    steps = {k: np.asarray(h[k], float) for k in STEP_FIELDS}
    steps["newton_iterations"] = steps["newton_iterations"].astype(int)
    steps["regularized"] = steps["regularized"].astype(int)
    steps["relaxed"] = steps["relaxed"].astype(int)
    timings = dict(stepper.model.timings)
    timings.update(stepper.newton.timings)
    snapshots = {"u": np.asarray(stepper.fields)} if stepper.fields else {}
    return Result(config=cfg, steps=steps, sliding=np.asarray(h["sliding"], bool), status=status,
                  wall_seconds=time.perf_counter() - t0, timings=timings, snapshots=snapshots,
                  diagnostics={"last_residuals": stepper.residuals, "stability": stepper.stability,
                               "compression": stepper.compression,
                               "relaxations": stepper.relaxations})

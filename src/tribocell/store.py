"""Result ⇄ netCDF (xarray), with the provenance SPEC §7 asks for.

A run directory holds ``result.nc`` (one row per converged step along dimension
``step``; units in each variable's ``units`` attribute, the unit system, the full
resolved config as TOML, the package version and the status as global attributes),
``summary.json`` and ``mfc.png``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import xarray as xr

from . import __version__
from .result import STEP_FIELDS, Result
from .signal import steady_mask, summarize
from .units import UNIT_SYSTEM, UNITS

RESULT_FILE = "result.nc"
SUMMARY_FILE = "summary.json"
PLOT_FILE = "mfc.png"
SUMMARY_KEYS = ("afc", "p2p", "converged", "n_steps", "newton_iterations", "wall_seconds", "status")


def result_to_dataset(result: Result) -> xr.Dataset:
    """The Dataset written to ``result.nc``.

    Besides the :data:`STEP_FIELDS` columns it holds the boolean masks ``sliding`` and
    ``steady`` (the window AFC and P2P are taken over) and one ``snapshot_<name>``
    variable per entry of ``result.snapshots``.
    """
    n = result.n_steps
    data_vars = {}
    for name in STEP_FIELDS:
        values = np.asarray(result.steps[name])
        if values.shape != (n,):
            raise ValueError(f"step field {name!r} has shape {values.shape}, expected ({n},)")
        data_vars[name] = ("step", values, {"units": UNITS[name]})
    sliding = np.asarray(result.sliding, dtype=bool)
    steady = steady_mask(result.steps["t_over_T"], sliding, result.config.loading.passes)
    data_vars["sliding"] = ("step", sliding, {"long_name": "sliding step (not pressure ramp)"})
    data_vars["steady"] = ("step", steady, {"long_name": "step in the AFC/P2P window"})
    for name, array in result.snapshots.items():
        array = np.asarray(array)
        dims = tuple(f"snapshot_{name}_{i}" for i in range(array.ndim))
        data_vars[f"snapshot_{name}"] = (dims, array)
    summary = summarize(result)
    attrs = {
        "config": result.config.to_toml(),
        "units": UNIT_SYSTEM,
        "tribocell_version": __version__,
        "status": result.status,
        "afc": summary["afc"],
        "p2p": summary["p2p"],
        "wall_seconds": float(result.wall_seconds),
    }
    attrs.update({f"timing_{k}_seconds": float(v) for k, v in result.timings.items()})
    return xr.Dataset(data_vars, coords={"step": np.arange(n)}, attrs=attrs)


def summary_dict(result: Result) -> dict:
    """The content of ``summary.json``; NaN metrics (no steady step) become None."""
    s = summarize(result)
    return {
        "afc": _finite_or_none(s["afc"]),
        "p2p": _finite_or_none(s["p2p"]),
        "converged": bool(result.converged),
        "n_steps": result.n_steps,
        "newton_iterations": int(np.sum(result.steps["newton_iterations"])),
        "wall_seconds": float(result.wall_seconds),
        "status": result.status,
    }


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def write_result(result: Result, out_dir: str | Path) -> dict[str, Path]:
    """Write ``result.nc``, ``summary.json`` and ``mfc.png``; return their paths."""
    from .plot import save_signal_plot  # matplotlib only when plotting

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"result": out / RESULT_FILE, "summary": out / SUMMARY_FILE, "plot": out / PLOT_FILE}
    result_to_dataset(result).to_netcdf(paths["result"], engine="h5netcdf")
    paths["summary"].write_text(json.dumps(summary_dict(result), indent=2) + "\n")
    save_signal_plot(result, paths["plot"])
    return paths


def read_result(path: str | Path) -> xr.Dataset:
    """Load ``result.nc`` (or the one inside a run directory) fully into memory."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no result file at {str(path)!r}")
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()

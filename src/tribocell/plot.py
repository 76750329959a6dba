"""Figures. Built on matplotlib's object API with the Agg canvas: no display is
needed and the pyplot backend of an interactive session is left alone.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .result import Result
from .signal import afc as _afc
from .signal import steady_mask


def _signal_data(obj) -> dict:
    """Normalize a Result or a result Dataset to the arrays a signal plot needs."""
    if isinstance(obj, Result):
        cfg = obj.config
        t, mfc = np.asarray(obj["t_over_T"]), np.asarray(obj["mfc"])
        sliding = np.asarray(obj.sliding, dtype=bool)
        steady = steady_mask(t, sliding, cfg.loading.passes)
        mu, pressure, status = cfg.interface.mu, cfg.loading.pressure, obj.status
    else:  # xarray Dataset from tribocell.store
        cfg = tomllib.loads(obj.attrs.get("config", ""))
        t, mfc = obj["t_over_T"].values, obj["mfc"].values
        sliding = obj["sliding"].values.astype(bool)
        steady = obj["steady"].values.astype(bool)
        mu = cfg.get("interface", {}).get("mu", float("nan"))
        pressure = cfg.get("loading", {}).get("pressure", float("nan"))
        status = obj.attrs.get("status", "?")
    return {
        "t": t[sliding],
        "mfc": mfc[sliding],
        "steady": steady[sliding],
        "afc": _afc(t, mfc, steady),
        "mu": mu,
        "pressure": pressure,
        "status": status,
    }


def plot_signal(ds_or_result, ax: Axes | None = None) -> Axes:
    """MFC against t/T (sliding steps), AFC dashed, steady window shaded."""
    if ax is None:
        fig = Figure(figsize=(6.4, 3.6), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    d = _signal_data(ds_or_result)
    ax.plot(d["t"], d["mfc"], lw=1.2, color="C0", label="MFC")
    if d["steady"].any():
        ts = d["t"][d["steady"]]
        ax.axvspan(ts[0], ts[-1], color="0.9", zorder=0, label="steady window")
        ax.axhline(d["afc"], ls="--", color="C3", lw=1.0, label=f"AFC = {d['afc']:.4g}")
    ax.set_xlabel("normalized time t/T (passes)")
    ax.set_ylabel("MFC = $F_x/F_y$ (–)")
    ax.set_title(f"μ = {d['mu']:g}, p̄ = {d['pressure']:g} MPa — {d['status']}")
    if d["t"].size:
        ax.legend(loc="best", fontsize="small")
    return ax


def save_signal_plot(ds_or_result, path: str | Path) -> Path:
    """Write the signal plot of a Result or result Dataset to ``path`` (PNG, PDF…)."""
    ax = plot_signal(ds_or_result)
    ax.figure.savefig(path, dpi=150)
    return Path(path)

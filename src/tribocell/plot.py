"""Figures. Built on matplotlib's object API with the Agg canvas: no display is
needed and the pyplot backend of an interactive session is left alone.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .config import Config, tomllib
from .result import Result
from .signal import is_drifting, pass_drift, steady_afc, steady_mask
from .signal import p2p as steady_p2p


#: the per-step flags the signal plot marks (result.nc columns)
_FLAGS = ("regularized", "projection_jumps", "guarded")


def _signal_data(obj) -> dict:
    """Normalize a Result or a result Dataset to the arrays a signal plot needs."""
    if isinstance(obj, Result):
        cfg = obj.config
        t, mfc = np.asarray(obj["t_over_T"]), np.asarray(obj["mfc"])
        sliding = np.asarray(obj.sliding, dtype=bool)
        passes, start = cfg.loading.passes, cfg.loading.steady_from
        steady = steady_mask(t, sliding, passes, start)
        mu, pressure, status = cfg.interface.mu, cfg.loading.pressure, obj.status
        flags = {k: np.asarray(obj.steps[k]) for k in _FLAGS if k in obj.steps}
    else:  # xarray Dataset from tribocell.store
        cfg = tomllib.loads(obj.attrs.get("config", ""))
        t, mfc = obj["t_over_T"].values, obj["mfc"].values
        sliding = obj["sliding"].values.astype(bool)
        steady = obj["steady"].values.astype(bool)
        passes = cfg.get("loading", {}).get("passes", Config().loading.passes)
        start = cfg.get("loading", {}).get("steady_from")
        mu = cfg.get("interface", {}).get("mu", float("nan"))
        pressure = cfg.get("loading", {}).get("pressure", float("nan"))
        status = obj.attrs.get("status", "?")
        flags = {k: obj[k].values for k in _FLAGS if k in obj}
    n = t.size
    afc_value = steady_afc(t, mfc, sliding, passes, steady, start)
    afc_drift, p2p_drift = pass_drift(t, mfc, sliding, passes, start)
    return {
        "t": t[sliding],
        "mfc": mfc[sliding],
        "steady": steady[sliding],
        "afc": afc_value,
        # the AFC of the last whole pass minus the one before, where that is a drift
        "afc_drift": (afc_drift if is_drifting(afc_value, steady_p2p(mfc, steady, t), afc_drift, p2p_drift)
                      else None),
        "mu": mu,
        "pressure": pressure,
        "status": status,
        # sliding steps solved with inertia regularization, and those whose attempts had
        # closest points of active nodes jump across the slave (theory §5.12)
        "regularized": np.asarray(flags.get("regularized", np.zeros(n)))[sliding] > 0,
        "jumps": np.asarray(flags.get("projection_jumps", np.zeros(n)))[sliding] > 0,
        # sliding steps with the piercing guard on (theory §5.11)
        "guarded": np.asarray(flags.get("guarded", np.zeros(n)))[sliding] > 0,
    }


def plot_signal(ds_or_result, ax: Axes | None = None) -> Axes:
    """MFC against t/T (sliding steps), AFC dashed, steady window shaded; the steps solved
    with inertia regularization and those where closest points jumped (result.nc
    ``regularized``, ``projection_jumps``) are marked, and where the piercing guard was
    switched on midway (``guarded``) a dotted line."""
    if ax is None:
        fig = Figure(figsize=(6.4, 3.6), layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    d = _signal_data(ds_or_result)
    ax.plot(d["t"], d["mfc"], lw=1.2, color="C0", label="MFC")
    # where the signal needed help: inertia regularization, a discontinuous residual
    for key, style, what in (("regularized", dict(marker="o", ms=2.5, color="0.45"), "inertia-regularized"),
                             ("jumps", dict(marker="x", ms=4, color="C1"), "closest-point jumps")):
        m = d[key]
        if m.any():
            ax.plot(d["t"][m], d["mfc"][m], ls="none", label=f"{what} ({int(m.sum())} steps)", **style)
    g = d["guarded"]
    if g.any() and not g.all():  # switched on midway, as the last resort: from where
        ax.axvline(d["t"][np.argmax(g)], ls=":", color="C2", lw=1.0, label="piercing guard on")
    if d["steady"].any():
        ts = d["t"][d["steady"]]
        ax.axvspan(ts[0], ts[-1], color="0.9", zorder=0, label="steady window")
        drift = "" if d["afc_drift"] is None else f" (still drifting, {d['afc_drift']:+.2g} a pass)"
        ax.axhline(d["afc"], ls="--", color="C3", lw=1.0, label=f"AFC = {d['afc']:.4g}{drift}")
    ax.set_xlabel("normalized time t/T (passes)")
    ax.set_ylabel("MFC = $F_x/F_y$ (–)")
    # a stop's status is a sentence or more: two lines of it, cut with an ellipsis
    lines = textwrap.wrap(f"μ = {d['mu']:g}, p̄ = {d['pressure']:g} MPa — {d['status']}", 72,
                          max_lines=2, placeholder=" …")
    ax.set_title("\n".join(lines), fontsize="medium" if len(lines) == 1 else "small")
    if d["t"].size:
        ax.legend(loc="best", fontsize="small")
    return ax


def save_signal_plot(ds_or_result, path: str | Path) -> Path:
    """Write the signal plot of a Result or result Dataset to ``path`` (PNG, PDF…)."""
    ax = plot_signal(ds_or_result)
    ax.figure.savefig(path, dpi=150)
    return Path(path)


# --- study figures -----------------------------------------------------------------


def _new_figure(nrows: int = 1, figsize=(6.4, 3.6), sharex: bool = False):
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, axes


def _axis_label(ds, key: str) -> str:
    attrs = ds[key].attrs if key in ds.variables else {}
    name, units = attrs.get("long_name", key), attrs.get("units", "")
    return f"{name} ({'–' if units in ('1', '') else units})"


def _value_text(value) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):g}"
    return str(value)


def _setting(ds, key: str, value) -> str:
    """``name = value unit`` for legends, e.g. ``p̄ = 0.5 MPa``."""
    attrs = ds[key].attrs if key in ds.variables else {}
    units = attrs.get("units", "")
    unit = "" if units in ("1", "") else " " + units.replace("um", "µm")
    return f"{attrs.get('long_name', key)} = {_value_text(value)}{unit}"


def _swept_keys(ds) -> list[str]:
    import json

    return list(json.loads(ds.attrs.get("swept_keys", "[]")))


def scan_table(ds, x: str | None = None, curve: str | None = None) -> tuple[str, str | None, list]:
    """A study Dataset as curves:
    ``(x, curve, [(curve values, x, p2p, afc, converged, regularized), ...])``.

    ``x`` defaults to the first swept key, ``curve`` to the second (one curve per value;
    further swept keys split the curves further). Works for grid and [[cases]] studies.
    """
    keys = _swept_keys(ds)
    if not keys:
        raise ValueError("the study sweeps no key: nothing to scan")
    x = x or keys[0]
    if x not in keys:
        raise ValueError(f"{x!r} is not a swept key of the study (swept: {', '.join(keys)})")
    rest = [k for k in keys if k != x]
    curve = curve or (rest[0] if rest else None)
    others = [k for k in rest if k != curve]
    flat = ds.drop_dims("step") if "step" in ds.dims else ds
    if "case" not in flat.dims:
        flat = flat.stack(case=list(flat.dims))
    groups: dict = {}
    for i in range(flat.sizes["case"]):
        row = flat.isel(case=i)
        label_parts = [row[k].item() for k in ([curve] if curve else []) + others]
        gkey = tuple(label_parts)
        reg = int(row["regularized_steps"]) if "regularized_steps" in row else 0
        groups.setdefault(gkey, []).append(
            (row[x].item(), float(row["p2p"]), float(row["afc"]), bool(row["converged"]), reg > 0))
    curves = []
    for gkey, pts in groups.items():
        pts.sort(key=lambda p: p[0])
        xs, p2p, afc, conv, reg = (np.array(v) for v in zip(*pts))
        curves.append((gkey, xs, p2p, afc, conv, reg))
    return x, curve, curves


def plot_scan(ds, x: str | None = None, curve: str | None = None, superpose=None) -> Figure:
    """P2P-MFC (top) and AFC (bottom) against the first swept key, one curve per value
    of the second. Unconverged runs: open markers; runs with inertia-regularized steps:
    squares; failed cases are left out. An α scan that starts at α = −1 and stops short
    of +1 is closed periodically (α = +1 is the same cell).
    ``superpose``: a superposition Dataset (``p2p_pred``/``afc_pred`` over ``alpha``)
    drawn dashed when the x key is the particle position α.
    """
    x, curve, curves = scan_table(ds, x, curve)
    fig, (ax_p, ax_a) = _new_figure(2, figsize=(6.4, 6.0), sharex=True)
    keys = _swept_keys(ds)
    others = [k for k in keys if k not in (x, curve)]
    for i, (gkey, xs, p2p, afc, conv, reg) in enumerate(curves):
        color = f"C{i % 10}"
        names = ([curve] if curve else []) + others
        label = ", ".join(_setting(ds, k, v) for k, v in zip(names, gkey))
        numeric = np.issubdtype(np.asarray(xs).dtype, np.number)
        if numeric and x == "master.particle.alpha" and np.isclose(xs[0], -1) and not np.isclose(xs[-1], 1):
            # α = +1 is the cell of α = −1 (SPEC §6): close the period
            xs, p2p, afc, conv, reg = (np.append(v, v[0]) for v in (xs, p2p, afc, conv, reg))
            xs[-1] = 1.0
        xv = xs if numeric else np.arange(len(xs))
        for ax, y in ((ax_p, p2p), (ax_a, afc)):
            ax.plot(xv, y, "-", color=color, lw=1.2, label=label or ("computed" if superpose is not None else None))
            ax.plot(xv[conv & ~reg], y[conv & ~reg], "o", color=color, ms=4)
            if (conv & reg).any():
                ax.plot(xv[conv & reg], y[conv & reg], "s", color=color, ms=5)
            if (~conv).any():
                ax.plot(xv[~conv], y[~conv], "o", mfc="none", color=color, ms=5)
        if not numeric:
            ax_a.set_xticks(xv, [str(v) for v in xs])
    if superpose is not None and x == "master.particle.alpha":
        a = superpose["alpha"].values
        ax_p.plot(a, superpose["p2p_pred"].values, "--", color="k", lw=1.2, label="superposition")
        ax_a.plot(a, superpose["afc_pred"].values, "--", color="k", lw=1.2, label="superposition (f̄)")
    ax_p.set_ylabel("P2P-MFC (–)")
    ax_a.set_ylabel("AFC (–)")
    ax_a.set_xlabel(_axis_label(ds, x))
    if any((~c[4]).any() for c in curves):
        ax_p.plot([], [], "o", mfc="none", color="0.4", label="not converged")
    if any(c[5].any() for c in curves):
        ax_p.plot([], [], "s", color="0.4", label="inertia-regularized")
    for ax in (ax_p, ax_a):
        ax.grid(True, color="0.9")
    if ax_p.get_legend_handles_labels()[0]:
        ax_p.legend(loc="best", fontsize="small")
    title = ds.attrs.get("study", "")
    if title:
        ax_p.set_title(title)
    return fig


def plot_study_signals(ds, cases=None, superpose=None, alpha=None) -> Figure:
    """MFC against t/T of chosen cases of a study (flat indices in study order; default:
    up to the first 8), sliding steps only. With ``superpose`` and ``alpha``, the
    predicted signal for that α is drawn dashed over the same t/T range.
    """
    keys = _swept_keys(ds)
    flat = ds if "case" in ds.dims else ds.stack(case=[d for d in ds.dims if d != "step"])
    n = flat.sizes["case"]
    cases = list(range(min(n, 8))) if cases is None else list(cases)
    bad = [c for c in cases if not 0 <= c < n]
    if bad:
        raise ValueError(f"case index {bad[0]} out of range (the study has {n} cases, 0…{n - 1})")
    fig, (ax,) = _new_figure(1, figsize=(6.4, 3.8))
    tmax = 0.0
    for j, c in enumerate(cases):
        row = flat.isel(case=c)
        sliding = row["sliding"].values.astype(bool)
        t, f = row["t_over_T"].values[sliding], row["mfc"].values[sliding]
        parts = [_setting(flat, k, row[k].item()) for k in keys]
        if "label" in row.coords and str(row["label"].item()):
            parts = [str(row["label"].item())]
        ax.plot(t, f, lw=1.2, color=f"C{j % 10}", label=", ".join(parts) or f"case {c}")
        if t.size:
            tmax = max(tmax, float(t.max()))
    if superpose is not None and alpha is not None:
        i = int(np.argmin(np.abs(superpose["alpha"].values - alpha)))
        phase = superpose["phase"].values
        pred = superpose["mfc_pred"].values[i]
        reps = int(np.ceil(tmax)) or 1
        tt = np.concatenate([phase + k for k in range(reps)] + [[reps]])
        ff = np.concatenate([pred] * reps + [pred[:1]])
        a = float(superpose["alpha"].values[i])
        ax.plot(tt, ff, "--", color="k", lw=1.0, label=f"superposition, α = {a:g}")
    ax.set_xlabel("normalized time t/T (passes)")
    ax.set_ylabel("MFC = $F_x/F_y$ (–)")
    ax.grid(True, color="0.9")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")
    return fig


def plot_superpose(sp, computed=None) -> Figure:
    """Predicted P2P-MFC against α (line); ``computed``: a study Dataset scanned over α,
    drawn as markers (one set per value of its other swept key)."""
    fig, (ax,) = _new_figure(1, figsize=(6.4, 3.8))
    ax.plot(sp["alpha"].values, sp["p2p_pred"].values, "-", color="k", lw=1.4, label="superposition")
    if computed is not None:
        _, curve, curves = scan_table(computed, "master.particle.alpha")
        for i, (gkey, xs, p2p, *_) in enumerate(curves):
            label = "computed" + (f", {_setting(computed, curve, gkey[0])}" if curve else "")
            ax.plot(xs, p2p, "o", color=f"C{i % 10}", ms=4, label=label)
    ax.set_xlabel("particle position α (–)")
    ax.set_ylabel("P2P-MFC (–)")
    ax.set_title(f"superposition predictor, f̄ = {sp.attrs.get('f_bar', float('nan')):.4g}")
    ax.grid(True, color="0.9")
    ax.legend(loc="best", fontsize="small")
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write a figure; the format follows the suffix (.png at 200 dpi, .pdf/.svg vector)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=200)
    return path

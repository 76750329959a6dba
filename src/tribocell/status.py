"""Where runs and sweeps stand, read from their files (``tribocell status``).

A composite cell takes hours, and a study of them a cluster's night, so one wants to
see, while they run or after a job's wall time ran out, which cases are done, which
stopped and why, and how far the others got. Everything here is read from what the
runs write anyway: a run directory's ``summary.json`` and ``result.nc`` once it ended,
its ``checkpoint.npz`` while it slides (saved every minute, docs/studies.md), and a
sweep directory's ``manifest.json``, case directories and ``.checkpoints/``. Nothing is
computed and nothing is written.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from .checkpoint import CHECKPOINT_FILE, load_checkpoint
from .config import Config, ConfigError
from .store import RESULT_FILE, SUMMARY_FILE, read_result
from .study import CHECKPOINT_DIR, FAILED_FILE, MANIFEST_FILE, is_finished

#: the states of a run, in the order a sweep's count lists them
STATES = ("converged", "stopped", "interrupted", "failed", "unfinished", "not started")


@dataclass
class RunStatus:
    """One run (or sweep case) as its files show it."""

    label: str
    #: "converged"; "stopped" (ended early, its steps kept: ``note`` says why);
    #: "interrupted" (Ctrl-C or a scheduler's SIGTERM: ``tribocell run --resume`` goes on);
    #: "failed" (a sweep case whose task raised; a rerun retries it); "unfinished"
    #: (sliding, or killed: a checkpoint but no result); "not started"
    state: str
    passes: float | None = None  # t/T reached
    slide: float | None = None  # µm, U reached
    total: float | None = None  # loading.passes
    steps: int | None = None
    regularized: int | None = None  # steps with the inertia regularization
    wall_seconds: float | None = None
    afc: float | None = None
    p2p: float | None = None
    drifting: bool | None = None  # AFC/P2P of the last two passes differ (theory §8)
    saved_ago: float | None = None  # s since the checkpoint an unfinished run was read from
    note: str = ""  # the stop's status sentence, the failure's reason

    @property
    def hours_per_pass(self) -> float | None:
        """Wall time per pass slid so far (an unfinished run's pace)."""
        if not self.passes or self.wall_seconds is None:
            return None
        return self.wall_seconds / 3600.0 / self.passes


def _ended(converged: bool, status: str) -> str:
    """The state of a run that ended with this ``status`` sentence."""
    if converged:
        return "converged"
    return "interrupted" if status.startswith("interrupted") else "stopped"


def _from_checkpoint(label: str, path: Path, state: str | None = None, note: str = "") -> RunStatus:
    try:
        ck = load_checkpoint(path)
    except ConfigError as exc:  # another version's, or damaged: the other rows still count
        return RunStatus(label=label, state=state or "unfinished",
                         note="; ".join(x for x in (note, f"checkpoint unreadable: {exc}") if x))
    cfg = ck.config
    h_reg = ck.arrays.get("h_regularized")
    status = ck.meta["status"]
    if state is None:  # a checkpoint whose run ended but wrote no result (killed while writing)
        state = "unfinished" if status == "running" else _ended(status == "converged", status)
    if not note and status not in ("running", "converged"):
        note = status
    return RunStatus(label=label, state=state, passes=abs(ck.slide) / cfg.cell.width, slide=ck.slide,
                     total=cfg.loading.passes,
                     steps=ck.n_steps, regularized=None if h_reg is None else int(h_reg.sum()),
                     wall_seconds=ck.meta["wall_seconds"], saved_ago=time.time() - path.stat().st_mtime,
                     note=note)


def _from_summary(label: str, run_dir: Path) -> RunStatus:
    s = json.loads((run_dir / SUMMARY_FILE).read_text())
    passes = slide = total = None
    if (run_dir / RESULT_FILE).is_file():
        ds = read_result(run_dir)
        t, u = ds["t_over_T"].values, ds["slide"].values
        passes, slide = (float(abs(t[-1])), float(u[-1])) if len(t) else (0.0, 0.0)
        total = Config.from_toml(ds.attrs["config"]).loading.passes
    return RunStatus(label=label, state=_ended(s["converged"], s["status"]), passes=passes, slide=slide,
                     total=None if total is None else float(total), steps=s["n_steps"],
                     regularized=s.get("regularized_steps"), wall_seconds=s.get("wall_seconds"), afc=s.get("afc"),
                     p2p=s.get("p2p"), drifting=s.get("drifting"), note="" if s["converged"] else s["status"])


def run_status(run_dir: str | Path, label: str | None = None) -> RunStatus:
    """The state of the run that ``tribocell run`` writes into ``run_dir``: its summary,
    or, where the checkpoint is newer (a resume under way, or killed), the checkpoint."""
    run_dir = Path(run_dir)
    label = label or run_dir.name
    summary, ck = run_dir / SUMMARY_FILE, run_dir / CHECKPOINT_FILE
    if summary.is_file() and not (ck.is_file() and ck.stat().st_mtime > summary.stat().st_mtime):
        return _from_summary(label, run_dir)
    if ck.is_file():
        return _from_checkpoint(label, ck)
    raise ConfigError(f"{str(run_dir)!r} is neither a run directory ({SUMMARY_FILE} or {CHECKPOINT_FILE}) "
                      f"nor a sweep directory ({MANIFEST_FILE})")


def case_status(sweep_dir: str | Path, case: dict) -> RunStatus:
    """The state of one case of the sweep in ``sweep_dir`` (an entry of its manifest)."""
    sweep_dir = Path(sweep_dir)
    label, d = case["label"] or str(case["index"]), sweep_dir / case["dir"]
    if is_finished(d):
        return run_status(d, label)
    failed = d / FAILED_FILE
    reason = json.loads(failed.read_text()).get("reason", "?") if failed.is_file() else ""
    ck = sweep_dir / CHECKPOINT_DIR / f"{case['dir']}.npz"
    if ck.is_file():  # running, or its job ran out of time: how far it got
        return _from_checkpoint(label, ck, "failed" if reason else "unfinished", reason)
    return RunStatus(label=label, state="failed" if reason else "not started", note=reason)


def sweep_status(sweep_dir: str | Path) -> list[RunStatus]:
    """One :class:`RunStatus` per case of the sweep in ``sweep_dir`` (manifest order)."""
    cases = json.loads((Path(sweep_dir) / MANIFEST_FILE).read_text())["cases"]
    return [case_status(sweep_dir, c) for c in cases]


def status(path: str | Path) -> list[RunStatus]:
    """The rows for ``path``: a sweep directory's cases, or the one run of a run directory."""
    path = Path(path)
    if not path.is_dir():
        raise ConfigError(f"no directory {str(path)!r}")
    if (path / MANIFEST_FILE).is_file():
        return sweep_status(path)
    return [run_status(path)]


def _ago(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def format_rows(rows: list[RunStatus]) -> str:
    """A table of ``rows`` and a line that counts their states. AFC and P2P of a run
    that did not converge are in brackets: a partial steady window, not a result."""
    w = max([len("case")] + [len(r.label) for r in rows])

    def num(x, spec, width):
        if x is None or (isinstance(x, float) and math.isnan(x)):
            return f"{'-':>{width}}"
        return f"{format(x, spec):>{width}}"

    def signal(x, converged):
        if x is None or math.isnan(x):
            return f"{'-':>10}"
        return f"{x:10.5f}" if converged else f"{'(' + format(x, '.5f') + ')':>10}"

    lines = [f"{'case':<{w}} {'state':<11} {'passes':>8} {'steps':>6} {'reg.':>5} {'wall (h)':>8} "
             f"{'AFC':>10} {'P2P':>10}  note"]
    for r in rows:
        passes = "-" if r.passes is None else f"{r.passes:.3g}" + ("" if r.total is None else f"/{r.total:g}")
        notes = []
        if r.state in ("unfinished", "failed") and r.saved_ago is not None:
            pace = r.hours_per_pass
            notes.append(f"checkpoint saved {_ago(r.saved_ago)} ago"
                         + ("" if pace is None else f", {pace:.2g} h a pass so far"))
        if r.drifting:
            notes.append("still drifting (loading.steady_from, theory §8)")
        if r.note:
            notes.append(r.note)
        ok = r.state == "converged"
        wall = None if r.wall_seconds is None else r.wall_seconds / 3600
        lines.append(f"{r.label:<{w}} {r.state:<11} {passes:>8} {num(r.steps, 'd', 6)} {num(r.regularized, 'd', 5)} "
                     f"{num(wall, '.2f', 8)} {signal(r.afc, ok)} {signal(r.p2p, ok)}  {'; '.join(notes)}".rstrip())
    counts = {s: sum(r.state == s for r in rows) for s in STATES}
    lines.append(f"{len(rows)} run{'s' if len(rows) != 1 else ''}: "
                 + ", ".join(f"{n} {s}" for s, n in counts.items() if n))
    return "\n".join(lines)

"""Parameter studies (SPEC §5, §7): a list of config overrides mapped over
:func:`tribocell.simulate.simulate` by dask.distributed, resumable, combined into
``study.nc``.

A study file (TOML)::

    base = "cell.toml"        # optional config file, relative to the study file
    description = "..."       # optional, copied into study.nc
    [set]                     # overrides applied to every case
    "master.texture.rms" = 0.04
    [grid]                    # cartesian product of these lists (first key varies slowest)
    "master.particle.alpha" = [-1.0, 0.0, 1.0]
    "master.particle.mr" = [8, 0.25]
    # or, instead of [grid], an explicit list:
    # [[cases]]
    # label = "bilateral"     # optional name of the case (not a config key)
    # "master.texture.rms" = 0.04

Neither ``[grid]`` nor ``[[cases]]``: one case (base + set). Keys are dotted config
keys; nested tables (``[cases.master.particle]``) are read as dotted keys too.

Every case is validated before anything runs. A case's directory is named by the first
12 hex digits of the SHA-256 of its resolved config's TOML, so a rerun of the same (or
an extended) study skips the cases already finished and two studies that share a case
share its result. A case is written into ``.partial/`` first and renamed into place
with a ``done`` marker written last: a killed worker or Ctrl-C never leaves a case
looking finished. A case whose task raised (or whose worker died) gets a
``failed.json`` with the reason; it is retried by the next run of the study. While a
case runs, its state is checkpointed in ``.checkpoints/`` (:mod:`tribocell.checkpoint`),
so that the retry of a case whose worker was killed (a cluster job's wall-time limit,
say) or that was interrupted goes on from where it stopped instead of starting over.

The sweep directory holds: one run directory per case (``result.nc``,
``summary.json``, ``mfc.png``, ``checkpoint.npz``, ``config.toml``, ``done``), ``study.toml`` (the study,
self-contained, with ``base.toml``), ``manifest.json`` (case → directory) and
``study.nc``.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import os
import shutil
import time
import traceback
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .config import Config, ConfigError, apply_overrides, config_from_dict, flatten_keys, tomllib

STUDY_FILE = "study.toml"
BASE_FILE = "base.toml"
MANIFEST_FILE = "manifest.json"
STUDY_NC = "study.nc"
SUPERPOSE_NC = "superpose.nc"
DONE_FILE = "done"
FAILED_FILE = "failed.json"
CASE_CONFIG_FILE = "config.toml"
PARTIAL_DIR = ".partial"
CHECKPOINT_DIR = ".checkpoints"  # the state of cases that run or were stopped (not wiped)
KEY_LENGTH = 12

_TOP_KEYS = ("base", "description", "set", "grid", "cases", "superpose")
_SUPERPOSE_ROLES = ("mean", "asperity", "particle")

#: units and names of the config keys a study usually sweeps (labels of study.nc and plots)
KEY_INFO = {
    "cell.width": ("W", "um"),
    "loading.pressure": ("p̄", "MPa"),
    "loading.velocity": ("v̄", "m/s"),
    "loading.passes": ("passes", "1"),
    "loading.steps_per_pass": ("steps per pass", "1"),
    "interface.mu": ("μ", "1"),
    "slave.height": ("H_s", "um"),
    "master.height": ("H_m", "um"),
    "slave.shear_modulus": ("G_s", "MPa"),
    "master.shear_modulus": ("G_m", "MPa"),
    "slave.texture.rms": ("RMS_s", "um"),
    "master.texture.rms": ("RMS_m", "um"),
    "master.particle.mr": ("MR = G_p/G_m", "1"),
    "master.particle.alpha": ("α", "1"),
    "master.particle.shift": ("d", "um"),
    "master.particle.vf": ("VF", "1"),
    "master.particle.radius": ("r", "um"),
    "master.material": ("master material", ""),
    "slave.material": ("slave material", ""),
    "dynamics.density": ("ρ", "kg m-3"),
}


class StudyError(ConfigError):
    """A study file that cannot be run; the message names the case and the key."""


@dataclass(frozen=True)
class Case:
    """One case of a study: its swept values and its resolved config."""

    index: int
    params: dict[str, Any]  # the values that vary between cases (grid or [[cases]] keys)
    config: Config  # resolved
    label: str = ""

    @cached_property
    def key(self) -> str:
        """Directory name: short hash of the resolved config's TOML."""
        return case_key(self.config)


@dataclass
class Study:
    """A loaded, validated study."""

    name: str
    kind: str  # "grid", "cases" or "single"
    base_toml: str  # the base config file's text ("" = the default cell)
    set: dict[str, Any]
    grid: dict[str, list]
    cases: list[Case]
    description: str = ""
    superpose: dict[str, str] = field(default_factory=dict)
    source: Path | None = None

    @property
    def keys(self) -> list[str]:
        """The swept keys: the grid's, or every key set in some [[cases]] table."""
        if self.kind == "grid":
            return list(self.grid)
        seen: dict[str, None] = {}
        for c in self.cases:
            seen.update(dict.fromkeys(c.params))
        return list(seen)

    def to_toml(self, base_name: str | None = BASE_FILE) -> str:
        """A self-contained study file (``base`` = ``base_name`` when there is a base)."""
        data: dict[str, Any] = {}
        if self.base_toml and base_name:
            data["base"] = base_name
        if self.description:
            data["description"] = self.description
        if self.set:
            data["set"] = dict(self.set)
        if self.kind == "grid":
            data["grid"] = {k: list(v) for k, v in self.grid.items()}
        elif self.kind == "cases":
            data["cases"] = [({"label": c.label} if c.label else {}) | c.params for c in self.cases]
        if self.superpose:
            data["superpose"] = dict(self.superpose)
        return tomli_w.dumps(data)


def case_key(config: Config) -> str:
    """First :data:`KEY_LENGTH` hex digits of the SHA-256 of the resolved config's TOML."""
    text = config.resolve().to_toml()
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:KEY_LENGTH]


# --- loading -----------------------------------------------------------------------


def _describe(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in params.items()) or "no overrides"


def load_study(path: str | Path) -> Study:
    """Read and validate a study file; raises :class:`StudyError` before any computation."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise StudyError(f"cannot read study {str(path)!r}: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"invalid TOML in study {str(path)!r}: {exc}") from None
    return study_from_dict(data, name=path.stem, root=path.parent, source=path)


def study_from_dict(data: Mapping[str, Any], name: str = "study", root: str | Path = ".",
                    source: Path | None = None) -> Study:
    """Build a :class:`Study` from a parsed study file; ``base`` is relative to ``root``."""
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise StudyError(f"unknown study key(s) {', '.join(map(repr, unknown))}"
                         f" (a study has: {', '.join(_TOP_KEYS)}; config keys go in [set], [grid] or [[cases]])")
    base_toml = ""
    if "base" in data:
        if not isinstance(data["base"], str):
            raise StudyError(f"base must be a file name (got {data['base']!r})")
        base_path = Path(root) / data["base"]
        try:
            base_toml = base_path.read_text(encoding="utf-8")
        except OSError as exc:
            raise StudyError(f"base: cannot read config {str(base_path)!r}: {exc.strerror}") from None
    try:
        base = tomllib.loads(base_toml)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"base: invalid TOML in {data['base']!r}: {exc}") from None

    common = _table(data, "set")
    has_grid, has_cases = "grid" in data, "cases" in data
    if has_grid and has_cases:
        raise StudyError("give [grid] or [[cases]], not both")
    grid: dict[str, list] = {}
    entries: list[tuple[str, dict[str, Any]]] = []
    if has_grid:
        kind = "grid"
        grid = _table(data, "grid")
        if not grid:
            raise StudyError("[grid] is empty")
        for k, v in grid.items():
            if not isinstance(v, list) or not v:
                raise StudyError(f"grid key {k!r} must be a non-empty list of values (got {v!r})")
            if k in common:
                raise StudyError(f"key {k!r} is both in [set] and in [grid]")
        keys = list(grid)
        entries = [("", dict(zip(keys, values))) for values in itertools.product(*grid.values())]
    elif has_cases:
        kind = "cases"
        raw = data["cases"]
        if not isinstance(raw, list) or not raw or not all(isinstance(c, Mapping) for c in raw):
            raise StudyError("cases must be a non-empty list of [[cases]] tables")
        for c in raw:
            params = flatten_keys(c)
            label = params.pop("label", "")
            if not isinstance(label, str):
                raise StudyError(f"[[cases]] label must be a string (got {label!r})")
            entries.append((label, params))
        labels = [lb for lb, _ in entries if lb]
        dup = {lb for lb in labels if labels.count(lb) > 1}
        if dup:
            raise StudyError(f"[[cases]] labels must be unique (repeated: {', '.join(sorted(dup))})")
    else:
        kind = "single"
        entries = [("", {})]

    cases, problems = [], []
    for i, (label, params) in enumerate(entries):
        try:
            raw_cfg = apply_overrides(apply_overrides(base, common), params)
            cfg = config_from_dict(raw_cfg).resolve()
        except ConfigError as exc:
            what = f"case {i}" + (f" {label!r}" if label else "") + f" ({_describe(params)})"
            problems.append(f"{what}: {exc}")
            continue
        cases.append(Case(index=i, params=params, config=cfg, label=label))
    if problems:
        shown = problems[:5]
        more = f"\n(and {len(problems) - 5} more bad cases)" if len(problems) > 5 else ""
        raise StudyError(f"{len(problems)} of {len(entries)} cases are invalid:\n" + "\n".join(shown) + more)

    superpose = _table(data, "superpose")
    if superpose:
        missing = [r for r in _SUPERPOSE_ROLES if r not in superpose]
        extra = [r for r in superpose if r not in _SUPERPOSE_ROLES]
        if missing or extra or kind != "cases":
            raise StudyError("[superpose] needs a [[cases]] study and exactly the keys mean, asperity,"
                             " particle, each the label of a case"
                             + (f" (missing: {', '.join(missing)})" if missing else "")
                             + (f" (unknown: {', '.join(extra)})" if extra else ""))
        labels = {c.label for c in cases}
        for role, label in superpose.items():
            if label not in labels:
                raise StudyError(f"superpose.{role} = {label!r} is not the label of a case"
                                 f" (labels: {', '.join(sorted(lb for lb in labels if lb))})")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise StudyError("description must be a string")
    return Study(name=name, kind=kind, base_toml=base_toml, set=common, grid=grid, cases=cases,
                 description=description, superpose=dict(superpose), source=source)


def _table(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, Mapping):
        raise StudyError(f"[{name}] must be a table of dotted config keys (got {value!r})")
    return flatten_keys(value)


# --- one case (runs on a worker) ---------------------------------------------------


def run_case(config: Config, case_dir: Path, checkpoint: Path | None = None) -> dict:
    """The default task: simulate one case and write its run directory.

    A run interrupted by Ctrl-C (simulate turns that into a status) is an error here,
    so that it is never published as a finished case. With ``checkpoint`` (a file) the
    run saves its state there as it goes and, when it finds one from an attempt that
    was killed or interrupted, resumes from it (a checkpoint of another config or
    version is ignored); the finished case takes the checkpoint into its directory.
    """
    from .checkpoint import CHECKPOINT_FILE, load_checkpoint
    from .simulate import simulate
    from .store import summary_dict, write_result

    ck = None
    if checkpoint is not None and Path(checkpoint).is_file():
        try:
            ck = load_checkpoint(checkpoint)
            ck.check(config)
        except ConfigError:
            ck = None
    result = simulate(config, progress=False, threads=1, checkpoint=checkpoint, resume=ck)
    if result.status.startswith("interrupted"):
        raise KeyboardInterrupt(result.status)
    write_result(result, case_dir)
    if checkpoint is not None and Path(checkpoint).is_file():
        os.replace(checkpoint, Path(case_dir) / CHECKPOINT_FILE)
    return summary_dict(result)


def is_finished(case_dir: Path) -> bool:
    """A case directory counts as finished only with its ``done`` marker."""
    return (case_dir / DONE_FILE).is_file()


def _execute(runner: Callable[[Config, Path], dict], config_toml: str, out_dir: str, key: str) -> dict:
    """Task body: run into ``.partial/``, write ``done`` last, rename into place."""
    out = Path(out_dir)
    final = out / key
    if is_finished(final):
        return {"key": key, "state": "skipped"}
    tmp = out / PARTIAL_DIR / f"{key}.{uuid.uuid4().hex[:8]}"
    tmp.mkdir(parents=True)
    t0 = time.perf_counter()
    try:
        config = Config.from_toml(config_toml)
        if runner is run_case:  # a killed attempt left its state here: the next one resumes
            (out / CHECKPOINT_DIR).mkdir(exist_ok=True)
            summary = run_case(config, tmp, checkpoint=out / CHECKPOINT_DIR / f"{key}.npz")
        else:
            summary = runner(config, tmp)
        (tmp / CASE_CONFIG_FILE).write_text(config_toml, encoding="utf-8")
        marker = {"key": key, "summary": summary, "host": os.uname().nodename, "pid": os.getpid(),
                  "task_seconds": time.perf_counter() - t0}
        (tmp / DONE_FILE).write_text(json.dumps(marker, indent=2) + "\n")
        _publish(tmp, final)
        return {"key": key, "state": "done", "summary": summary}
    except BaseException as exc:
        reason = f"{type(exc).__name__}: {exc}"
        record_failure(final, reason, traceback.format_exc())
        shutil.rmtree(tmp, ignore_errors=True)
        if not isinstance(exc, Exception):
            raise
        return {"key": key, "state": "failed", "reason": reason}


def _publish(tmp: Path, final: Path) -> None:
    """Move a finished case into place; an earlier failure record is replaced."""
    if is_finished(final):  # another attempt finished first: keep it
        shutil.rmtree(tmp, ignore_errors=True)
        return
    if final.exists():
        trash = final.parent / PARTIAL_DIR / f"{final.name}.old.{uuid.uuid4().hex[:8]}"
        os.replace(final, trash)
        shutil.rmtree(trash, ignore_errors=True)
    os.replace(tmp, final)


def record_failure(case_dir: Path, reason: str, details: str = "") -> None:
    """Write ``failed.json`` (the case stays unfinished and is retried by a rerun)."""
    if is_finished(case_dir):
        return
    case_dir.mkdir(parents=True, exist_ok=True)
    record = {"reason": reason, "details": details, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    (case_dir / FAILED_FILE).write_text(json.dumps(record, indent=2) + "\n")


# --- the whole study (client side) -------------------------------------------------


@dataclass
class StudyReport:
    """What :func:`run_study` did."""

    out: Path
    n_cases: int  # distinct configs (cases with the same resolved config run once)
    done: list[str] = field(default_factory=list)  # computed now
    skipped: list[str] = field(default_factory=list)  # finished before
    failed: dict[str, str] = field(default_factory=dict)  # key -> reason
    not_run: list[str] = field(default_factory=list)
    interrupted: bool = False
    wall_seconds: float = 0.0
    study_nc: Path | None = None
    superpose_nc: Path | None = None
    superpose_error: str = ""  # why the [superpose] prediction could not be made

    @property
    def complete(self) -> bool:
        return not (self.failed or self.not_run or self.interrupted)


def prepare_dir(study: Study, out: Path) -> None:
    """Write the self-contained study copy and the manifest."""
    out.mkdir(parents=True, exist_ok=True)
    (out / STUDY_FILE).write_text(study.to_toml(), encoding="utf-8")
    if study.base_toml:
        (out / BASE_FILE).write_text(study.base_toml, encoding="utf-8")
    manifest = {
        "study": study.name,
        "source": str(study.source) if study.source else None,
        "kind": study.kind,
        "keys": study.keys,
        "cases": [{"index": c.index, "label": c.label, "params": c.params, "dir": c.key}
                  for c in study.cases],
    }
    (out / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2, default=str) + "\n")


def run_study(study: Study, out_dir: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, client=None, progress: bool = True,
              runner: Callable[[Config, Path], dict] | None = None) -> StudyReport:
    """Run every unfinished case of ``study`` into ``out_dir`` and write ``study.nc``.

    The task engine is, in this order of precedence: ``client`` (a
    ``distributed.Client``, left open), ``scheduler`` (address of a running scheduler,
    e.g. a dask-jobqueue cluster's), or a ``LocalCluster`` with ``workers`` processes
    of one thread each (default: the number of CPUs), closed at the end. With a remote
    scheduler, ``out_dir`` must be on a filesystem the workers share.

    ``runner(config, case_dir) -> summary`` is the per-case function (default
    :func:`run_case`); it is shipped to the workers, so it must be picklable.
    Ctrl-C stops the sweep: finished cases stay, ``study.nc`` is written with what
    exists, and the report says ``interrupted``.
    """
    t0 = time.perf_counter()
    out = Path(out_dir).resolve()
    prepare_dir(study, out)
    runner = runner or run_case
    unique: dict[str, Case] = {}
    for c in study.cases:
        unique.setdefault(c.key, c)
    report = StudyReport(out=out, n_cases=len(unique))
    todo = []
    for key, c in unique.items():
        (report.skipped if is_finished(out / key) else todo).append(key)

    bar = None
    if todo:
        from distributed import as_completed

        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(unique), initial=len(report.skipped), unit="case", desc=study.name)
        own = None
        pending: set[str] = set(todo)
        futures: dict = {}
        try:
            if client is None:
                own = client = _make_client(workers, scheduler)
            token = uuid.uuid4().hex[:6]
            futures = {
                client.submit(_execute, runner, unique[k].config.to_toml(), str(out), k,
                              key=f"tribocell-case-{k}-{token}", pure=False): k
                for k in todo
            }
            for fut in as_completed(futures):
                key = futures[fut]
                pending.discard(key)
                if fut.status == "finished":
                    res = fut.result()
                    if res["state"] == "failed":
                        report.failed[key] = res["reason"]
                    else:
                        report.done.append(key)
                else:  # the task itself never reported: its worker died, or it was cancelled
                    exc = fut.exception() if fut.status == "error" else None
                    reason = f"{type(exc).__name__}: {exc}" if exc is not None else f"task {fut.status}"
                    report.failed[key] = reason
                    record_failure(out / key, reason)
                if bar is not None:
                    bar.update(1)
                    if report.failed:
                        bar.set_postfix(failed=len(report.failed))
        except KeyboardInterrupt:
            report.interrupted = True
            if client is not None:
                with contextlib.suppress(Exception):  # the sweep is stopping anyway
                    client.cancel(list(futures))
        finally:
            if bar is not None:
                bar.close()
            if own is not None:
                try:
                    _close(own)
                except KeyboardInterrupt:  # a second Ctrl-C while the workers shut down:
                    report.interrupted = True  # study.nc is still written from what exists
        report.not_run = sorted(k for k in pending if not is_finished(out / k))
        if report.interrupted:  # the workers' own records then only say their connection went
            for k in report.not_run:
                if (out / k / FAILED_FILE).is_file():
                    record_failure(out / k, "interrupted by the user (Ctrl-C) before it finished")
        # a case that finished although its future was cancelled still counts
        report.done += [k for k in pending if is_finished(out / k)]
    shutil.rmtree(out / PARTIAL_DIR, ignore_errors=True)

    ds = combine(study, out)
    report.study_nc = out / STUDY_NC
    _write_nc(ds, report.study_nc)
    if study.superpose:
        try:
            sp = superpose_from_study(study, out)
        except (ValueError, KeyError) as exc:  # e.g. a steady window shorter than a period
            sp, report.superpose_error = None, str(exc)
        if sp is not None:
            report.superpose_nc = out / SUPERPOSE_NC
            _write_nc(sp, report.superpose_nc)
        elif not report.superpose_error:
            report.superpose_error = "not all three [superpose] cases are finished"
    report.wall_seconds = time.perf_counter() - t0
    return report


def _make_client(workers: int | None, scheduler: str | None):
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler)
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
    client = Client(cluster)
    client._tribocell_cluster = cluster
    return client


def _close(client) -> None:
    cluster = getattr(client, "_tribocell_cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()


def _write_nc(ds, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    ds.to_netcdf(tmp, engine="h5netcdf")
    os.replace(tmp, path)


# --- combining ---------------------------------------------------------------------


def _config_value(config: Config, key: str) -> Any:
    node: Any = config.model_dump(mode="json")
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _coordinate(values: list[Any]) -> np.ndarray:
    """Numbers → float, booleans → bool, anything else → its JSON text."""
    if all(isinstance(v, bool) for v in values):
        return np.array(values, dtype=bool)
    if all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in values):
        return np.array([math.nan if v is None else float(v) for v in values])
    return np.array([v if isinstance(v, str) else json.dumps(v) for v in values], dtype=str)


def read_case(case_dir: Path) -> dict:
    """The per-case record that goes into ``study.nc``."""
    rec = {"status": "not run", "afc": math.nan, "p2p": math.nan, "n_steps": 0, "regularized_steps": 0,
           "afc_drift": math.nan, "p2p_drift": math.nan, "drifting": False, "cavity_closed": False,
           "wall_seconds": math.nan, "converged": False, "finished": False, "signals": None}
    if is_finished(case_dir):
        from .store import SUMMARY_FILE, read_result

        s = json.loads((case_dir / SUMMARY_FILE).read_text())
        ds = read_result(case_dir)
        nan = lambda x: math.nan if x is None else float(x)
        rec.update(status=s["status"], afc=nan(s["afc"]), p2p=nan(s["p2p"]), n_steps=int(s["n_steps"]),
                   wall_seconds=float(s["wall_seconds"]), converged=bool(s["converged"]), finished=True,
                   signals={n: ds[n].values for n in ("t_over_T", "mfc", "sliding", "steady")},
                   regularized_steps=int(ds["regularized"].values.sum()) if "regularized" in ds else 0,
                   afc_drift=nan(s.get("afc_drift")), p2p_drift=nan(s.get("p2p_drift")),
                   drifting=bool(s.get("drifting", False)), cavity_closed=bool(s.get("cavity_closed")))
    elif (case_dir / FAILED_FILE).is_file():
        reason = json.loads((case_dir / FAILED_FILE).read_text()).get("reason", "?")
        rec["status"] = f"failed: {reason}"
    return rec


def combine(study: Study, out_dir: str | Path):
    """The study's cases as one xarray Dataset (the content of ``study.nc``).

    Grid studies: one dimension per grid key (coordinates = the grid values, in the
    file's order). ``[[cases]]`` and single studies: one ``case`` dimension, with each
    swept key as a coordinate along it (its resolved value where a case does not set
    it) and ``label``. Per case: ``afc``, ``p2p``, ``status``, ``converged``,
    ``finished``, ``n_steps``, ``regularized_steps``, ``afc_drift``, ``p2p_drift``,
    ``drifting``, ``wall_seconds``, ``case_dir``; per
    case and step:
    ``t_over_T``, ``mfc`` (NaN-padded), ``sliding``, ``steady`` (False-padded).
    """
    import xarray as xr

    from . import __version__
    from .units import UNIT_SYSTEM

    out = Path(out_dir)
    records = [read_case(out / c.key) for c in study.cases]
    n_step = max([r["n_steps"] for r in records if r["signals"] is not None] + [0])
    if study.kind == "grid":
        dims = list(study.grid)
        shape = tuple(len(v) for v in study.grid.values())
        coords = {k: (k, _coordinate(list(v)), _key_attrs(k)) for k, v in study.grid.items()}
    else:
        dims, shape = ["case"], (len(study.cases),)
        coords = {"case": ("case", np.arange(len(study.cases)))}
        for k in study.keys:
            values = [c.params[k] if k in c.params else _config_value(c.config, k) for c in study.cases]
            coords[k] = ("case", _coordinate(values), _key_attrs(k))
        coords["label"] = ("case", np.array([c.label for c in study.cases], dtype=str))

    def per_case(name, dtype):
        return np.array([r[name] for r in records], dtype=dtype).reshape(shape)

    signals = {"t_over_T": np.full((len(records), n_step), np.nan),
               "mfc": np.full((len(records), n_step), np.nan),
               "sliding": np.zeros((len(records), n_step), bool),
               "steady": np.zeros((len(records), n_step), bool)}
    for i, r in enumerate(records):
        if r["signals"] is not None:
            for name, arr in signals.items():
                values = r["signals"][name]
                arr[i, : len(values)] = values
    sdims = (*dims, "step")
    data_vars = {
        "afc": (dims, per_case("afc", float), {"long_name": "AFC, mean MFC over the steady window", "units": "1"}),
        "p2p": (dims, per_case("p2p", float), {"long_name": "P2P-MFC over the steady window", "units": "1"}),
        "status": (dims, per_case("status", str), {"long_name": "run status, 'failed: …' or 'not run'"}),
        "converged": (dims, per_case("converged", bool)),
        "finished": (dims, per_case("finished", bool), {"long_name": "case directory finished"}),
        "n_steps": (dims, per_case("n_steps", np.int64)),
        "regularized_steps": (dims, per_case("regularized_steps", np.int64),
                              {"long_name": "steps solved with inertia regularization"}),
        "afc_drift": (dims, per_case("afc_drift", float),
                      {"long_name": "AFC of the last whole pass minus the one before", "units": "1"}),
        "p2p_drift": (dims, per_case("p2p_drift", float),
                      {"long_name": "P2P-MFC of the last whole pass minus the one before", "units": "1"}),
        "drifting": (dims, per_case("drifting", bool),
                     {"long_name": "the signal still drifts between its last two passes"}),
        "cavity_closed": (dims, per_case("cavity_closed", bool),
                          {"long_name": "a soft particle's cavity walls closer than the master's smallest "
                                        "element in the last state (summary.json cavity_gap)"}),
        "wall_seconds": (dims, per_case("wall_seconds", float), {"units": "s"}),
        "case_dir": (dims, np.array([c.key for c in study.cases], dtype=str).reshape(shape)),
        "t_over_T": (sdims, signals["t_over_T"].reshape(*shape, n_step), {"units": "1", "long_name": "t/T"}),
        "mfc": (sdims, signals["mfc"].reshape(*shape, n_step), {"units": "1", "long_name": "MFC"}),
        "sliding": (sdims, signals["sliding"].reshape(*shape, n_step)),
        "steady": (sdims, signals["steady"].reshape(*shape, n_step)),
    }
    attrs = {"study": study.name, "kind": study.kind, "swept_keys": json.dumps(study.keys),
             "study_toml": study.to_toml(), "base_config": study.base_toml, "description": study.description,
             "units": UNIT_SYSTEM, "tribocell_version": __version__}
    return xr.Dataset(data_vars, coords=coords, attrs=attrs)


def _key_attrs(key: str) -> dict:
    name, units = KEY_INFO.get(key, (key, ""))
    return {"long_name": name, "units": units, "config_key": key}


# --- superposition (SPEC §5 item 5) ------------------------------------------------


def superpose_runs(mean_dir: str | Path, asperity_dir: str | Path, particle_dir: str | Path,
                   alphas=None, n_phase: int = 200, direction: int | None = None):
    """The superposition prediction from three run directories, as a Dataset.

    ``mean_dir``: the unilateral homogeneous cell (its AFC is f̄); ``asperity_dir``: the
    bilateral cell without particle; ``particle_dir``: the unilateral cell with the
    particle at α = 0. ``alphas`` default to 37 points on [−1, 1]. Variables:
    ``mfc_pred(alpha, phase)`` over one period, ``p2p_pred(alpha)``, ``afc_pred(alpha)``.
    See :func:`tribocell.signal.superpose` for the shift convention.
    """
    import xarray as xr

    from .signal import periodic_part, superpose, superpose_p2p
    from .store import read_result

    runs = {}
    for role, d in (("mean", mean_dir), ("asperity", asperity_dir), ("particle", particle_dir)):
        ds = read_result(d)
        runs[role] = ds
    if direction is None:
        cfg = tomllib.loads(runs["particle"].attrs.get("config", ""))
        direction = int(cfg.get("loading", {}).get("direction", 1))
    f_bar = float(runs["mean"].attrs["afc"])
    parts = {}
    for role in ("asperity", "particle"):
        ds = runs[role]
        steady = ds["steady"].values.astype(bool)
        parts[role] = periodic_part(ds["t_over_T"].values[steady], ds["mfc"].values[steady])
    alphas = np.linspace(-1.0, 1.0, 37) if alphas is None else np.asarray(alphas, float)
    phase = np.arange(n_phase) / n_phase
    pred = np.array([superpose(f_bar, parts["asperity"], parts["particle"], a, phase, direction)
                     for a in alphas])
    p2p = superpose_p2p(parts["asperity"], parts["particle"], alphas, direction)
    return xr.Dataset(
        {"mfc_pred": (("alpha", "phase"), pred, {"long_name": "predicted MFC", "units": "1"}),
         "p2p_pred": ("alpha", p2p, {"long_name": "predicted P2P-MFC", "units": "1"}),
         "afc_pred": ("alpha", np.full(alphas.shape, f_bar), {"long_name": "predicted AFC (f̄)", "units": "1"})},
        coords={"alpha": ("alpha", alphas, _key_attrs("master.particle.alpha")),
                "phase": ("phase", phase, {"long_name": "t/T mod 1", "units": "1"})},
        attrs={"f_bar": f_bar, "direction": direction, "mean_dir": str(mean_dir),
               "asperity_dir": str(asperity_dir), "particle_dir": str(particle_dir),
               "shift_convention": "f_pred(t) = f_bar + f_asp(t) + f_par(t + direction*alpha*T/2)"})


def superpose_from_study(study: Study, out_dir: str | Path, alphas=None):
    """The prediction of a study with a ``[superpose]`` table, or None if a role is unfinished."""
    out = Path(out_dir)
    by_label = {c.label: out / c.key for c in study.cases if c.label}
    dirs = [by_label[study.superpose[r]] for r in _SUPERPOSE_ROLES]
    if not all(is_finished(d) for d in dirs):
        return None
    return superpose_runs(*dirs, alphas=alphas)

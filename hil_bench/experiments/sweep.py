"""Sweeps: a grid of scenario overrides, run as independent lock-step jobs, then classified.

**Grid.** Each ``--grid`` names one scenario key (any key a ``--set`` accepts) and
its values:

- ``KEY=START:STOP:N[:lin|log10]``: N values from START to STOP inclusive, evenly
  spaced (``lin``, the default) or evenly spaced in log10 (``log10``, START and
  STOP > 0);
- ``KEY=START:STOP:lin|log10``: the same with N = ``DEFAULT_POINTS`` (5);
- ``KEY=A,B,C``: a list of YAML values (``controller.kind=hybrid,conventional``);
- ``KEY=A``: one value.

Numbers are written into the override with 6 significant digits, so the text of
every override (and therefore the run) is the same on every worker. The grid is
the Cartesian product of the axes, in C order: the first ``--grid`` varies
slowest; a point's ``index`` is its position in that order. Every point is
validated like a scenario file before anything runs.

**Execution** (``execute``). Points are independent jobs (``JobSpec``) that carry
the scenario's *text*, not its path, so a worker needs only the installed
package, not the caller's file system. Three ways to run them, all giving the
same records: serially in this process; on local processes
(``concurrent.futures.ProcessPoolExecutor``, its workers forked from the sweep's
own process or from a fork server preloaded with this module,
``hil_bench.experiments.pool``; each worker loads the scenario itself); or on a Dask
cluster (``dask.distributed.Client``).
Lock-step runs are bit-for-bit repeatable, and a record holds only what the run
determines (no wall-clock times), so records can be compared for equality; the
``trace_sha256`` of a record hashes the whole trace except its timing columns.

**Stability verdict** (``classify``), on the torque-controlled DoF, in this
order:

1. ``fault``: the DSP reported a fault (e.g. ``over_torque`` from a growing
   oscillation); ``error``: the run aborted for any other reason (a bench
   problem, not a stability verdict);
2. ``contact_lost``: the controller detected contact loss (``report.switch``);
3. ``no_contact``: it never switched to torque control;
4. ``oscillating``: in the analysis window (the last half of the span from
   switch + ``host.torque_window_after_switch_s`` to the end of the run) the
   torque error ``e = T_target − T_ext``, after removing its least-squares
   straight line (a slow convergence is not an oscillation), swings from above
   ``+h`` to below ``−h`` or back at least ``MIN_ALTERNATIONS`` (4) times, i.e.
   two full periods; ``h = band_pct/100 · |T_target|`` (5 % → 15 N·mm at
   300 N·mm, the settling band of the switch checks, ≈15σ of the sensor noise);
5. ``stable`` otherwise. ``settled`` additionally says whether the window's mean
   error is within ``±h``.

``undetermined`` is given when the window is shorter than ``MIN_WINDOW_CYCLES``.
``UNSTABLE`` is ``{oscillating, contact_lost, fault}``.

**Stability map** (``stability_analysis``). For a K_e × K_fi grid
(``plant.plate.stiffness_nmm_per_deg`` × ``controller.gains.kfi_per_sample``) the
paper's sufficient condition ``0 < K_fi < 2/(K_e τ)`` predicts a cell stable. The
paper gives τ no value and no unit; with the bench's units (K_fi per 1 kHz
sample, dimensionless; K_e in N·mm/deg) τ is in deg/(N·mm). Unless a τ is given,
it is **fitted from the runs**: the prediction depends on the product
``K_e·K_fi`` only, so τ = 2/c for the threshold c on that product that agrees
with the most verdicts (c at the geometric middle of the best interval). The
report gives the fraction of cells where prediction and verdict agree, the same
for the best K_e-independent threshold on K_fi alone (whether the paper's 1/K_e
shape explains anything), and, per K_e, the bench's boundary next to the
predicted one. Note the schema caps ``kfi_per_sample`` at 1.0.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import importlib
import itertools
import json
import math
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import yaml

from hil_bench.bus.isolation import children_shielded, die_with_parent
from hil_bench.core import ctrl_c
from hil_bench.core.yamlsource import YamlSourceError, load_value
from hil_bench.experiments.pool import pool_context
from hil_bench.output.sections import FaultSeen, SwitchSummary
from hil_bench.output.trace import COL, COLUMNS, RerunTrace, TraceBuffer
from hil_bench.run.runner import RunOptions, RunResult, SetupError, run_scenario
from hil_bench.scenario.schema import KE_KEY as KE_KEY  # re-exported: the sweep's keys
from hil_bench.scenario.schema import KFI_KEY as KFI_KEY
from hil_bench.scenario.schema import Scenario, ScenarioError, load_scenario_text

Array = npt.NDArray[np.float64]

DEFAULT_POINTS = 5
SIGNIFICANT_DIGITS = 6
MIN_ALTERNATIONS = 4
MIN_WINDOW_CYCLES = 50
DEFAULT_BAND_PCT = 5.0
UNSTABLE = frozenset({"oscillating", "contact_lost", "fault"})
VERDICTS = ("stable", "oscillating", "contact_lost", "fault", "no_contact", "undetermined", "error")
#: Trace columns left out of ``trace_sha256``: wall-clock measurements, not results.
TIMING_COLUMNS = ("lateness_us", "ctrl_us", "loop_us")
_HASHED = [COL[c] for c in COLUMNS if c not in TIMING_COLUMNS]


class GridError(ValueError):
    """A malformed ``--grid`` (the message names the argument)."""


# -- grid ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One swept key and its values (as typed values and as override text)."""

    key: str
    values: tuple[Any, ...]
    texts: tuple[str, ...]
    spacing: str  # "lin", "log10" or "list"

    def as_dict(self) -> dict[str, Any]:
        return {"key": self.key, "values": list(self.values), "spacing": self.spacing}


@dataclass(frozen=True)
class Point:
    index: int
    coords: tuple[int, ...]
    values: dict[str, Any]
    overrides: tuple[str, ...]


def format_number(x: float) -> str:
    """6 significant digits; integers without a decimal point."""
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.{SIGNIFICANT_DIGITS}g}"


def _number(text: str, what: str, arg: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise GridError(f"--grid {arg}: {what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise GridError(f"--grid {arg}: {what} {text!r} is not finite")
    return v


def parse_axis(arg: str) -> Axis:
    """Parse one ``--grid KEY=...`` argument (see the module doc for the forms)."""
    if "=" not in arg:
        raise GridError(f"--grid {arg!r}: expected KEY=START:STOP:N[:lin|log10] or KEY=A,B,...")
    key, spec = (s.strip() for s in arg.split("=", 1))
    if not key or any(not p for p in key.split(".")):
        raise GridError(f"--grid {arg!r}: empty key")
    if not spec:
        raise GridError(f"--grid {arg!r}: no values")
    if ":" in spec:
        parts = [p.strip() for p in spec.split(":")]
        spacing = "lin"
        if parts[-1] in ("lin", "log10"):
            spacing = parts.pop()
        elif parts[-1].isalpha():
            raise GridError(f"--grid {arg}: unknown spacing {parts[-1]!r} (use lin or log10)")
        if len(parts) == 2:
            parts.append(str(DEFAULT_POINTS))
        if len(parts) != 3:
            raise GridError(f"--grid {arg}: expected START:STOP:N[:lin|log10]")
        start = _number(parts[0], "START", arg)
        stop = _number(parts[1], "STOP", arg)
        try:
            n = int(parts[2])
        except ValueError:
            raise GridError(f"--grid {arg}: N {parts[2]!r} is not an integer") from None
        if not 1 <= n <= 10_000:
            raise GridError(f"--grid {arg}: N must be between 1 and 10000, not {n}")
        if spacing == "log10":
            if start <= 0 or stop <= 0:
                raise GridError(f"--grid {arg}: log10 spacing needs START and STOP > 0")
            raw = np.logspace(math.log10(start), math.log10(stop), n) if n > 1 else [start]
        else:
            raw = np.linspace(start, stop, n) if n > 1 else [start]
        texts = tuple(dict.fromkeys(format_number(float(v)) for v in raw))
        if len(texts) < n:
            raise GridError(
                f"--grid {arg}: values repeat at {SIGNIFICANT_DIGITS} significant "
                "digits; use fewer points or a wider range"
            )
        values = tuple(yaml.safe_load(t) for t in texts)
        return Axis(key, values, texts, spacing)
    texts = tuple(t.strip() for t in spec.split(","))
    if any(not t for t in texts):
        raise GridError(f"--grid {arg}: empty value in the list")
    if len(set(texts)) < len(texts):
        raise GridError(f"--grid {arg}: a value appears twice")
    try:
        values = tuple(load_value(t, f"--grid {key}") for t in texts)
    except YamlSourceError as exc:
        raise GridError(str(exc)) from None
    return Axis(key, values, texts, "list")


def parse_grid(args: Sequence[str]) -> list[Axis]:
    axes = [parse_axis(a) for a in args]
    if not axes:
        raise GridError("no --grid given")
    keys = [a.key for a in axes]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise GridError(f"--grid: key given twice: {', '.join(dup)}")
    return axes


def grid_points(axes: Sequence[Axis]) -> list[Point]:
    """The Cartesian product in C order (first axis slowest)."""
    points = []
    for i, coords in enumerate(itertools.product(*(range(len(a.values)) for a in axes))):
        values = {a.key: a.values[c] for a, c in zip(axes, coords, strict=True)}
        ov = tuple(f"{a.key}={a.texts[c]}" for a, c in zip(axes, coords, strict=True))
        points.append(Point(i, tuple(coords), values, ov))
    return points


# -- jobs ------------------------------------------------------------------------------


@dataclass(frozen=True)
class JobSpec:
    """One run: the scenario text and the overrides to apply (picklable, JSON-friendly)."""

    index: int
    scenario_text: str
    source: str
    overrides: tuple[str, ...]
    label: str = ""
    values: dict[str, Any] = field(default_factory=dict)
    band_pct: float = DEFAULT_BAND_PCT

    def load(self) -> Scenario:
        return load_scenario_text(self.scenario_text, self.source, self.overrides)


def trace_sha256(buf: TraceBuffer) -> str:
    """SHA-256 of the trace rows, without the wall-clock timing columns."""
    block = np.ascontiguousarray(buf.data[: buf.rows][:, _HASHED])
    return hashlib.sha256(block.tobytes()).hexdigest()


def _finite(value: Any) -> Any:
    """Floats rounded to 9 significant digits; NaN and infinity as None (JSON has neither)."""
    if isinstance(value, float | np.floating):
        v = float(value)
        return float(f"{v:.9g}") if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


class Outcome(Protocol):
    """What ``classify`` reads of a run's ``Report``."""

    @property
    def faults(self) -> list[FaultSeen]: ...
    @property
    def aborted(self) -> bool: ...
    @property
    def switch(self) -> SwitchSummary: ...


def _first_switch(report: Outcome, dof: str) -> float | None:
    for e in report.switch.events:
        if e.to_mode == "torque" and e.dof == dof:
            return float(e.t_s)
    return None


def classify(
    buf: TraceBuffer,
    report: Outcome,
    *,
    target_nmm: float,
    torque_dof: str,
    band_pct: float,
    settle_window_s: float,
    period_s: float,
) -> dict[str, Any]:
    """The stability verdict of one run and the oscillation measures behind it (module doc)."""
    out: dict[str, Any] = {
        "verdict": "stable",
        "settled": None,
        "window_s": None,
        "alternations": None,
        "p2p_nmm": None,
        "rms_nmm": None,
        "mean_error_nmm": None,
        "band_nmm": None,
    }
    if report.faults:
        out["verdict"] = "fault"
        return out
    if report.aborted:
        out["verdict"] = "error"
        return out
    if report.switch.contact_lost:
        out["verdict"] = "contact_lost"
        return out
    t_sw = _first_switch(report, torque_dof)
    if t_sw is None:
        out["verdict"] = "no_contact"
        return out
    t = buf.column("t_s")
    k0 = int(np.searchsorted(t, t_sw - 0.5 * period_s))
    start = k0 + round(settle_window_s / period_s)
    end = buf.rows
    if end - start >= 2 * MIN_WINDOW_CYCLES:
        start += (end - start) // 2
    if end - start < MIN_WINDOW_CYCLES:
        out["verdict"] = "undetermined"
        return out
    col = "text2_nmm" if torque_dof == "flexion" else "text1_nmm"
    e = target_nmm - buf.column(col)[start:end]
    e = np.where(np.isnan(e), 0.0, e)
    x = np.arange(e.size, dtype=np.float64)
    slope, intercept = np.polyfit(x, e, 1)
    r = e - (slope * x + intercept)
    h = abs(target_nmm) * band_pct / 100.0
    s = np.where(r > h, 1, np.where(r < -h, -1, 0))
    s = s[s != 0]
    alternations = int(np.count_nonzero(np.diff(s))) if s.size > 1 else 0
    mean_e = float(np.mean(e))
    out.update(
        verdict="oscillating" if alternations >= MIN_ALTERNATIONS else "stable",
        settled=abs(mean_e) <= h,
        window_s=[float(t[start]), float(t[end - 1])],
        alternations=alternations,
        p2p_nmm=float(np.ptp(r)),
        rms_nmm=float(np.sqrt(np.mean(r * r))),
        mean_error_nmm=mean_e,
        band_nmm=h,
    )
    return out


def record_of(spec: JobSpec, sc: Scenario, result: RunResult) -> dict[str, Any]:
    """What a run determines, as JSON-friendly data (no wall-clock times)."""
    rep = result.report
    contact = sc.controller.contact
    stability = classify(
        result.trace,
        rep,
        target_nmm=contact.target_nmm,
        torque_dof=contact.torque_dof,
        band_pct=spec.band_pct,
        settle_window_s=sc.host.torque_window_after_switch_s,
        period_s=sc.period_us * 1e-6,
    )
    sw = rep.switch
    record: dict[str, Any] = _finite(
        {
            "index": spec.index,
            "label": spec.label,
            "values": spec.values,
            "overrides": list(spec.overrides),
            "verdict": stability.pop("verdict"),
            "stability": stability,
            "metrics": rep.metrics,
            "switch": {
                "count": sw.count,
                "t_s": _first_switch(rep, contact.torque_dof),
                "max_jump_nmm": sw.max_jump_nmm,
                "overshoot_pct": sw.overshoot_pct,
                "settling_time_s": sw.settling_time_s,
                "contact_lost": sw.contact_lost,
                "contact_loss_t_s": (
                    sw.contact_loss_events[0].t_s if sw.contact_loss_events else None
                ),
            },
            "passed": rep.passed,
            "aborted": rep.aborted,
            "abort_reason": rep.abort_reason,
            "faults": [f.name for f in rep.faults],
            "seed": sc.seed,
            "cycles": result.trace.rows,
            "trace_sha256": trace_sha256(result.trace),
        }
    )
    return record


def error_record(spec: JobSpec, message: str) -> dict[str, Any]:
    return {
        "index": spec.index,
        "label": spec.label,
        "values": spec.values,
        "overrides": list(spec.overrides),
        "verdict": "error",
        "error": message,
    }


def run_one(
    spec: JobSpec, *, trace: RerunTrace | None = None, root: str = ""
) -> tuple[dict[str, Any], RunResult | None]:
    """Run one job in this process; with ``trace``, into a shared recording under ``root``."""
    try:
        sc = spec.load()
    except ScenarioError as exc:
        return error_record(spec, str(exc)), None
    opts = RunOptions(recording=False, handle_sigint=False, trace=trace, root=root)
    try:
        result = run_scenario(sc, opts)
    except SetupError as exc:
        return error_record(spec, f"cannot run: {exc}"), None
    return record_of(spec, sc, result), result


def run_job(spec: JobSpec) -> dict[str, Any]:
    """The worker's entry point (local process or Dask): one run, one record."""
    try:
        return run_one(spec)[0]
    except Exception as exc:  # one broken run must not take the sweep down
        return error_record(spec, f"{type(exc).__name__}: {exc}")


# -- execution -------------------------------------------------------------------------


class ExecutorError(RuntimeError):
    """The executor cannot start (e.g. Dask is not installed or not reachable)."""


def _worker_init() -> None:
    """Worker processes leave Ctrl-C to the parent, which keeps what has finished, and
    end with it if it dies."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent()


def default_workers() -> int:
    return os.cpu_count() or 1


def _dask() -> Any:
    try:
        return importlib.import_module("dask.distributed")
    except ImportError:
        raise ExecutorError(
            "--dask needs the optional extra: pip install 'hil-bench[dask]'"
        ) from None


def execute(
    specs: Sequence[JobSpec],
    *,
    workers: int | None = None,
    dask: str | None = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    fork: bool = False,
) -> list[dict[str, Any]]:
    """Run ``specs``; ``on_result`` sees each record as it finishes; returns them by index.

    ``dask``: a scheduler address, or ``"local"`` for a ``LocalCluster`` of two
    worker processes on loopback. Otherwise ``workers`` local processes (default:
    the number of cores); 1 (or a single job) runs serially in this process.
    ``fork``: nothing in this process (a recording, a bus) keeps its copies from being
    the workers (``pool_context``). On ``KeyboardInterrupt`` pending jobs are cancelled
    and the interrupt is re-raised; the records already passed to ``on_result`` are the
    ones kept.
    """
    records: list[dict[str, Any]] = []

    def take(rec: dict[str, Any]) -> None:
        records.append(rec)
        if on_result is not None:
            on_result(rec)
        ctrl_c.stop_if_came()  # a Ctrl-C whose interrupt was lost on its way stops here

    if dask is not None:
        for rec in _execute_dask(specs, dask):
            take(rec)
    else:
        n = workers if workers is not None else default_workers()
        if n < 1:
            raise ExecutorError(f"--workers must be at least 1, not {n}")
        if n == 1 or len(specs) <= 1:
            for spec in specs:
                take(run_job(spec))
        else:
            for rec in _execute_processes(specs, min(n, len(specs)), fork=fork):
                take(rec)
    ctrl_c.stop_if_came()  # lost after the last result: still an interrupted sweep
    return sorted(records, key=lambda r: int(r["index"]))


def _stop_workers(pool: cf.ProcessPoolExecutor) -> None:
    """On an interrupt: drop what is pending and end the running jobs now.

    Their runs are lock-step on private virtual buses, so ending them is safe; waiting
    for them would leave a second Ctrl-C to land in the interpreter's exit.
    """
    procs = list((getattr(pool, "_processes", None) or {}).values())  # CPython's workers
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join()


def _execute_processes(
    specs: Sequence[JobSpec], workers: int, *, fork: bool = False
) -> Iterator[dict[str, Any]]:
    """Run ``specs`` on a pool of ``workers`` processes (from ``pool_context``).

    A terminal's Ctrl-C reaches the whole process group. The fork server (an interpreter
    this process execs) and the workers forked from it or from this process (``fork``)
    are started with SIGINT blocked
    (``children_shielded``): none of them can die of it, or print a traceback, while it
    starts. This process handles the Ctrl-C (in its main thread, wherever it lands) and
    stops the pool.
    """
    pool: cf.ProcessPoolExecutor | None = None
    ctx = pool_context(fork=fork)
    try:
        # forked workers need no resource tracker (their locks are unlinked at once), and
        # without one the command may end with ``os._exit`` (``hil_bench.cli.entry``)
        with children_shielded(tracker=ctx.get_start_method() != "fork"):
            pool = cf.ProcessPoolExecutor(
                max_workers=workers, mp_context=ctx, initializer=_worker_init
            )
            futures = [pool.submit(run_job, s) for s in specs]
        for fut in cf.as_completed(futures):
            yield fut.result()
    except BaseException:
        if pool is not None:
            _stop_workers(pool)
        raise
    pool.shutdown(wait=True)


def _execute_dask(specs: Sequence[JobSpec], address: str) -> Iterator[dict[str, Any]]:
    dd = _dask()
    cluster: Any = None
    try:
        if address == "local":
            cluster = dd.LocalCluster(
                host="127.0.0.1",
                processes=True,
                n_workers=2,
                threads_per_worker=1,
                dashboard_address=None,
            )
            client = dd.Client(cluster)
        else:
            client = dd.Client(address, timeout="10s")
    except Exception as exc:
        if cluster is not None:
            cluster.close()
        raise ExecutorError(f"--dask {address}: cannot connect: {exc}") from None
    try:
        futures = client.map(run_job, list(specs), pure=False)
        try:
            for fut in dd.as_completed(futures):
                yield fut.result()
        except BaseException:
            client.cancel(futures)
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# -- a sweep -----------------------------------------------------------------------------


RESULTS_FILE = "results.jsonl"
SUMMARY_FILE = "sweep.json"
MAP_FILE = "stability_map.png"


@dataclass
class SweepResult:
    scenario: str
    source: str
    axes: list[Axis]
    base_overrides: list[str]
    records: list[dict[str, Any]]
    total: int
    interrupted: bool = False
    stability: dict[str, Any] | None = None
    reused: int = 0
    band_pct: float = DEFAULT_BAND_PCT

    def as_dict(self) -> dict[str, Any]:
        counts = {v: sum(r["verdict"] == v for r in self.records) for v in VERDICTS}
        return {
            "scenario": self.scenario,
            "source": self.source,
            "grid": [a.as_dict() for a in self.axes],
            "overrides": self.base_overrides,
            "points": self.total,
            "finished": len(self.records),
            "interrupted": self.interrupted,
            "verdicts": {k: v for k, v in counts.items() if v},
            "criterion": {
                "min_alternations": MIN_ALTERNATIONS,
                "band_pct": self.band_pct,
                "window": "last half of [switch + host.torque_window_after_switch_s, end]",
            },
            "stability": self.stability,
            "records": self.records,
        }


def prepare_sweep(
    path: Path,
    axes: Sequence[Axis],
    base_overrides: Sequence[str] = (),
    band_pct: float = DEFAULT_BAND_PCT,
) -> tuple[Scenario, list[JobSpec]]:
    """Validate every grid point like a scenario file; ``ScenarioError`` names the bad one."""
    text = read_scenario_text(path)
    source = str(path)
    base = load_scenario_text(text, source, tuple(base_overrides))
    specs = []
    for p in grid_points(axes):
        ov = (*base_overrides, *p.overrides)
        try:
            load_scenario_text(text, source, ov)
        except ScenarioError as exc:
            msg = str(exc)
            for o in p.overrides:
                msg = msg.replace(f"--set {o}:", f"--grid {o}:")
            raise ScenarioError(msg) from None
        specs.append(JobSpec(p.index, text, source, ov, values=p.values, band_pct=band_pct))
    return base, specs


def read_scenario_text(path: Path) -> str:
    """The scenario file's text; ``ScenarioError`` (file: problem) if it cannot be read."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a directory, not a scenario file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read: {exc}") from None


def load_previous_records(path: Path, specs: Sequence[JobSpec]) -> dict[int, dict[str, Any]]:
    """Records of an earlier, interrupted run of the same grid (matched by overrides)."""
    want = {s.index: list(s.overrides) for s in specs}
    out: dict[int, dict[str, Any]] = {}
    if not path.exists():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, RecursionError):
            continue  # a line cut short by the interruption (or not a record at all)
        if not isinstance(rec, dict):
            continue
        i = rec.get("index")
        ok = rec.get("verdict") not in (None, "error")
        if isinstance(i, int) and want.get(i) == rec.get("overrides") and ok:
            out[i] = rec
    return out


def run_sweep(
    path: Path,
    axes: Sequence[Axis],
    *,
    base_overrides: Sequence[str] = (),
    out_dir: Path | None = None,
    workers: int | None = None,
    dask: str | None = None,
    resume: bool = False,
    tau: float | None = None,
    band_pct: float = DEFAULT_BAND_PCT,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
) -> SweepResult:
    """Run the grid; results go to ``out_dir/results.jsonl`` as they finish.

    An interrupted sweep (``KeyboardInterrupt``) returns what finished, with
    ``interrupted=True``; ``sweep.json`` and the map are written either way.
    ``resume`` reuses the records of an earlier run of the same grid in ``out_dir``.
    """
    base, specs = prepare_sweep(path, axes, base_overrides, band_pct)
    done: dict[int, dict[str, Any]] = {}
    jsonl: Path | None = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        jsonl = out_dir / RESULTS_FILE
        if resume:
            done = load_previous_records(jsonl, specs)
        with jsonl.open("w", encoding="utf-8") as f:
            for i in sorted(done):
                f.write(json.dumps(done[i], allow_nan=False) + "\n")
    todo = [s for s in specs if s.index not in done]
    records = list(done.values())
    fh = jsonl.open("a", encoding="utf-8") if jsonl is not None else None
    # Once fewer runs are left than workers, a core is idle: the figure's imports go there.
    tail_at = len(done) + max(len(todo) - (workers or default_workers()) + 1, 1)

    def on_result(rec: dict[str, Any]) -> None:
        records.append(rec)
        if fh is not None:
            fh.write(json.dumps(rec, allow_nan=False) + "\n")
            fh.flush()
        if progress is not None:
            progress(len(records), len(specs), rec)
        if out_dir is not None and len(records) == tail_at:
            from hil_bench.output import plots  # noqa: F401 - imported while the last runs end

    interrupted = False
    try:
        # nothing in this process is recording or on a bus: its workers may be its copies
        execute(todo, workers=workers, dask=dask, on_result=on_result, fork=True)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        if fh is not None:
            fh.close()
    records.sort(key=lambda r: int(r["index"]))
    result = SweepResult(
        base.name,
        str(path),
        list(axes),
        list(base_overrides),
        records,
        len(specs),
        interrupted,
        reused=len(done),
        band_pct=band_pct,
    )
    if is_stability_grid(axes):
        result.stability = stability_analysis(records, tau=tau)
    if out_dir is not None:
        from hil_bench.output.report import write_json

        write_json(out_dir / SUMMARY_FILE, result.as_dict())
        if records:
            from hil_bench.output import plots

            name = MAP_FILE if result.stability is not None else "sweep.png"
            plots.sweep_figure(result, out_dir / name)
    return result


# -- the stability map ------------------------------------------------------------------


def is_stability_grid(axes: Sequence[Axis]) -> bool:
    keys = {a.key for a in axes}
    return keys == {KE_KEY, KFI_KEY} and all(
        a.spacing != "list" or all(isinstance(v, int | float) for v in a.values) for a in axes
    )


def _best_threshold(x: Array, unstable: npt.NDArray[np.bool_]) -> tuple[float | None, float]:
    """Threshold c (predict unstable iff x >= c) agreeing with the most labels; (c, agreement).

    Candidates lie between consecutive distinct values of ``x``; c is the
    geometric middle of the first best interval. ``None``: the best is "all
    stable" beyond every cell, i.e. the data give only a lower bound on c.
    """
    xs = np.unique(x)
    edges = [xs[0] / 2.0, *np.sqrt(xs[:-1] * xs[1:]), xs[-1] * 2.0]
    best_c: float | None = None
    best = -1.0
    for c in edges:
        agree = float(np.mean((x >= c) == unstable))
        if agree > best + 1e-12:
            best, best_c = agree, float(c)
    if best_c is not None and best_c > xs[-1]:
        return None, best
    return best_c, best


def stability_analysis(
    records: Sequence[dict[str, Any]], *, tau: float | None = None
) -> dict[str, Any]:
    """How well ``K_fi < 2/(K_e τ)`` predicts the verdicts of a K_e × K_fi sweep."""
    cells = [r for r in records if r["verdict"] in UNSTABLE or r["verdict"] == "stable"]
    out: dict[str, Any] = {
        "bound": "K_fi < 2/(K_e·tau)",
        "tau_unit": "deg/(N·mm) (K_fi per 1 kHz sample, K_e in N·mm/deg)",
        "cells_judged": len(cells),
        "cells_excluded": len(records) - len(cells),
        "tau": None,
        "tau_source": None,
        "agreement": None,
        "unstable_cells": 0,
        "baseline_all_stable": None,
        "ke_independent": None,
        "agreement_without_contact_lost": None,
        "false_stable": None,
        "false_unstable": None,
        "ke_at_paper_kfi": None,
        "per_ke": [],
        "note": "",
    }
    if not cells:
        out["note"] = "no cell was judged stable or unstable"
        return out
    ke = np.array([float(r["values"][KE_KEY]) for r in cells])
    kfi = np.array([float(r["values"][KFI_KEY]) for r in cells])
    unstable = np.array([r["verdict"] in UNSTABLE for r in cells])
    prod = ke * kfi
    if tau is not None:
        out["tau"], out["tau_source"] = tau, "given (--tau)"
    else:
        c, _ = _best_threshold(prod, unstable)
        out["tau_source"] = "fitted: threshold on K_e·K_fi that agrees with the most cells"
        if c is None:
            out["note"] = (
                "every judged cell is stable: the runs give only an upper bound, "
                f"tau < {2.0 / float(prod.max()):.4g}"
            )
        else:
            out["tau"] = 2.0 / c
    out["unstable_cells"] = int(unstable.sum())
    out["baseline_all_stable"] = float(np.mean(~unstable))
    if out["tau"] is not None:
        t = float(out["tau"])
        predicted_unstable = prod >= 2.0 / t
        out["agreement"] = float(np.mean(predicted_unstable == unstable))
        out["false_stable"] = int(np.sum(~predicted_unstable & unstable))
        out["false_unstable"] = int(np.sum(predicted_unstable & ~unstable))
        lost = np.array([r["verdict"] == "contact_lost" for r in cells])
        if lost.any() and (~lost).any():
            out["agreement_without_contact_lost"] = float(
                np.mean((predicted_unstable == unstable)[~lost])
            )
        out["ke_at_paper_kfi"] = 2.0 / (0.1 * t)  # where the paper's K_fi = 0.1 hits the bound
    c2, agree2 = _best_threshold(kfi, unstable)
    out["ke_independent"] = {"kfi_threshold": c2, "agreement": agree2}
    for k in sorted(set(ke.tolist())):
        sel = ke == k
        unstable_kfi = sorted(kfi[sel & unstable].tolist())
        stable_kfi = sorted(kfi[sel & ~unstable].tolist())
        out["per_ke"].append(
            {
                "ke": k,
                "largest_stable_kfi": stable_kfi[-1] if stable_kfi else None,
                "smallest_unstable_kfi": unstable_kfi[0] if unstable_kfi else None,
                "predicted_kfi_bound": (2.0 / (k * float(out["tau"]))) if out["tau"] else None,
            }
        )
    return _finite(out)  # type: ignore[no-any-return]

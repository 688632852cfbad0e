"""Soak: one scenario back to back for a while, watching the process for leaks.

After every run the process's resident memory (RSS), open file descriptors and
threads are sampled with psutil, together with the run's frame counts. The
soak passes when

- every run passed;
- no frame was lost or rejected (for a scenario without ``faults:``; with
  faults, losses are the point and are only reported);
- RSS grew by no more than ``max_rss_growth_mb`` and the descriptors and
  threads not at all. Growth is the median of the last quarter of the samples
  minus the median of the first quarter, after ``warmup_runs`` runs (imports,
  caches and the allocator's first arenas are not a leak). Medians make one
  garbage-collector pause or allocator spike harmless; a leak of a few kB per
  run still shows after a few hundred runs.

The default bound, 8 MB, is about a dozen times the RSS noise seen between
quarters in a 10-minute lock-step soak of ``glass_plate_contact`` on the
reference VM (``benchmarks/bench_soak.py``, README "Soak"); a leak of a single
trace buffer per run (3000 rows x 26 columns, 0.6 MB) exceeds it within 14
runs.
"""

from __future__ import annotations

import gc
import os
import statistics
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import psutil

from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import Scenario

DEFAULT_MAX_RSS_GROWTH_MB = 8.0
DEFAULT_WARMUP_RUNS = 2


@dataclass(frozen=True)
class Sample:
    """The process after one run."""

    run: int
    t_s: float  # wall time since the soak started
    rss_mb: float
    fds: int
    threads: int
    passed: bool
    cycles: int
    missing: int
    rejected: int


@dataclass
class SoakResult:
    scenario: str
    mode: str
    budget_s: float | None
    runs: int = 0
    failed_runs: list[dict[str, Any]] = field(default_factory=list)
    cycles: int = 0
    frames_sent: int = 0
    frames_missing: int = 0
    frames_rejected: int = 0
    samples: list[Sample] = field(default_factory=list)
    rss_growth_mb: float | None = None
    fd_growth: int | None = None
    thread_growth: int | None = None
    max_rss_growth_mb: float = DEFAULT_MAX_RSS_GROWTH_MB
    lost_frames_allowed: bool = False
    wall_s: float = 0.0
    interrupted: bool = False
    checks: list[dict[str, Any]] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(c["passed"] for c in self.checks)

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["passed"] = self.passed
        return d


def _fds(proc: psutil.Process) -> int:
    if sys.platform == "win32":  # pragma: no cover
        return int(proc.num_handles())
    return int(proc.num_fds())


def _growth(values: list[float]) -> float:
    q = max(1, len(values) // 4)
    return statistics.median(values[-q:]) - statistics.median(values[:q])


def soak(
    scenario: Scenario,
    *,
    seconds: float | None = None,
    runs: int | None = None,
    max_rss_growth_mb: float = DEFAULT_MAX_RSS_GROWTH_MB,
    warmup_runs: int = DEFAULT_WARMUP_RUNS,
    stop: threading.Event | None = None,
    on_sample: Callable[[Sample], None] | None = None,
    wall: Callable[[], float] = time.monotonic,
) -> SoakResult:
    """Run ``scenario`` back to back for ``seconds`` of wall time or ``runs`` runs."""
    if seconds is None and runs is None:
        raise ValueError("give seconds or runs")
    stop = stop or threading.Event()
    proc = psutil.Process(os.getpid())
    res = SoakResult(
        scenario.name,
        scenario.mode,
        seconds,
        max_rss_growth_mb=max_rss_growth_mb,
        lost_frames_allowed=bool(scenario.faults),
    )
    t0 = wall()
    k = 0
    while not stop.is_set():
        if runs is not None and k >= runs:
            break
        if seconds is not None and k > 0 and wall() - t0 >= seconds:
            break
        opts = RunOptions(recording=False, handle_sigint=False, stop=stop, measure_floor=False)
        rep = run_scenario(scenario, opts).report
        k += 1
        frames = rep.frames
        if stop.is_set() and rep.aborted:
            res.interrupted = True
            break
        res.runs = k
        res.cycles += rep.timing.cycles
        res.frames_sent += frames.sent
        res.frames_missing += frames.missing
        res.frames_rejected += frames.rejected + frames.dsp_rejected
        if not rep.passed:
            failed = [c.name for c in rep.failed_checks()]
            res.failed_runs.append(
                {"run": k, "abort_reason": rep.abort_reason, "failed_checks": failed}
            )
        gc.collect()
        s = Sample(
            k,
            round(wall() - t0, 3),
            round(proc.memory_info().rss / 2**20, 3),
            _fds(proc),
            proc.num_threads(),
            rep.passed,
            rep.timing.cycles,
            frames.missing,
            frames.rejected + frames.dsp_rejected,
        )
        res.samples.append(s)
        if on_sample is not None:
            on_sample(s)
    if stop.is_set():  # also between two runs, or in a run that still completed
        res.interrupted = True
    res.wall_s = round(wall() - t0, 3)
    steady = res.samples[warmup_runs:] if len(res.samples) > warmup_runs + 1 else res.samples
    if len(steady) >= 2:
        res.rss_growth_mb = round(_growth([s.rss_mb for s in steady]), 3)
        res.fd_growth = round(_growth([float(s.fds) for s in steady]))
        res.thread_growth = round(_growth([float(s.threads) for s in steady]))
    res.checks = _checks(res)
    return res


def _checks(r: SoakResult) -> list[dict[str, Any]]:
    def check(name: str, value: Any, limit: Any, passed: bool, note: str = "") -> dict[str, Any]:
        d = {"name": name, "value": value, "limit": limit, "passed": passed}
        if note:
            d["note"] = note
        return d

    out = [
        check(
            "soak.completed",
            not r.interrupted,
            True,
            not r.interrupted,
            "interrupted before its --minutes/--runs: not a pass",
        ),
        check("soak.runs", r.runs, ">= 2", r.runs >= 2, "growth needs at least two runs"),
        check("soak.failed_runs", len(r.failed_runs), 0, not r.failed_runs),
    ]
    if not r.lost_frames_allowed:
        lost = r.frames_missing + r.frames_rejected
        out.append(check("soak.lost_frames", lost, 0, lost == 0, "missing + rejected, both sides"))
    g = r.rss_growth_mb
    out.append(
        check(
            "soak.rss_growth_mb",
            g,
            r.max_rss_growth_mb,
            g is not None and g <= r.max_rss_growth_mb,
            "median of the last quarter minus the first, after warm-up",
        )
    )
    out.append(
        check("soak.fd_growth", r.fd_growth, 0, r.fd_growth is not None and r.fd_growth <= 0)
    )
    out.append(
        check(
            "soak.thread_growth",
            r.thread_growth,
            0,
            r.thread_growth is not None and r.thread_growth <= 0,
        )
    )
    return out


__all__ = ["DEFAULT_MAX_RSS_GROWTH_MB", "Sample", "SoakResult", "soak"]

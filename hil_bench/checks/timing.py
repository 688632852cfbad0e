"""Timing: lateness against the ideal schedule, periods, missed deadlines, latency, compute.

Lateness is ``send time − ideal deadline`` of each cycle's command. A cycle
is a missed deadline when it is later than half a period. On a shared VM a
jitter figure means nothing alone, so every real-time run carries
``reference``: the same statistics of a bare sleep loop of the same period,
clock and scheduling policy that ran *alongside* the loop
(``hil_bench.run.floor``). The ``*_vs_floor`` limits judge the ratio, so a
loaded machine fails the bench only for jitter of its own.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from hil_bench.checks import CheckResult, at_most
from hil_bench.output.sections import Lateness, Stats, TimingSummary
from hil_bench.scenario.schema import TimingExpect

Array = npt.NDArray[np.float64]


def stats_us(values: Array) -> Stats | None:
    v = values[~np.isnan(values)]
    if v.size == 0:
        return None
    p50, p99, p999 = np.percentile(v, [50, 99, 99.9])
    return Stats(
        p50=round(float(p50), 2),
        p99=round(float(p99), 2),
        p999=round(float(p999), 2),
        max=round(float(np.max(v)), 2),
        mean=round(float(np.mean(v)), 2),
    )


def lateness_summary(lateness_us: Array, period_us: float) -> Lateness:
    v = lateness_us[~np.isnan(lateness_us)]
    missed = int(np.count_nonzero(v > period_us / 2))
    periods = np.diff(v) + period_us if v.size > 1 else np.array([])
    return Lateness(stats_us(v), missed, stats_us(periods) if periods.size else None)


def _stat(lat: Lateness | None, key: str) -> float | None:
    """``key`` (p99, max) of a lateness's statistics; None when there are none."""
    s = lat.lateness_us if lat is not None else None
    return None if s is None else float(getattr(s, key))


def timing_checks(
    t: TimingSummary, expect: TimingExpect | None, *, realtime: bool
) -> list[CheckResult]:
    if expect is None:
        return []
    out: list[CheckResult] = []
    lat = t.lateness
    ref = t.reference.lateness if t.reference is not None else None  # None: no floor
    for name, value, limit in (
        ("timing.p99_lateness_us", _stat(lat, "p99"), expect.p99_lateness_us),
        ("timing.max_lateness_us", _stat(lat, "max"), expect.max_lateness_us),
        (
            "timing.missed_deadlines",
            lat.missed_deadlines if lat is not None else None,
            expect.max_missed_deadlines,
        ),
    ):
        if limit is None:
            continue
        if not realtime:
            out.append(
                CheckResult(
                    name, None, limit, True, judged=False, note="judged in realtime mode only"
                )
            )
            continue
        c = at_most(name, value, limit)
        if c is not None:
            key = name.split(".")[1].replace("_lateness_us", "")
            ref_val = (
                _stat(ref, key)
                if key in ("p99", "max")
                else (ref.missed_deadlines if ref is not None else None)
            )
            out.append(
                CheckResult(
                    c.name,
                    c.value,
                    c.limit,
                    c.passed,
                    note=f"bare sleep loop in the same run: {ref_val}",
                )
            )
    out += vs_floor_checks(t, expect, realtime=realtime)
    comp = t.compute_us.p99 if t.compute_us is not None else None
    c = at_most("timing.p99_compute_us", comp, expect.p99_compute_us)
    if c is not None:
        out.append(c)
    return out


def vs_floor_checks(t: TimingSummary, expect: TimingExpect, *, realtime: bool) -> list[CheckResult]:
    """Lateness over the concurrent floor's, each divided by at least the floor resolution."""
    out: list[CheckResult] = []
    ref = t.reference.lateness if t.reference is not None else None
    for key, limit in (
        ("p99", expect.p99_lateness_vs_floor),
        ("max", expect.max_lateness_vs_floor),
    ):
        if limit is None:
            continue
        name = f"timing.{key}_lateness_vs_floor"
        if not realtime:
            out.append(
                CheckResult(
                    name, None, limit, True, judged=False, note="judged in realtime mode only"
                )
            )
            continue
        value, floor = _stat(t.lateness, key), _stat(ref, key)
        if value is None or floor is None:
            out.append(
                CheckResult(name, None, limit, False, note="no concurrent floor in this run")
            )
            continue
        ratio = round(value / max(floor, expect.floor_resolution_us), 3)
        out.append(
            CheckResult(
                name,
                ratio,
                limit,
                ratio <= limit,
                note=f"{value:g} us against the floor's {floor:g} us "
                f"(divided by at least {expect.floor_resolution_us:g})",
            )
        )
    return out

"""After the run: judge what was recorded against the scenario's expectations.

``assess(scenario, record) -> Report`` is a function of the finished record
only (the trace, the events, the counters, how the run stopped); it does no
I/O, so a report can be rebuilt from a record in a test.
"""

from __future__ import annotations

import bisect
import itertools
from dataclasses import dataclass, field

import numpy as np

from firmware_emulator.plant import PLANT_KERNEL
from hil_bench.bus.codec import CODEC_KERNEL
from hil_bench.checks import CheckResult
from hil_bench.checks.switch import switch_checks, switch_metrics
from hil_bench.checks.timing import lateness_summary, stats_us, timing_checks
from hil_bench.checks.tracking import tracking_checks, tracking_metrics
from hil_bench.control import ControlEvent
from hil_bench.faults.injection import Injection
from hil_bench.output.report import Frames, HostInfo, RealtimeInfo, Report, StopInfo
from hil_bench.output.sections import FaultSeen, FloorReference, ReplayInfo, TimingSummary
from hil_bench.output.trace import Event, TraceBuffer
from hil_bench.run.loop import Samples
from hil_bench.run.supervisor import StopDecision, StopKind
from hil_bench.scenario.schema import Scenario


@dataclass
class Counters:
    """Frame and cycle counts of one run."""

    sent: int = 0
    received: int = 0
    rejected: int = 0
    missing: int = 0
    dsp_rejected: int = 0
    status: int = 0
    error_frames: dict[str, int] = field(default_factory=dict)  # CAN error frames by kind
    skipped_cycles: int = 0
    torque_limited_cycles: int = 0


@dataclass
class RunRecord:
    """Everything a finished run produced that its report is made from."""

    buf: TraceBuffer
    events: list[Event]
    ctrl_events: list[tuple[int, ControlEvent]]
    decision: StopDecision
    stop: StopInfo
    inj: Injection
    shortened: bool
    cycles: int
    lockstep: bool
    bus: str
    placement: str
    counters: Counters = field(default_factory=Counters)
    samples: Samples = field(default_factory=Samples)
    faults_seen: dict[str, float] = field(default_factory=dict)
    dsp_intervals_us: list[int] = field(default_factory=list)
    fault_rx_ns: int | None = None
    last_cmd_ns: int = 0
    reference: FloorReference | None = None  # the concurrent floor's lateness (real time)
    realtime: RealtimeInfo = field(default_factory=RealtimeInfo)  # the OS policy granted
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)
    traffic_log: str | None = None
    replay: ReplayInfo | None = None
    recording: str | None = None
    recording_error: str | None = None


def _timing(sc: Scenario, r: RunRecord) -> TimingSummary:
    buf = r.buf
    s = r.samples
    return TimingSummary(
        cycles=buf.rows,
        period_us=sc.period_us,
        lateness=None  # lock-step has no schedule to be late against
        if r.lockstep
        else lateness_summary(buf.column("lateness_us"), sc.period_us),
        latency_us=stats_us(np.array(s.latency_us)) if s.latency_us else None,
        round_trip_us=stats_us(np.array(s.rtt_us)) if s.rtt_us else None,
        compute_us=stats_us(buf.column("ctrl_us")),
        loop_us=stats_us(buf.column("loop_us")),
        dsp_max_cmd_interval_us=max(r.dsp_intervals_us) if r.dsp_intervals_us else None,
        reference=r.reference,
        wall_s=round(r.wall_s, 3),
        realtime_factor=round(buf.rows * sc.period_us * 1e-6 / r.wall_s, 2) if r.wall_s else None,
        loop_realtime_factor=round(buf.rows * sc.period_us * 1e3 / s.loop_ns, 2)
        if s.loop_ns > 0
        else None,
    )


def _fault_checks(sc: Scenario, r: RunRecord) -> list[CheckResult]:
    expected = set(sc.expect.faults)
    seen = set(r.faults_seen)
    unexpected = sorted(seen - expected)
    checks = [CheckResult("faults.unexpected", unexpected, [], not unexpected)]
    for name in sorted(expected):
        checks.append(CheckResult(f"faults.{name}.detected", name in seen, True, name in seen))
    off = r.stop.motors_disabled
    if expected and sc.expect.safe_stop_ms is not None:
        ms = None
        if r.fault_rx_ns is not None:
            ms = round((r.fault_rx_ns - r.last_cmd_ns) / 1e6, 3)
        checks.append(
            CheckResult(
                "faults.safe_stop_ms",
                ms,
                sc.expect.safe_stop_ms,
                ms is not None and ms <= sc.expect.safe_stop_ms and off,
                note="last command sent -> DSP FAULT status received",
            )
        )
    checks.append(CheckResult("stop.motors_disabled", off, True, off))
    return checks


def assess(sc: Scenario, r: RunRecord) -> Report:
    """The report of one finished run (see the module docstring)."""
    buf = r.buf
    contact = sc.controller.contact
    sw_expect = sc.expect.switch
    band = sw_expect.settle_band_pct if sw_expect else 5.0
    sm = switch_metrics(
        buf,
        r.ctrl_events,
        target_nmm=contact.target_nmm,
        band_pct=band,
        torque_dof=contact.torque_dof,
        profiled=bool(contact.then),
    )
    switch_cycle = next(
        (k for k, e in r.ctrl_events if e.kind == "switch" and e.to_mode == "torque"), None
    )
    loss_cycle = next(
        (
            k
            for k, e in r.ctrl_events
            if e.kind == "contact_loss" and switch_cycle is not None and k > switch_cycle
        ),
        None,
    )
    metrics = tracking_metrics(
        buf,
        target_nmm=contact.target_nmm,
        switch_cycle=switch_cycle,
        end_cycle=loss_cycle,
        window_after_switch_s=sc.host.torque_window_after_switch_s,
        period_s=sc.period_us * 1e-6,
        desired_column="td2_nmm" if contact.then and contact.torque_dof == "flexion" else None,
    )
    timing = _timing(sc, r)
    checks: list[CheckResult] = []
    checks += switch_checks(sm, sw_expect)
    checks += tracking_checks(metrics, sc.expect.tracking)
    checks += timing_checks(timing, sc.expect.timing, realtime=not r.lockstep)
    d = r.decision
    completed = d.kind is StopKind.END and buf.rows == r.cycles
    injected, detections, fault_checks = r.inj.report(buf, r.events, r.ctrl_events, completed)
    checks += fault_checks
    checks += _fault_checks(sc, r)
    if r.shortened:
        checks = [
            c
            if c.name.startswith(("faults.unexpected", "stop."))
            else CheckResult(
                c.name,
                c.value,
                c.limit,
                c.passed,
                judged=False,
                note="run shortened with --duration",
            )
            for c in checks
        ]
    aborted = d.aborted
    passed = not aborted and all(c.passed for c in checks if c.judged)
    cut = profile_cut(sc, r.ctrl_events, buf.rows * sc.period_us * 1e-6)
    c = r.counters
    return Report(
        scenario=sc.name,
        description=sc.description,
        controller=sc.controller.kind,
        mode=sc.mode,
        seed=sc.seed,
        passed=passed,
        aborted=aborted,
        abort_reason=d.reason if aborted else None,
        stop_reason=d.reason if not aborted else None,
        shortened=r.shortened,
        judged=not r.shortened,
        duration_s=round(buf.rows * sc.period_us * 1e-6, 6),
        metrics={k: (round(v, 6) if v is not None else None) for k, v in metrics.items()},
        switch=sm,
        timing=timing,
        checks=checks,
        faults=[FaultSeen(k, round(v, 6)) for k, v in r.faults_seen.items()],
        injected_faults=injected,
        detections=detections,
        frames=Frames(
            c.sent,
            c.received,
            c.rejected,
            c.missing,
            c.dsp_rejected,
            c.status,
            sum(c.error_frames.values()),
        ),
        can_errors=dict(c.error_frames),
        host=HostInfo(
            c.skipped_cycles,
            c.torque_limited_cycles,
            r.placement,
            [*r.notes, *([cut] if cut else [])],
            r.realtime,
            # a child emulator inherits this install and HIL_BENCH_PLANT_KERNEL: the same kernel
            PLANT_KERNEL if r.placement != "none" else None,
            CODEC_KERNEL,  # a child emulator inherits HIL_BENCH_CODEC_KERNEL alike
        ),
        traffic_log=r.traffic_log,
        replay=r.replay,
        stop=r.stop,
        events=list(r.events),
        bus=r.bus,
        recording=r.recording,
        recording_error=r.recording_error,
    )


_THEN = "controller.contact.then"


def profile_cut(sc: Scenario, events: list[tuple[int, ControlEvent]], end_s: float) -> str | None:
    """What of the desired-torque profile (``controller.contact.then``) did not run, or None.

    The profile starts ``ramp_s`` after the switch to torque control and needs the
    contact held to its end; its length is known, the switch's time only once the run
    is over. A run that ends, or a contact lost, before the end of the profile would
    otherwise leave the user believing every segment was played.
    """
    contact = sc.controller.contact
    if not contact.then:
        return None
    durations = [seg.duration_s for seg in contact.then]
    starts = [0.0, *itertools.accumulate(durations)]  # each segment's start, then the end
    n, total_s = len(durations), starts[-1]
    switches = [e for _, e in events if e.kind == "switch" and e.to_mode == "torque"]
    if not switches:
        return f"{_THEN}: no switch to torque control, so the {total_s:g} s profile never ran"
    start_s = switches[0].t_s  # the run's first, as the switch metrics take it
    loss = next((e for _, e in events if e.kind == "contact_loss" and e.t_s > start_s), None)
    stop_s = loss.t_s if loss is not None else end_s
    into_s = stop_s - start_s - contact.ramp_s
    if into_s >= total_s - 1e-9:
        return None
    why = f"contact was lost at {stop_s:.3f} s," if loss is not None else "the run ended"
    if into_s <= 1e-9:
        return (
            f"{_THEN}: {why} before the profile began ({contact.ramp_s:g} s after the "
            f"switch): none of its {n} segment(s) ran"
        )
    i = bisect.bisect_right(starts, into_s) - 1  # the segment running when it stopped
    ran_s = into_s - starts[i]
    if ran_s > 1e-9:
        part = f"segment {i + 1} of {n} ran {ran_s:.3f} of its {durations[i]:g} s"
        unrun = i + 2  # 1-based: the first segment that never ran
    else:  # cut as segment i + 1 would begin: it never ran
        part = f"segment 1 of {n} ran whole" if i == 1 else f"segments 1–{i} of {n} ran whole"
        unrun = i + 1
    never = (
        ""
        if unrun > n
        else f"; segment {n} never ran"
        if unrun == n
        else (f"; segments {unrun}–{n} never ran")
    )
    return f"{_THEN}: {why} {into_s:.3f} s into the {total_s:g} s profile: {part}{never}"


__all__ = ["Counters", "RunRecord", "assess", "profile_cut"]

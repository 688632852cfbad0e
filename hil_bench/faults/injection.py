"""One run's fault injection and detection, as the runner sees it.

``Injection`` is the runner's single handle on everything issue 7 adds:

- it places the scenario's faults (``attach``): bus faults in a ``FaultBus``
  wrapped around the runner's bus, sensor/firmware/plant faults in the
  in-process emulator's ``Dsp`` (``firmware_emulator.faults``); host stalls
  stay in the runner's loop;
- it starts their clock with the control loop (``arm``);
- it checks every frame and measurement (E2E classification from the
  ``Receiver``, plausibility from ``hil_bench.checks.plausibility.Monitor``) and
  records each *named detection* with its cycle, as an event in the report and
  the recording;
- after the run it builds the report's ``injected_faults`` and ``detections``
  sections and the checks of ``expect.detections``, ``expect.ride_through``
  and ``expect.host_stop``.

Errors "while a fault lasted" are taken over the fault's window and the
``AFTER_S`` that follow it (a one-cycle glitch does its damage afterwards),
from the bench's own trace: joint position error on position-controlled DoFs
(against the held angle after a contact loss), torque error ``T_d − T_ext`` on
torque-controlled DoFs. They are the errors the host measured, through the
sensors that may be the faulty part.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from firmware_emulator.dsp import Dsp
from firmware_emulator.faults import EmulatorFaults
from hil_bench.bus.codec import Check, Encoders, JointTorques, Received
from hil_bench.checks import CheckResult
from hil_bench.checks.plausibility import Monitor
from hil_bench.control import ControlEvent, Measurement, Phase, Reference
from hil_bench.core.clock import Clock
from hil_bench.faults.bus import FaultBus
from hil_bench.output.sections import Detection, InjectedFault
from hil_bench.output.trace import COL, Event, EventKind, TraceBuffer
from hil_bench.scenario.faults import BusFlood, HostStall, _BusFault, _Fault
from hil_bench.scenario.schema import Scenario

#: After a fault ends, errors are still attributed to it for this long.
AFTER_S = 0.1
#: A detection this many cycles after a fault's end still counts as detecting it.
DETECT_GRACE_CYCLES = 20
#: Detection events logged per name (episodes); the rest are counted only.
MAX_EVENTS_PER_NAME = 20

_CHECK_NAMES = {
    Check.BAD_CRC: "e2e_crc",
    Check.BAD_DLC: "e2e_dlc",
    Check.REPEATED_COUNTER: "e2e_counter",
    Check.SKIPPED_COUNTER: "e2e_counter",
    Check.UNKNOWN_ID: "unknown_id",
    Check.BAD_FRAME: "bad_frame",
}

Emit = Callable[[EventKind, str, str], None]


class InjectionError(Exception):
    """The scenario's faults cannot be injected with this placement."""


@dataclass
class _Detection:
    cycles: list[int] = field(default_factory=list)
    first_t_s: float = 0.0
    first_detail: str = ""
    episodes: int = 0
    occurrences: int = 0


class Injection:
    """See the module docstring; one per run, created with the runner."""

    def __init__(self, scenario: Scenario, clock: Clock, emit: Emit) -> None:
        self.sc = scenario
        self.clock = clock
        self.emit = emit
        self.period_us = scenario.period_us
        self.period_ns = scenario.period_us * 1000
        self.monitor = Monitor(scenario.host.plausibility, scenario.period_us * 1e-6)
        self.monitor.enc_res_deg = scenario.plant.sensors.encoder_resolution_deg
        gm = scenario.controller.gravity_model
        self._g_amp = gm.amplitude_nmm
        self._g_orient = gm.orientation_deg
        self.faults: list[_Fault] = list(scenario.faults)
        self.bus_faults = [(i, f) for i, f in enumerate(self.faults) if isinstance(f, _BusFault)]
        self.emu_faults = [
            (i, f) for i, f in enumerate(self.faults) if f.target in ("sensor", "firmware", "plant")
        ]
        self.faultbus: FaultBus | None = None
        self.emulator: EmulatorFaults | None = None
        self.armed = False
        self.t0_ns: int | None = None
        self.detections: dict[str, _Detection] = {}
        self.host_stop_reason: str | None = None
        self.host_stop_cycle: int | None = None
        self.host_stop_expected = scenario.expect.host_stop

    # -- placement ------------------------------------------------------------------------
    def attach(self, bus: can.BusABC, peer: object) -> can.BusABC:
        """Install the faults; returns the bus the runner must use from now on."""
        if self.emu_faults:
            dsp = getattr(peer, "dsp", None)
            if not isinstance(dsp, Dsp):
                kinds = sorted({f.kind_name() for _, f in self.emu_faults})
                raise InjectionError(
                    f"faults {', '.join(kinds)} are injected inside the emulated DSP and need "
                    f"the in-process emulator (--emulator thread), not "
                    f"{getattr(peer, 'description', 'this peer')}"
                )
            self.emulator = EmulatorFaults(dsp, self.emu_faults, self.period_us, self.sc.seed)
        if self.bus_faults:
            self.faultbus = FaultBus(bus, self.bus_faults, self.clock, self.period_us, self.sc.seed)
            return self.faultbus
        return bus

    def stall_mask(self, cycles: int) -> list[bool]:
        """Per cycle: is the host loop frozen by a ``host_stall`` fault (no commands)?"""
        mask = [False] * cycles
        for f in self.faults:
            if isinstance(f, HostStall):
                a = round(f.start_s(self.period_us) * 1e6 / self.period_us)
                end = f.end_s(self.period_us)
                b = cycles if end == float("inf") else round(end * 1e6 / self.period_us)
                mask[max(a, 0) : min(b, cycles)] = [True] * max(0, min(b, cycles) - max(a, 0))
        return mask

    def arm(self, t0_ns: int) -> None:
        """The control loop starts: time zero of every fault, plausibility checks on."""
        self.t0_ns = t0_ns
        self.armed = True
        self.monitor.armed = True
        if self.faultbus is not None:
            self.faultbus.arm(t0_ns)
        if self.emulator is not None:
            self.emulator.arm(t0_ns)

    # -- detections -----------------------------------------------------------------------
    def detect(self, name: str, detail: str, cycle: int, t_s: float) -> None:
        """Record one named detection at ``cycle`` (only once the loop runs)."""
        if not self.armed:
            return
        d = self.detections.get(name)
        if d is None:
            d = self.detections[name] = _Detection(first_t_s=t_s, first_detail=detail)
        d.occurrences += 1
        cycles = d.cycles
        if cycles and cycles[-1] == cycle:
            return
        new_episode = not cycles or cycles[-1] < cycle - 1
        cycles.append(cycle)
        if new_episode:
            d.episodes += 1
            if d.episodes <= MAX_EVENTS_PER_NAME:
                self.emit(EventKind.DETECTION, f"{name}: {detail}", "WARN")
            elif d.episodes == MAX_EVENTS_PER_NAME + 1:
                self.emit(
                    EventKind.DETECTION,
                    f"{name}: further detections are counted, not logged",
                    "WARN",
                )

    def frame(self, rx: Received, cycle: int, t_s: float) -> None:
        """E2E result of one received frame (call for every frame not OK or with losses)."""
        name = _CHECK_NAMES.get(rx.check)
        if name is not None:
            self.detect(name, f"0x{rx.arbitration_id:03X} {rx.check.value}", cycle, t_s)
        elif rx.lost:
            self.detect(
                "e2e_counter_gap", f"0x{rx.arbitration_id:03X}: {rx.lost} frame(s) lost", cycle, t_s
            )

    def measurement(
        self, meas: Measurement, enc: Encoders, trq: JointTorques, cycle: int, t_s: float
    ) -> bool:
        """Plausibility of a complete measurement; False: do not use it (hold the last)."""
        g = self._g_amp * math.cos((meas.joint_deg[1] + self._g_orient) * (math.pi / 180.0))
        findings = self.monitor.check(meas, enc.actuator_deg, trq.status, cycle, g)
        if findings:
            for name, detail in findings:
                self.detect(name, detail, cycle, t_s)
            return False
        self.monitor.accept(enc.actuator_deg, cycle)
        return True

    def observe(self, phase: Phase, ref: Reference) -> None:
        self.monitor.observe(phase, ref)

    def dsp_faults(self, names: Sequence[str], cycle: int, t_s: float) -> None:
        for name in names:
            self.detect(f"dsp.{name}", f"DSP status reports {name}", cycle, t_s)

    def host_stop(self, why: str, cycle: int) -> str:
        """The host stops safely on its own; returns the stop reason for the report."""
        self.host_stop_reason = why
        self.host_stop_cycle = cycle
        return f"host safe stop: {why}"

    # -- report ---------------------------------------------------------------------------
    def _cycle_of(self, ns: int) -> int:
        return round(ns / self.period_ns)

    def _window(self, f: _Fault, rows: int) -> tuple[int, int]:
        a = self._cycle_of(f.start_ns(self.period_us))
        end = f.end_ns(self.period_us)
        b = rows if end is None else min(self._cycle_of(end), rows)
        return a, max(b, a + 1)

    def _first_detection(self, a: int, b: int) -> tuple[str, int] | None:
        best: tuple[str, int] | None = None
        for name, d in self.detections.items():
            for c in d.cycles:
                if c >= a:
                    if c < b and (best is None or c < best[1]):
                        best = (name, c)
                    break
        return best

    def _names_in(self, a: int, b: int) -> list[str]:
        return sorted(n for n, d in self.detections.items() if any(a <= c < b for c in d.cycles))

    def report(
        self,
        buf: TraceBuffer,
        events: Sequence[Event],
        ctrl_events: Sequence[tuple[int, ControlEvent]],
        completed: bool,
    ) -> tuple[list[InjectedFault], dict[str, Detection], list[CheckResult]]:
        """``(injected_faults, detections, checks)`` for the report."""
        rows = buf.rows
        dt = self.period_us * 1e-6
        after = round(AFTER_S / dt)
        grace = DETECT_GRACE_CYCLES + max(
            [e.within_cycles or 0 for e in self.sc.expect.detection_list()]
            + [self.sc.expect.detect_within_cycles or 0]
        )
        holds = _holds(ctrl_events, buf)
        affected = self.faultbus.affected() if self.faultbus is not None else {}
        records = {r.index: r for r in self.emulator.records} if self.emulator else {}
        out: list[InjectedFault] = []
        worst_pos: list[float] = []
        worst_trq: list[float] = []
        for i, f in enumerate(self.faults):
            a, b = self._window(f, rows)
            extra: dict[str, Any] = {}  # what applies to this fault's kind only
            injected = a < rows
            if i in records:
                rec = records[i]
                injected = rec.applied_ns is not None
                extra["detail"] = rec.detail
                if rec.samples:
                    extra["samples_affected"] = rec.samples
            if i in affected:
                n, _first = affected[i]
                extra["frames_affected"] = n
                if isinstance(f, BusFlood):
                    extra["detail"] = f"{n} frames of id 0x{f.arbitration_id:03X}"
            first = self._first_detection(a, b + grace) if injected else None
            if first is not None:
                name, c = first
                extra.update(
                    detected_cycle=c,
                    detected_t_s=round(c * dt, 6),
                    detected_after_cycles=c - a,
                    detected_by=name,
                    detection=self.detections[name].first_detail
                    if self.detections[name].cycles[0] == c
                    else None,
                    also_detected=[n for n in self._names_in(a, b + grace) if n != name],
                )
            hi = min(b + after, rows)
            pos, trq = worst_errors(buf, a, hi, holds) if injected else (None, None)
            if pos is not None:
                worst_pos.append(pos)
            if trq is not None:
                worst_trq.append(trq)
            out.append(
                InjectedFault(
                    index=i,
                    kind=f.kind_name(),
                    target=f.target,
                    params=f.params(),
                    at_s=round(f.start_s(self.period_us), 6),
                    until_s=None if f.duration_s is None else round(f.end_s(self.period_us), 6),
                    instant=f.instant,
                    injected=injected,
                    injected_cycle=a if injected else None,
                    injected_t_s=round(a * dt, 6) if injected else None,
                    detected=first is not None,
                    worst_position_error_deg=_r(pos),
                    worst_torque_error_nmm=_r(trq),
                    error_window_s=(round(a * dt, 6), round(hi * dt, 6)),
                    reaction=self._reaction(buf, events, ctrl_events, a, hi, completed)
                    if injected
                    else "not reached",
                    **extra,
                )
            )
        detections = {
            name: Detection(
                cycles=len(d.cycles),
                occurrences=d.occurrences,
                first_cycle=d.cycles[0],
                first_t_s=round(d.first_t_s, 6),
                first_detail=d.first_detail,
            )
            for name, d in self.detections.items()
        }
        checks = self._checks(out, rows, completed, worst_pos, worst_trq)
        return out, detections, checks

    def _reaction(
        self,
        buf: TraceBuffer,
        events: Sequence[Event],
        ctrl_events: Sequence[tuple[int, ControlEvent]],
        a: int,
        b: int,
        completed: bool,
    ) -> str:
        parts: list[str] = []
        fresh = buf.data[a:b, COL["fresh"]]
        held = int(np.sum(fresh == 0.0))
        if held:
            longest = run = 0
            for v in fresh:
                run = run + 1 if v == 0.0 else 0
                longest = max(longest, run)
            parts.append(f"held last valid measurement {held} cycle(s) (longest {longest})")
        kinds = {ev.kind for k, ev in ctrl_events if a <= k < b}
        if "contact_loss" in kinds:
            parts.append("controller: contact lost, holding position")
        if "switch" in kinds:
            parts.append("controller switched to torque control")
        for ev in events:
            if ev.kind is not EventKind.DSP_STATE or not a <= ev.cycle < b + DETECT_GRACE_CYCLES:
                continue
            if ev.dsp_from is None:  # the first status, before the loop ran
                continue
            to = ev.dsp_to
            if to in ("FAULT", "BOOT"):  # READY is the host's own DISABLE
                dsp = [
                    n[4:]
                    for n in self._names_in(a, b + DETECT_GRACE_CYCLES)
                    if n.startswith("dsp.") and n != "dsp.e2e"
                ]
                why = f" ({', '.join(dsp)})" if to == "FAULT" and dsp else ""
                parts.append(f"DSP -> {to}{why}: motors off")
                break
        hs = self.host_stop_cycle
        if hs is not None and a <= hs < b + DETECT_GRACE_CYCLES:
            parts.append(f"host safe stop ({self.host_stop_reason})")
        if not parts:
            parts.append("ridden through, no reaction needed" if completed else "none")
        elif completed and hs is None:
            parts.append("run completed")
        return "; ".join(parts)

    def _checks(
        self,
        faults: list[InjectedFault],
        rows: int,
        completed: bool,
        worst_pos: list[float],
        worst_trq: list[float],
    ) -> list[CheckResult]:
        ex = self.sc.expect
        checks: list[CheckResult] = []
        reached = [f for f in faults if f.at_s < rows * self.period_us * 1e-6]
        missing = [f"{f.index}:{f.kind}" for f in reached if not f.injected]
        if self.faults:
            checks.append(CheckResult("faults.injected", missing, [], not missing))
        starts = sorted(self._cycle_of(f.start_ns(self.period_us)) for f in self.faults) or [0]
        for item in ex.detection_list():
            within = (
                item.within_cycles if item.within_cycles is not None else ex.detect_within_cycles
            )
            d = self.detections.get(item.name)
            latency: int | None = None
            if d is not None:
                for c in d.cycles:
                    if c >= starts[0]:
                        latency = c - max(s for s in starts if s <= c)
                        break
            passed = latency is not None and (within is None or latency <= within)
            note = "cycles from the injection" + ("" if d is not None else "; never detected")
            checks.append(
                CheckResult(f"detections.{item.name}", latency, within, passed, note=note)
            )
        rt = ex.ride_through
        if rt is not None:
            checks.append(
                CheckResult(
                    "ride_through.completed",
                    completed,
                    True,
                    completed,
                    note="the run reached its end without a stop",
                )
            )
            for name, values, limit in (
                ("max_position_error_deg", worst_pos, rt.max_position_error_deg),
                ("max_torque_error_nmm", worst_trq, rt.max_torque_error_nmm),
            ):
                if limit is None:
                    continue
                value = max(values) if values else 0.0
                checks.append(
                    CheckResult(
                        f"ride_through.{name}",
                        _r(value),
                        limit,
                        value <= limit,
                        note=f"worst while a fault lasted and {AFTER_S:g} s after",
                    )
                )
        if ex.host_stop:
            checks.append(
                CheckResult(
                    "host_stop",
                    self.host_stop_reason,
                    "a host safe stop",
                    self.host_stop_reason is not None,
                )
            )
        return checks


def _r(v: float | None) -> float | None:
    return None if v is None else round(float(v), 6)


def _holds(
    ctrl_events: Sequence[tuple[int, Any]], buf: TraceBuffer
) -> dict[int, tuple[int, float]]:
    """Per DoF, the cycle and angle a contact loss started holding at."""
    out: dict[int, tuple[int, float]] = {}
    for k, ev in ctrl_events:
        if ev.kind == "contact_loss" and k < buf.rows:
            j = 0 if ev.dof == "abduction" else 1
            if j not in out:
                out[j] = (k, float(buf.data[k, COL[f"pos{j + 1}_deg"]]))
    return out


def worst_errors(
    buf: TraceBuffer, a: int, b: int, holds: dict[int, tuple[int, float]] | None = None
) -> tuple[float | None, float | None]:
    """Worst |position error| on position-mode DoFs and |T_d − T_ext| on torque-mode DoFs.

    Over trace rows ``[a, b)``; rows of a stalled host (no data) are skipped.
    After a contact loss the position reference of that DoF is the held angle.
    """
    d = buf.data[a:b]
    if len(d) == 0:
        return None, None
    pos: list[float] = []
    trq: list[float] = []
    idx = np.arange(a, a + len(d))
    for j in (0, 1):
        n = j + 1
        mode = d[:, COL[f"mode{n}"]]
        ref = d[:, COL[f"ref_pos{n}_deg"]].copy()
        if holds and j in holds:
            k, angle = holds[j]
            ref[idx > k] = angle
        pm = mode == 0.0
        if np.any(pm):
            e = np.abs(ref[pm] - d[pm, COL[f"pos{n}_deg"]])
            e = e[~np.isnan(e)]
            if len(e):
                pos.append(float(e.max()))
        tm = mode == 1.0
        if np.any(tm):
            e = np.abs(d[tm, COL[f"td{n}_nmm"]] - d[tm, COL[f"text{n}_nmm"]])
            e = e[~np.isnan(e)]
            if len(e):
                trq.append(float(e.max()))
    return (max(pos) if pos else None), (max(trq) if trq else None)


__all__ = ["AFTER_S", "Injection", "InjectionError", "worst_errors"]

"""Reports: the typed ``Report``, ``report.json``, the terminal summary, JUnit XML.

A run's result is a ``Report`` object; it becomes JSON only at the edge
(``Report.to_json``, ``write_report``). ``report.json`` carries
``schema_version`` and is described by the JSON Schema ``REPORT_SCHEMA``
(package data ``hil_bench/data/report.schema.json``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import math
import os
import socket
import tempfile
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from hil_bench.core.rtinfo import RealtimeInfo as RealtimeInfo  # part of the report
from hil_bench.output.checkresult import CheckResult
from hil_bench.output.sections import (
    Detection,
    FaultSeen,
    InjectedFault,
    ReplayInfo,
    SwitchSummary,
    TimingSummary,
)
from hil_bench.output.trace import Event, EventKind

#: Version of report.json's layout; bump it when a reader would have to change.
SCHEMA_VERSION = 1


def report_schema() -> dict[str, Any]:
    """The JSON Schema of report.json (package data)."""
    text = resources.files("hil_bench").joinpath("data/report.schema.json").read_text("utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


@dataclass(frozen=True)
class StopInfo:
    """How the motors were left."""

    disable_sent: bool
    dsp_state: str | None
    motors_disabled: bool
    error: str | None = None

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "disable_sent": self.disable_sent,
            "dsp_state": self.dsp_state,
            "motors_disabled": self.motors_disabled,
        }
        if self.error is not None:
            d["error"] = self.error
        return d


@dataclass(frozen=True)
class Frames:
    sent: int
    received: int
    rejected: int
    missing: int
    dsp_rejected: int
    status: int
    error_frames: int = 0  # CAN error frames the controller reported (bus.canerror)


@dataclass(frozen=True)
class HostInfo:
    skipped_cycles: int
    torque_limited_cycles: int
    placement: str
    notes: list[str] = field(default_factory=list)
    realtime: RealtimeInfo = field(default_factory=RealtimeInfo)
    #: Which plant step the emulator ran, ``"c"`` or ``"python"`` (firmware_emulator.plant);
    #: None with no emulator (a real hand) and in reports from before the compiled plant.
    plant_kernel: str | None = None
    #: Which frame codec host and emulator ran, ``"c"`` or ``"python"`` (hil_bench.bus.codec);
    #: None in reports from before the compiled codec.
    codec_kernel: str | None = None

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> HostInfo:
        rt = doc.get("realtime")  # absent in reports from before real-time mode
        return cls(
            doc["skipped_cycles"],
            doc["torque_limited_cycles"],
            doc["placement"],
            list(doc["notes"]),
            RealtimeInfo(**rt) if rt is not None else RealtimeInfo(),
            doc.get("plant_kernel"),
            doc.get("codec_kernel"),
        )


@dataclass(frozen=True)
class Report:
    """One run's result, typed throughout; it becomes JSON only in ``to_json``.

    ``metrics`` stays a mapping: its names are the tracking metrics', which grow
    with the checks (and report.json's schema leaves them open); ``detections``
    is keyed by the open set of detection names, ``can_errors`` by error kind."""

    scenario: str
    description: str
    controller: str
    mode: str
    seed: int
    passed: bool
    aborted: bool
    abort_reason: str | None
    stop_reason: str | None
    shortened: bool
    judged: bool
    duration_s: float
    metrics: dict[str, float | None]
    switch: SwitchSummary
    timing: TimingSummary
    checks: list[CheckResult]
    faults: list[FaultSeen]
    injected_faults: list[InjectedFault]
    detections: dict[str, Detection]
    frames: Frames
    host: HostInfo
    traffic_log: str | None
    replay: ReplayInfo | None
    stop: StopInfo
    events: list[Event]
    bus: str
    recording: str | None
    recording_error: str | None
    #: Artifacts that could not be written (traffic log, recording, report): the evidence
    #: is incomplete, so the run has not passed, whatever its checks said.
    artifact_errors: list[str] = field(default_factory=list)
    #: CAN error frames by kind (an error frame is the controller's report on the bus).
    can_errors: dict[str, int] = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        if self.aborted:
            return "ABORTED"
        if self.artifact_errors:
            return "INCOMPLETE"
        if not self.judged:
            return "SMOKE-OK" if self.passed else "FAIL"
        return "PASS" if self.passed else "FAIL"

    def check(self, name: str) -> CheckResult | None:
        return next((c for c in self.checks if c.name == name), None)

    def failed_checks(self) -> list[CheckResult]:
        return [c for c in self.checks if c.judged and not c.passed]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Report:
        """A report read back from report.json (the one typed accessor for files)."""
        version = doc.get("schema_version")
        if version != SCHEMA_VERSION:
            raise ValueError(f"report schema_version {version!r}, expected {SCHEMA_VERSION}")
        return cls(
            **{k: doc[k] for k in _PLAIN if k not in ("artifact_errors", "can_errors")},
            artifact_errors=list(doc.get("artifact_errors") or []),
            can_errors=dict(doc.get("can_errors") or {}),
            checks=[CheckResult(**c) for c in doc["checks"]],
            switch=SwitchSummary.from_json(doc["switch"]),
            timing=TimingSummary.from_json(doc["timing"]),
            faults=[FaultSeen(**f) for f in doc["faults"]],
            injected_faults=[InjectedFault.from_json(f) for f in doc["injected_faults"]],
            detections={k: Detection(**d) for k, d in doc["detections"].items()},
            replay=ReplayInfo(**doc["replay"]) if doc["replay"] is not None else None,
            frames=Frames(**doc["frames"]),
            host=HostInfo.from_json(doc["host"]),
            stop=StopInfo(**doc["stop"]),
            events=[
                Event(e["t_s"], e["cycle"], EventKind(e["kind"]), e["text"]) for e in doc["events"]
            ],
        )

    def to_json(self) -> dict[str, Any]:
        """The report.json document (the only place a Report becomes plain data).

        JSON has no NaN or infinity: a measurement that has none (a switch with no
        command jump measured, say) is null here as in the file."""
        doc: dict[str, Any] = {
            "schema_version": SCHEMA_VERSION,
            "scenario": self.scenario,
            "description": self.description,
            "controller": self.controller,
            "mode": self.mode,
            "seed": self.seed,
            "passed": self.passed,
            "aborted": self.aborted,
            "abort_reason": self.abort_reason,
            "stop_reason": self.stop_reason,
            "shortened": self.shortened,
            "judged": self.judged,
            "duration_s": self.duration_s,
            "metrics": self.metrics,
            "switch": self.switch.to_json(),
            "timing": self.timing.to_json(),
            "checks": [c.as_dict() for c in self.checks],
            "faults": [dataclasses.asdict(f) for f in self.faults],
            "injected_faults": [f.to_json() for f in self.injected_faults],
            "detections": {k: dataclasses.asdict(d) for k, d in self.detections.items()},
            "frames": {
                "sent": self.frames.sent,
                "received": self.frames.received,
                "rejected": self.frames.rejected,
                "missing": self.frames.missing,
                "dsp_rejected": self.frames.dsp_rejected,
                "status": self.frames.status,
                "error_frames": self.frames.error_frames,
            },
            "host": {
                "skipped_cycles": self.host.skipped_cycles,
                "torque_limited_cycles": self.host.torque_limited_cycles,
                "placement": self.host.placement,
                "notes": self.host.notes,
                "realtime": self.host.realtime.to_json(),
                "plant_kernel": self.host.plant_kernel,
                "codec_kernel": self.host.codec_kernel,
            },
            "traffic_log": self.traffic_log,
            "replay": dataclasses.asdict(self.replay) if self.replay is not None else None,
            "stop": self.stop.to_json(),
            "events": [
                {"t_s": round(e.t_s, 6), "cycle": e.cycle, "kind": str(e.kind), "text": e.text}
                for e in self.events
            ],
            "bus": self.bus,
            "recording": self.recording,
            "recording_error": self.recording_error,
            "artifact_errors": self.artifact_errors,
            "evidence_complete": not self.artifact_errors,
            "can_errors": self.can_errors,
        }
        cleaned: dict[str, Any] = _clean(doc)
        return cleaned


def _clean(value: Any) -> Any:
    """JSON has no NaN or infinity: write them as null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def write_json(path: Path, data: Any) -> None:
    """Write atomically (temp file + rename), so a crash never leaves half a report.

    On a write failure (disk full) the temp file is removed and the OSError raised.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes it 0600; a report is for all who can read the run
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(_clean(data), f, indent=2, allow_nan=False)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_report(run_dir: Path, report: Report) -> Path:
    path = run_dir / "report.json"
    write_json(path, report.to_json())
    return path


def try_write_report(run_dir: Path, report: Report) -> str | None:
    """Write ``report.json``; on failure return what failed (for stderr), never raise."""
    try:
        write_report(run_dir, report)
    except OSError as exc:
        return f"report.json: cannot write: {exc.strerror or exc}"
    return None


def with_artifact_errors(report: Report, errors: list[str]) -> Report:
    """``report`` with ``errors`` added: a write failure of any artifact leaves the evidence
    incomplete, so the run has not passed."""
    if not errors:
        return report
    merged = list(dict.fromkeys([*report.artifact_errors, *errors]))
    return dataclasses.replace(report, artifact_errors=merged, passed=False)


_TYPED = (
    "checks",
    "switch",
    "timing",
    "faults",
    "injected_faults",
    "detections",
    "replay",
    "frames",
    "host",
    "stop",
    "events",
)
_PLAIN = tuple(f for f in Report.__dataclass_fields__ if f not in _TYPED)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def verdict(report: Report) -> str:
    return report.verdict


def summary(report: Report, run_dir: Path | None = None) -> str:
    """A table of checks and metrics for the terminal."""
    lines = [
        f"{report.scenario}  [{report.controller}, {report.mode}, seed "
        f"{report.seed}]  ->  {report.verdict}"
    ]
    if report.abort_reason:
        lines.append(f"  aborted: {report.abort_reason}")
    for err in report.artifact_errors:
        lines.append(f"  NOT WRITTEN: {err}")
    if report.stop_reason and report.stop_reason != "end of scenario":
        lines.append(f"  stopped: {report.stop_reason}")
    if report.shortened:
        lines.append("  shortened run: expectations reported, not judged")
    lines += [f"  note: {note}" for note in report.host.notes]
    rows = [
        (
            c.name,
            _fmt(c.value),
            _fmt(c.limit),
            ("ok" if c.passed else "FAIL") if c.judged else "n/j",
        )
        for c in report.checks
    ]
    if rows:
        w = [max(len(r[i]) for r in [("check", "value", "limit", ""), *rows]) for i in range(4)]
        lines.append(f"  {'check':<{w[0]}}  {'value':>{w[1]}}  {'limit':>{w[2]}}  verdict")
        for r in rows:
            lines.append(f"  {r[0]:<{w[0]}}  {r[1]:>{w[1]}}  {r[2]:>{w[2]}}  {r[3]}")
        if any(r[3] == "n/j" for r in rows):
            lines.append(
                "  n/j = not judged: the value is shown, but a shortened run (--duration) "
                "cannot pass or fail it"
            )
    lines.append("  metrics: " + ", ".join(f"{k}={_fmt(v)}" for k, v in report.metrics.items()))
    t = report.timing
    comp = t.compute_us.p99 if t.compute_us is not None else None
    timing = f"  timing: {t.cycles} cycles, controller p99 {_fmt(comp)} us"
    if t.lateness is not None and t.lateness.lateness_us is not None:
        lat = t.lateness.lateness_us
        ref = t.reference.lateness.lateness_us if t.reference is not None else None
        timing += (
            f", lateness p99 {_fmt(lat.p99)} us (bare sleep loop "
            f"{_fmt(ref.p99 if ref else None)}), max {_fmt(lat.max)} us "
            f"({_fmt(ref.max if ref else None)}), missed {t.lateness.missed_deadlines}"
        )
    if t.realtime_factor:
        timing += f", {t.realtime_factor}x real time"
        if t.loop_realtime_factor:
            timing += f" (the loop alone {t.loop_realtime_factor}x)"
    lines.append(timing)
    rt_line = realtime_line(report.host.realtime)
    if rt_line is not None:
        lines.append(rt_line)
    f = report.frames
    lines.append(
        f"  frames: sent {f.sent}, received {f.received}, rejected {f.rejected}, "
        f"missing {f.missing}; DSP {report.stop.dsp_state}, motors "
        f"{'off' if report.stop.motors_disabled else 'NOT confirmed off'}"
    )
    if run_dir is not None:
        lost = any(e.startswith("report.json") for e in report.artifact_errors)
        lines.append(f"  report: {run_dir / 'report.json'}{' (NOT WRITTEN)' if lost else ''}")
        if report.recording:
            lines.append(f"  recording: {run_dir / report.recording}")
    return "\n".join(lines)


def realtime_line(rt: RealtimeInfo) -> str | None:
    """What the OS granted a real-time loop and where the kernel's tick fell, in one line;
    None when nothing was asked (the report's ``host.realtime`` has it all)."""
    if rt.request == "off":
        return None
    if rt.policy is None:
        granted = "normal priority (the policy was refused)"
    else:
        cpus = ",".join(str(c) for c in rt.loop_cpus or [])
        granted = f"{rt.policy} {rt.priority}" + (f" on CPU {cpus}" if cpus else "")
        granted += ", DEMOTED (SIGXCPU)" if rt.demoted else ""
    if rt.tick_after_deadline_us:
        at = ", ".join(f"{x:g}" for x in rt.tick_after_deadline_us)
        tick = f"the kernel's tick {at} us after each deadline"
    else:
        tick = f"the kernel's tick not placed: {rt.tick_note or 'the loop did not start'}"
    return f"  real time: {granted}; {tick}"


def junit_xml(
    reports: list[tuple[Report, Path | None]],
    *,
    started: list[_dt.datetime] | None = None,
    hostname: str | None = None,
) -> bytes:
    """JUnit XML (Jenkins/Ant schema): one testsuite per scenario run, one testcase per check.

    Each suite carries the run's timestamp, the host and, as properties, what is
    needed to repeat it (seed, mode, controller, bus, run folder). A check that was
    not judged (a shortened run) is ``skipped``; an aborted run is an ``error`` of
    its ``run`` case, an incomplete one (an artifact not written) a ``failure`` of
    it. Classnames are ``hil_bench.<scenario>``, so CI tools group the checks by
    scenario. Written with ElementTree: a library would add a dependency without
    adding anything the schema test does not already guarantee.
    """
    host = hostname or socket.gethostname()
    root = ET.Element("testsuites", name="hil-bench")
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
    total_time = 0.0
    for i, (report, run_dir) in enumerate(reports):
        wall_s = float(report.timing.wall_s or 0.0)
        total_time += wall_s
        suite = ET.SubElement(root, "testsuite", name=report.scenario, id=str(i))
        if started is not None and i < len(started):
            suite.set("timestamp", started[i].astimezone().isoformat(timespec="seconds"))
        suite.set("hostname", host)
        suite.set("time", f"{wall_s:.3f}")
        props = ET.SubElement(suite, "properties")
        for key, value in (
            ("seed", report.seed),
            ("mode", report.mode),
            ("controller", report.controller),
            ("bus", report.bus),
            ("run_dir", str(run_dir) if run_dir is not None else None),
            ("verdict", report.verdict),
            ("traffic_log", report.traffic_log),
            ("recording", report.recording),
        ):
            if value is not None:
                ET.SubElement(props, "property", name=key, value=str(value))
        classname = f"hil_bench.{report.scenario}"
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0}
        text = summary(report, run_dir)
        run_case = ET.SubElement(suite, "testcase", classname=classname, name="run")
        run_case.set("time", f"{wall_s:.3f}")
        counts["tests"] += 1
        if report.aborted:
            counts["errors"] += 1
            el = ET.SubElement(run_case, "error", message=str(report.abort_reason))
            el.set("type", "aborted")
            el.text = text
        elif report.artifact_errors:
            counts["failures"] += 1
            msg = "evidence incomplete: " + "; ".join(
                f"not written: {e}" for e in report.artifact_errors
            )
            el = ET.SubElement(run_case, "failure", message=msg)
            el.set("type", "incomplete")
            el.text = text
        ET.SubElement(run_case, "system-out").text = text
        for c in report.checks:
            case = ET.SubElement(suite, "testcase", classname=classname, name=str(c.name))
            counts["tests"] += 1
            detail = f"{c.name} = {_fmt(c.value)} (limit {_fmt(c.limit)})"
            if c.note:
                detail += f"; {c.note}"
            if not c.judged:
                counts["skipped"] += 1
                ET.SubElement(case, "skipped", message=f"not judged: {detail}")
            elif not c.passed:
                counts["failures"] += 1
                ET.SubElement(case, "failure", message=detail, type="check").text = detail
        for key, value in counts.items():
            suite.set(key, str(value))
            totals[key] += value
    for key in ("tests", "failures", "errors"):
        root.set(key, str(totals[key]))
    root.set("time", f"{total_time:.3f}")
    return bytes(ET.tostring(root, encoding="utf-8", xml_declaration=True))

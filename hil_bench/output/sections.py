"""The typed sections of a ``Report``: timing, contact switch, faults, detections, replay.

They live in the output layer because ``Report`` holds them; the checks, the
fault injection and the runner build them where the data is produced. Each
has ``to_json``/``from_json`` whose keys (and their order) are report.json's,
so the document is the one readers (and ``report.schema.json``) know.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Stats:
    """Percentiles, maximum and mean of one measured quantity (its unit is the key's)."""

    p50: float
    p99: float
    p999: float
    max: float
    mean: float

    def to_json(self) -> dict[str, float]:
        return {
            "p50": self.p50,
            "p99": self.p99,
            "p999": self.p999,
            "max": self.max,
            "mean": self.mean,
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any] | None) -> Stats | None:
        return None if doc is None else cls(**doc)


def _stats(s: Stats | None) -> dict[str, float] | None:
    return None if s is None else s.to_json()


@dataclass(frozen=True)
class Lateness:
    """Lateness against the ideal schedule of one periodic loop (``checks.timing``)."""

    lateness_us: Stats | None
    missed_deadlines: int
    period_us_measured: Stats | None

    def to_json(self) -> dict[str, Any]:
        return {
            "lateness_us": _stats(self.lateness_us),
            "missed_deadlines": self.missed_deadlines,
            "period_us_measured": _stats(self.period_us_measured),
        }


@dataclass(frozen=True)
class FloorReference:
    """The concurrent bare sleep loop's lateness over the loop's span (``run.floor``)."""

    kind: str
    policy: str
    priority: int
    cycles: int
    lateness: Lateness

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "policy": self.policy,
            "priority": self.priority,
            "cycles": self.cycles,
            **self.lateness.to_json(),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any] | None) -> FloorReference | None:
        if doc is None:
            return None
        return cls(
            doc["kind"],
            doc["policy"],
            doc["priority"],
            doc["cycles"],
            Lateness(
                Stats.from_json(doc["lateness_us"]),
                doc["missed_deadlines"],
                Stats.from_json(doc["period_us_measured"]),
            ),
        )


@dataclass(frozen=True)
class TimingSummary:
    """The report's ``timing``: the lateness figures are None in lock-step (no schedule).

    Both factors are simulated seconds per wall second: ``realtime_factor`` over the run's
    whole ``wall_s`` (from before the writers start to the stop, set-up and bring-up
    included), ``loop_realtime_factor`` over the loop alone (first cycle to last), so that
    a lock-step loop's speed is not hidden by the writers' and the DSP's start-up."""

    cycles: int
    period_us: int
    lateness: Lateness | None
    latency_us: Stats | None
    round_trip_us: Stats | None
    compute_us: Stats | None
    loop_us: Stats | None
    dsp_max_cmd_interval_us: int | None
    reference: FloorReference | None
    wall_s: float
    realtime_factor: float | None
    loop_realtime_factor: float | None = None

    def to_json(self) -> dict[str, Any]:
        lat = self.lateness
        return {
            "cycles": self.cycles,
            "period_us": self.period_us,
            **(
                lat.to_json()
                if lat is not None
                else {"lateness_us": None, "missed_deadlines": None, "period_us_measured": None}
            ),
            "latency_us": _stats(self.latency_us),
            "round_trip_us": _stats(self.round_trip_us),
            "compute_us": _stats(self.compute_us),
            "loop_us": _stats(self.loop_us),
            "dsp_max_cmd_interval_us": self.dsp_max_cmd_interval_us,
            "reference": None if self.reference is None else self.reference.to_json(),
            "wall_s": self.wall_s,
            "realtime_factor": self.realtime_factor,
            "loop_realtime_factor": self.loop_realtime_factor,
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> TimingSummary:
        missed = doc["missed_deadlines"]
        return cls(
            doc["cycles"],
            doc["period_us"],
            None
            if missed is None
            else Lateness(
                Stats.from_json(doc["lateness_us"]),
                missed,
                Stats.from_json(doc["period_us_measured"]),
            ),
            Stats.from_json(doc["latency_us"]),
            Stats.from_json(doc["round_trip_us"]),
            Stats.from_json(doc["compute_us"]),
            Stats.from_json(doc["loop_us"]),
            doc["dsp_max_cmd_interval_us"],
            FloorReference.from_json(doc["reference"]),
            doc["wall_s"],
            doc["realtime_factor"],
            doc.get("loop_realtime_factor"),  # absent from reports written before it
        )


@dataclass(frozen=True)
class SwitchEvent:
    """One controller mode switch (position -> torque or back)."""

    t_s: float
    dof: str
    from_mode: str
    to_mode: str
    torque_nmm: float

    def to_json(self) -> dict[str, Any]:
        return {
            "t_s": self.t_s,
            "dof": self.dof,
            "from": self.from_mode,
            "to": self.to_mode,
            "torque_nmm": self.torque_nmm,
        }


@dataclass(frozen=True)
class ContactLoss:
    """One contact loss the controller detected."""

    t_s: float
    dof: str
    torque_nmm: float


@dataclass(frozen=True)
class SwitchSummary:
    """The report's ``switch``: the measures are None when there was no switch to measure."""

    count: int
    events: list[SwitchEvent]
    max_jump_nmm: float | None
    overshoot_pct: float | None
    settling_time_s: float | None
    contact_lost: bool
    contact_loss_events: list[ContactLoss]

    def to_json(self) -> dict[str, Any]:
        return {
            "count": self.count,
            "events": [e.to_json() for e in self.events],
            "max_jump_nmm": self.max_jump_nmm,
            "overshoot_pct": self.overshoot_pct,
            "settling_time_s": self.settling_time_s,
            "contact_lost": self.contact_lost,
            "contact_loss_events": [
                {"t_s": e.t_s, "dof": e.dof, "torque_nmm": e.torque_nmm}
                for e in self.contact_loss_events
            ],
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> SwitchSummary:
        return cls(
            doc["count"],
            [
                SwitchEvent(e["t_s"], e["dof"], e["from"], e["to"], e["torque_nmm"])
                for e in doc["events"]
            ],
            doc["max_jump_nmm"],
            doc["overshoot_pct"],
            doc["settling_time_s"],
            doc["contact_lost"],
            [ContactLoss(**e) for e in doc["contact_loss_events"]],
        )


@dataclass(frozen=True)
class FaultSeen:
    """A fault the DSP reported (its status's fault name) and when it was first seen."""

    name: str
    t_s: float


@dataclass(frozen=True)
class InjectedFault:
    """What one injected fault did: when it hit, who detected it, the errors it caused.

    ``detail``, ``samples_affected`` and ``frames_affected`` are None where they do
    not apply (and then absent from the JSON); the ``detected_*`` details exist
    only when ``detected``."""

    index: int
    kind: str
    target: str
    params: dict[str, Any]  # the fault kind's own parameters (they differ per kind)
    at_s: float
    until_s: float | None
    instant: bool
    injected: bool
    injected_cycle: int | None
    injected_t_s: float | None
    detected: bool
    worst_position_error_deg: float | None
    worst_torque_error_nmm: float | None
    error_window_s: tuple[float, float]
    reaction: str
    detail: str | None = None
    samples_affected: int | None = None
    frames_affected: int | None = None
    detected_cycle: int | None = None
    detected_by: str | None = None
    detected_t_s: float | None = None
    detected_after_cycles: int | None = None
    detection: str | None = None
    also_detected: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "index": self.index,
            "kind": self.kind,
            "target": self.target,
            "params": self.params,
            "at_s": self.at_s,
            "until_s": self.until_s,
            "instant": self.instant,
        }
        # emulator faults carry detail (+ samples); bus faults frames (+ a flood's detail)
        if self.frames_affected is None:
            _put(d, "detail", self.detail)
            _put(d, "samples_affected", self.samples_affected)
        else:
            _put(d, "samples_affected", self.samples_affected)
            d["frames_affected"] = self.frames_affected
            _put(d, "detail", self.detail)
        d.update(
            injected=self.injected,
            injected_cycle=self.injected_cycle,
            injected_t_s=self.injected_t_s,
            detected=self.detected,
            detected_cycle=self.detected_cycle,
        )
        if self.detected:
            d.update(
                detected_t_s=self.detected_t_s,
                detected_after_cycles=self.detected_after_cycles,
                detected_by=self.detected_by,
                detection=self.detection,
                also_detected=self.also_detected,
            )
        else:
            d["detected_by"] = self.detected_by
        d.update(
            worst_position_error_deg=self.worst_position_error_deg,
            worst_torque_error_nmm=self.worst_torque_error_nmm,
            error_window_s=list(self.error_window_s),
            reaction=self.reaction,
        )
        return d

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> InjectedFault:
        a, b = doc["error_window_s"]
        return cls(
            **{k: doc[k] for k in _FAULT_REQUIRED if k != "error_window_s"},
            error_window_s=(a, b),
            **{k: doc[k] for k in _FAULT_OPTIONAL if k in doc},
        )


_FAULT_FIELDS = tuple(InjectedFault.__dataclass_fields__)
_FAULT_OPTIONAL = _FAULT_FIELDS[_FAULT_FIELDS.index("detail") :]
_FAULT_REQUIRED = _FAULT_FIELDS[: _FAULT_FIELDS.index("detail")]


def _put(d: dict[str, Any], key: str, value: object) -> None:
    if value is not None:
        d[key] = value


@dataclass(frozen=True)
class Detection:
    """One named detection (``checks.plausibility``) over the run: how often, first when."""

    cycles: int
    occurrences: int
    first_cycle: int
    first_t_s: float
    first_detail: str


@dataclass(frozen=True)
class ReplayInfo:
    """A replay's recorded against recomputed actuator commands (``bus.replay``)."""

    recorded: int
    recomputed: int
    compared: int
    max_difference_nmm: float


__all__ = [
    "ContactLoss",
    "Detection",
    "FaultSeen",
    "FloorReference",
    "InjectedFault",
    "Lateness",
    "ReplayInfo",
    "Stats",
    "SwitchEvent",
    "SwitchSummary",
    "TimingSummary",
]

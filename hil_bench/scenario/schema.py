"""Scenarios: the typed schema of ``scenarios/*.yaml``, loading, overrides, validation.

A scenario is validated completely before anything runs (Drake's typed
scenario dataclasses are the model). The key names are a user-facing
contract. Every error names the file, the line and the key path, and the CLI
turns it into exit code 2, never a traceback.

Overrides (``--set KEY.PATH=VALUE``) are applied to the raw document before
validation, so they are checked exactly like the file; the value is read as
YAML (``--set seed=3``, ``--set expect.faults=[watchdog]``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import (
    BeforeValidator,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    model_validator,
)

from firmware_emulator.dsp import DspConfig
from firmware_emulator.params import PlantParams
from hil_bench.control.params import TORQUE_SEGMENT_TAGS, ControllerParams, KeyedProblems
from hil_bench.core.declared import (
    MAX_RUN_S,
    MIN_DURATION_S,
    Declared,
    form_tag,
    param,
    section,
)
from hil_bench.core.transmission import JOINT_RANGE_DEG
from hil_bench.core.yamlsource import (
    KeyPath,
    Located,
    YamlSourceError,
    load_file,
    load_text,
    load_value,
)
from hil_bench.scenario.faults import FAULT_KINDS, FaultSpec
from hil_bench.scenario.plausibility import DetectionName, PlausibilityParams

JOINTS = ("abduction", "flexion")


class ScenarioError(Exception):
    """An invalid scenario: one message, each line ``file:line: key.path: problem``."""


# -- shared bounds (every float is finite and bounded; Declared refuses NaN and inf) -----

#: Angles in a reference: one half-turn either way; the joint ranges are checked after.
ANGLE_DEG = 180.0
_ANGLE_DOC = "within ±180 deg (then checked against the joint's range)"
#: Torque limits of expectations: 10x the sensors' ±1500 N·mm; a larger one checks nothing.
TORQUE_LIMIT_NMM = 15_000.0
#: Time limits of expectations in us: 10 s, far beyond any 1 kHz loop's cycle.
TIME_LIMIT_US = 10_000_000.0
#: CAN FD's data phase tops out at 8 Mbit/s; 10 Mbit/s leaves room, a larger rate is a typo.
MAX_BITRATE = 10_000_000

RunTime = Annotated[float, Field(ge=0, le=MAX_RUN_S)]

_FROM_DEG: Any = param(
    None,
    unit="deg",
    ge=-ANGLE_DEG,
    le=ANGLE_DEG,
    doc="omitted: where the previous one ended; " + _ANGLE_DOC,
)
_SEGMENT_DURATION: Any = param(
    None,
    unit="s",
    ge=MIN_DURATION_S,
    le=MAX_RUN_S,
    doc="omitted: to the end of the run; at most a run's length",
)


def _angle_limit(doc: str) -> Any:
    return param(None, unit="deg", ge=0, le=360, doc=f"{doc}; one turn at most")


def _torque_limit(doc: str) -> Any:
    return param(
        None, unit="N·mm", ge=0, le=TORQUE_LIMIT_NMM, doc=f"{doc}; 10x the sensor range at most"
    )


def _time_limit_us(doc: str) -> Any:
    return param(None, unit="us", ge=0, le=TIME_LIMIT_US, doc=f"{doc}; 10 s at most")


# -- reference segments ---------------------------------------------------------------


class Hold(Declared):
    """Hold a constant angle."""

    hold_deg: float = param(..., unit="deg", ge=-ANGLE_DEG, le=ANGLE_DEG, doc=_ANGLE_DOC)
    duration_s: float | None = _SEGMENT_DURATION


class Ramp(Declared):
    """Move at constant speed, then hold ``to_deg``."""

    from_deg: float | None = _FROM_DEG
    to_deg: float = param(..., unit="deg", ge=-ANGLE_DEG, le=ANGLE_DEG, doc=_ANGLE_DOC)
    speed_deg_s: float = param(..., unit="deg/s", gt=0, le=2000, doc="constant speed")
    duration_s: float | None = _SEGMENT_DURATION


class Profile(Declared):
    """A smooth move to ``to_deg`` in ``duration_s`` (minimum-jerk or cosine)."""

    from_deg: float | None = _FROM_DEG
    to_deg: float = param(..., unit="deg", ge=-ANGLE_DEG, le=ANGLE_DEG, doc=_ANGLE_DOC)
    duration_s: float = param(
        ...,
        unit="s",
        ge=MIN_DURATION_S,
        le=MAX_RUN_S,
        doc="duration of the move; at least 1 us (shorter divides the speed by ~0)",
    )
    profile: Literal["min_jerk", "cosine"] = param("min_jerk", unit="", doc="shape of the move")


class Sine(Declared):
    """``offset + amplitude·sin(2π f t + phase)``, t from the start of the segment."""

    sine_amplitude_deg: float = param(
        ..., unit="deg", ge=0, le=ANGLE_DEG, doc="amplitude; " + _ANGLE_DOC
    )
    sine_frequency_hz: float = param(..., unit="Hz", gt=0, le=100, doc="frequency")
    offset_deg: float = param(0.0, unit="deg", ge=-ANGLE_DEG, le=ANGLE_DEG, doc=_ANGLE_DOC)
    phase_deg: float = param(
        0.0, unit="deg", ge=-360, le=360, doc="phase at the segment's start; one turn either way"
    )
    duration_s: float | None = _SEGMENT_DURATION


_SEGMENT_FORMS = (
    ("hold", "hold_deg", Hold),
    ("ramp", "speed_deg_s", Ramp),
    ("sine", "sine_amplitude_deg", Sine),
    ("profile", "to_deg", Profile),
)


def _segment_tag(value: Any) -> str | None:
    return form_tag(value, _SEGMENT_FORMS)


Segment = Annotated[
    Annotated[Hold, Tag("hold")]
    | Annotated[Ramp, Tag("ramp")]
    | Annotated[Profile, Tag("profile")]
    | Annotated[Sine, Tag("sine")],
    Discriminator(
        _segment_tag,
        custom_error_type="segment_form",
        custom_error_message=(
            "a segment is one of {hold_deg}, {to_deg, speed_deg_s}, "
            "{to_deg, duration_s, profile} or {sine_amplitude_deg, sine_frequency_hz}"
        ),
    ),
]
SEGMENT_TAGS = {"hold", "ramp", "profile", "sine"}


def _hold_zero() -> list[Hold | Ramp | Profile | Sine]:
    return [Hold(hold_deg=0.0)]


class ReferenceSpec(Declared):
    """Segments per joint, in degrees, played one after another."""

    abduction: list[Segment] = Field(default_factory=lambda: _hold_zero(), min_length=1)
    flexion: list[Segment] = Field(default_factory=lambda: _hold_zero(), min_length=1)


# -- expectations ---------------------------------------------------------------------


class SwitchExpect(Declared):
    count: int | None = param(
        None, unit="", ge=0, le=1_000_000, doc="exact number of position->torque switches"
    )
    time_s: tuple[RunTime, RunTime] | None = param(
        None, unit="s", doc="window of the first switch, within the run"
    )
    max_jump_nmm: float | None = _torque_limit("joint command jump")
    settle_band_pct: float = param(5.0, unit="%", gt=0, le=100, doc="settling band around target")
    settle_time_s: float | None = param(
        None, unit="s", gt=0, le=MAX_RUN_S, doc="time into the band after switch, within the run"
    )
    max_overshoot_pct: float | None = param(
        None, unit="%", ge=0, le=1000, doc="torque overshoot; 10x the target at most"
    )
    contact_lost: bool = param(False, unit="", doc="whether losing contact is the expected outcome")


class TrackingExpect(Declared):
    joint1_position_rmse_deg: float | None = _angle_limit("whole run")
    joint1_position_mae_deg: float | None = _angle_limit("whole run, max |e|")
    joint2_torque_rmse_nmm: float | None = _torque_limit("contact window")
    joint2_torque_mae_nmm: float | None = _torque_limit("contact window")
    joint1_torque_variation_nmm: float | None = _torque_limit("max-min")


class TimingExpect(Declared):
    p99_lateness_us: float | None = _time_limit_us("realtime only")
    max_lateness_us: float | None = _time_limit_us("realtime only")
    max_missed_deadlines: int | None = param(
        None, unit="cycles", ge=0, le=round(MAX_RUN_S * 4000), doc="realtime only; a run's cycles"
    )
    p99_compute_us: float | None = _time_limit_us("host compute, both modes")
    p99_lateness_vs_floor: float | None = param(
        None,
        unit="ratio",
        gt=0,
        le=1000,
        doc="realtime only: p99 lateness / the concurrent floor's p99; passes on a loaded "
        "machine when the bench adds no jitter of its own; above 1000x it judges nothing",
    )
    max_lateness_vs_floor: float | None = param(
        None,
        unit="ratio",
        gt=0,
        le=1000,
        doc="realtime only: max lateness / the concurrent floor's max; above 1000x it judges "
        "nothing",
    )
    floor_resolution_us: float = param(
        50.0,
        unit="us",
        gt=0,
        le=100_000,
        doc="ratios divide by at least this: below it a sleep loop's lateness is wake-up noise "
        "(cyclictest under SCHED_FIFO here: p99 69-79 us)",
    )


class DetectionExpect(Declared):
    """A named detection that must happen, ``within_cycles`` of the latest fault's start."""

    name: DetectionName
    within_cycles: int | None = param(
        None, unit="cycles", ge=0, le=1_000_000, doc="omitted: expect.detect_within_cycles"
    )


def _detection_entry(value: Any) -> Any:
    return {"name": value} if isinstance(value, str) else value


class RideThroughExpect(Declared):
    """The run must reach its end; errors while a fault lasts (and 0.1 s after) are bounded."""

    max_position_error_deg: float | None = _angle_limit("position-controlled DoFs")
    max_torque_error_nmm: float | None = _torque_limit("torque-controlled DoFs, T_d - T_ext")


FAULT_EXPECT_NAMES = ("watchdog", "joint_limit", "over_torque", "e2e", "internal")


class Expect(Declared):
    switch: SwitchExpect | None = None
    tracking: TrackingExpect | None = None
    timing: TimingExpect | None = None
    faults: list[Literal["watchdog", "joint_limit", "over_torque", "e2e", "internal"]] = Field(
        default_factory=list, description="DSP faults that are expected; any other fails the run"
    )
    safe_stop_ms: float | None = param(
        None,
        unit="ms",
        gt=0,
        le=60_000,
        doc="an expected fault must have the motors off within this time (a minute at most)",
    )
    detections: list[Annotated[DetectionExpect, BeforeValidator(_detection_entry)]] = Field(
        default_factory=list,
        description="named detections (hil_bench.checks.plausibility) that must occur: a name "
        "or {name, within_cycles}",
    )
    detect_within_cycles: int | None = param(
        None, unit="cycles", ge=0, le=1_000_000, doc="bound for detections given by name only"
    )
    ride_through: RideThroughExpect | None = None
    host_stop: bool = param(
        False,
        unit="",
        doc="the host's own safe stop (hold limit reached, DSP left ENABLED) is the expected end",
    )

    def detection_list(self) -> list[DetectionExpect]:
        return list(self.detections)


def _yaml_off(value: Any) -> Any:
    return "off" if value is False else value  # YAML 1.1 reads a bare off as false


class RealtimeSettings(Declared):
    """``host.realtime``: the OS scheduling a real-time loop asks for (``--rt`` layers on top)."""

    request: Annotated[Literal["off", "try", "require"], BeforeValidator(_yaml_off)] = param(
        "off",
        unit="",
        doc="off; try (say once what the OS refused, go on); require (exit 2 if refused)",
    )
    policy: Literal["fifo", "rr"] = param("fifo", unit="", doc="SCHED_FIFO or SCHED_RR")
    priority: int = param(
        80,
        unit="",
        ge=1,
        le=98,
        doc="cyclictest's -p 80 gave p99 69-79 us here; 99 is left to the kernel's own threads",
    )
    loop_cpu: int | None = param(
        None, unit="", ge=0, le=4095, doc="CPU for the host loop; omitted: the last allowed CPU"
    )
    emulator_cpu: int | None = param(
        None,
        unit="",
        ge=0,
        le=4095,
        doc="CPU for a child emulator; omitted: another allowed CPU than the loop's",
    )
    mlock: bool = param(True, unit="", doc="mlockall: no page faults in the loop")
    rttime_limit_ms: float = param(
        200.0,
        unit="ms",
        ge=10,
        le=10_000,
        doc="RLIMIT_RTTIME: CPU the loop may burn under SCHED_FIFO without blocking before it "
        "is demoted (a 1 kHz loop blocks every period; this only stops a runaway spin)",
    )
    tick_clearance: bool = param(
        True,
        unit="",
        doc="place the loop's deadlines (and the floor's) where the kernel's scheduler tick "
        "does not fall on them; false: where ENABLE puts them (to see what the tick costs)",
    )


class HostSettings(Declared):
    """The runner's own limits."""

    max_missing_cycles: int = param(
        5,
        unit="cycles",
        ge=1,
        le=10_000,
        doc="hold the last valid measurement at most this many cycles, then stop safely",
    )
    plausibility: PlausibilityParams = section(doc="the host's plausibility checks")
    enable_timeout_ms: float = param(
        500.0,
        unit="ms",
        gt=0,
        le=60_000,
        doc="wait for READY/ENABLED; a DSP silent for a minute is not coming",
    )
    stop_timeout_ms: float = param(
        200.0,
        unit="ms",
        gt=0,
        le=10_000,
        doc="wait for the DSP after disable; longer leaves a hand unconfirmed for too long",
    )
    torque_window_after_switch_s: float = param(
        0.3,
        unit="s",
        ge=0,
        le=MAX_RUN_S,
        doc="joint 2 torque errors are computed from switch + this to the end (within the run)",
    )
    reference_floor_max_s: float = param(
        10.0,
        unit="s",
        gt=0,
        le=3600,
        doc="unused since the reference floor runs alongside the whole run; kept so existing "
        "scenarios load",
    )
    answer_timeout_ms: float = param(
        100.0,
        unit="ms",
        gt=0,
        le=10_000,
        doc="lock-step with a peer in another process: wall time to wait for the answers",
    )
    torque_limit_nmm: float = param(
        750.0,
        unit="N·mm",
        gt=0,
        le=1600,
        doc="host-side actuator command limit, independent of the controller",
    )
    joint_limit_margin_deg: float = param(
        2.0,
        unit="deg",
        ge=0,
        le=20,
        doc="host-side: a joint this far outside its range aborts the run (before the DSP's 3)",
    )
    realtime: RealtimeSettings = section(doc="real-time scheduling")


class BusSection(Declared):
    interface: str = param("virtual", unit="", doc="python-can interface")
    channel: str | None = param(None, unit="", doc="python-can channel")
    bitrate: int | None = param(
        None,
        unit="bit/s",
        gt=0,
        le=MAX_BITRATE,
        doc="bit rate; CAN FD's data phase tops out at 8 Mbit/s",
    )
    args: dict[str, Any] = Field(default_factory=dict, description="extra interface options")


class Scenario(Declared):
    name: str = Field(..., pattern=r"^[A-Za-z0-9_.-]+$", max_length=80)
    description: str = ""
    duration_s: float = param(
        ..., unit="s", gt=0, le=MAX_RUN_S, doc="simulated or wall time; an hour at most"
    )
    period_us: int = param(1000, unit="us", ge=250, le=20_000, doc="control period")
    mode: Literal["lockstep", "realtime"] = "lockstep"
    seed: int = param(0, unit="", ge=0, le=2**32 - 1, doc="sensor noise and fault seed")
    controller: ControllerParams = section(doc="the controller")
    reference: ReferenceSpec = section(doc="the joints' references")
    plant: PlantParams = section(doc="the plant")
    dsp: DspConfig = section(doc="the emulated DSP")
    host: HostSettings = section(doc="the host runner")
    bus: BusSection | None = None
    faults: list[FaultSpec] = Field(default_factory=list)
    expect: Expect = section(doc="the checks")

    @property
    def cycles(self) -> int:
        return round(self.duration_s * 1e6 / self.period_us)

    @model_validator(mode="after")
    def _cross_checks(self) -> Scenario:
        problems: list[tuple[KeyPath, str]] = []
        for joint, (lo, hi) in zip(JOINTS, JOINT_RANGE_DEG, strict=True):
            segs = getattr(self.reference, joint)
            problems += _check_segments(joint, segs, lo, hi, _initial_of(self.plant, joint))
        sw = self.expect.switch
        if sw is not None and sw.time_s is not None:
            a, b = sw.time_s
            if not (0 <= a < b <= self.duration_s):
                problems.append(
                    (
                        ("expect", "switch", "time_s"),
                        f"impossible switch window [{a}, {b}] for a {self.duration_s} s run",
                    )
                )
        if self.controller.contact.then and sw is not None:
            for key in ("max_overshoot_pct", "settle_time_s"):
                if getattr(sw, key) is not None:
                    problems.append(
                        (
                            ("expect", "switch", key),
                            "measured against a constant target: not defined with a desired-"
                            "torque profile (controller.contact.then)",
                        )
                    )
        for i, f in enumerate(self.faults):
            start = f.start_s(self.period_us)
            if start >= self.duration_s:
                key = "at_s" if f.at_s is not None else "at_cycle"
                problems.append((("faults", i, key), f"starts at {start:g} s, after the run ends"))
            if f.target == "plant" and "plate" in f.kind_name() and not self.plant.plate.enabled:
                problems.append((("faults", i, "kind"), "there is no plate (plant.plate.enabled)"))
        if problems:
            raise _CrossCheckError(problems)
        return self


class _CrossCheckError(KeyedProblems):
    """The scenario's cross-checks, with key paths from the document's top."""


def _initial_of(plant: PlantParams, joint: str) -> float | None:
    value: float | None = getattr(plant.initial, f"{joint}_deg")
    return value


def _check_segments(
    joint: str, segs: list[Any], lo: float, hi: float, initial: float | None
) -> list[tuple[KeyPath, str]]:
    out: list[tuple[KeyPath, str]] = []
    for i, seg in enumerate(segs):
        path: KeyPath = ("reference", joint, i)
        values: list[tuple[str, float]] = []
        if isinstance(seg, Hold):
            values.append(("hold_deg", seg.hold_deg))
        elif isinstance(seg, Ramp | Profile):
            if seg.from_deg is not None:
                values.append(("from_deg", seg.from_deg))
            elif i == 0 and initial is None:
                out.append(
                    ((*path, "from_deg"), "the first segment needs from_deg (or set plant.initial)")
                )
            values.append(("to_deg", seg.to_deg))
        elif isinstance(seg, Sine):
            values.append(("offset_deg", seg.offset_deg + seg.sine_amplitude_deg))
            values.append(("offset_deg", seg.offset_deg - seg.sine_amplitude_deg))
        for key, v in values:
            if not lo <= v <= hi:
                out.append(
                    ((*path, key), f"{v:g} deg is outside the {joint} range [{lo:g}, {hi:g}]")
                )
                break
        endless = isinstance(seg, Hold | Ramp | Sine) and seg.duration_s is None
        if endless and i < len(segs) - 1:
            out.append(
                (path, "this segment lasts to the end of the run; the ones after it never play")
            )
    return out


# -- references as arrays -------------------------------------------------------------


def _seg_start(seg: Any, prev_end: float) -> float:
    if isinstance(seg, Hold):
        return float(seg.hold_deg)
    if isinstance(seg, Ramp | Profile):
        return float(seg.from_deg) if seg.from_deg is not None else prev_end
    return float(seg.offset_deg + seg.sine_amplitude_deg * math.sin(math.radians(seg.phase_deg)))


def sample_reference(
    segs: list[Any], t_s: npt.NDArray[np.float64], initial: float | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Position (deg) and velocity (deg/s) of one joint's segments at times ``t_s``."""
    pos = np.empty_like(t_s)
    vel = np.zeros_like(t_s)
    start_t = 0.0
    prev_end = initial if initial is not None else _seg_start(segs[0], 0.0)
    assigned = np.zeros(t_s.shape, dtype=bool)
    for i, seg in enumerate(segs):
        last = i == len(segs) - 1
        dur = seg.duration_s
        end_t = math.inf if (dur is None or last) else start_t + dur
        mask = (t_s >= start_t) & (t_s < end_t) & ~assigned
        tau = t_s[mask] - start_t
        p0 = _seg_start(seg, prev_end)
        if isinstance(seg, Hold):
            pos[mask], vel[mask] = p0, 0.0
            end_value = p0
        elif isinstance(seg, Ramp):
            d = seg.to_deg - p0
            move_s = abs(d) / seg.speed_deg_s
            frac = np.clip(tau / move_s, 0.0, 1.0) if move_s > 0 else np.ones_like(tau)
            pos[mask] = p0 + d * frac
            vel[mask] = np.where(tau < move_s, math.copysign(seg.speed_deg_s, d), 0.0)
            end_value = seg.to_deg
        elif isinstance(seg, Profile):
            d = seg.to_deg - p0
            s = np.clip(tau / seg.duration_s, 0.0, 1.0)
            inside = tau < seg.duration_s
            if seg.profile == "min_jerk":
                pos[mask] = p0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
                vel[mask] = np.where(
                    inside, d * (30 * s**2 - 60 * s**3 + 30 * s**4) / seg.duration_s, 0.0
                )
            else:
                pos[mask] = p0 + d * 0.5 * (1 - np.cos(np.pi * s))
                vel[mask] = np.where(
                    inside, d * 0.5 * np.pi * np.sin(np.pi * s) / seg.duration_s, 0.0
                )
            end_value = seg.to_deg
        else:
            w = 2 * math.pi * seg.sine_frequency_hz
            ph = math.radians(seg.phase_deg)
            pos[mask] = seg.offset_deg + seg.sine_amplitude_deg * np.sin(w * tau + ph)
            vel[mask] = seg.sine_amplitude_deg * w * np.cos(w * tau + ph)
            end_t_local = dur if dur is not None else 0.0
            end_value = seg.offset_deg + seg.sine_amplitude_deg * math.sin(w * end_t_local + ph)
        assigned |= mask
        prev_end = float(end_value)
        start_t = end_t
        if math.isinf(start_t):
            break
    return pos, vel


def reference_arrays(
    scenario: Scenario, cycles: int | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``(t_s, position_deg[N, 2], velocity_deg_s[N, 2])`` for every cycle of the run."""
    n = scenario.cycles if cycles is None else cycles
    t = np.arange(n + 1, dtype=np.float64) * (scenario.period_us * 1e-6)
    pos = np.empty((n + 1, 2))
    vel = np.empty((n + 1, 2))
    for j, joint in enumerate(JOINTS):
        pos[:, j], vel[:, j] = sample_reference(
            getattr(scenario.reference, joint), t, _initial_of(scenario.plant, joint)
        )
    return t, pos, vel


def initial_joint_deg(scenario: Scenario) -> tuple[float, float]:
    """Where the plant starts: ``plant.initial`` if given, else the references at t = 0."""
    _, pos, _ = reference_arrays(scenario, cycles=0)
    out = []
    for j, joint in enumerate(JOINTS):
        given = _initial_of(scenario.plant, joint)
        out.append(float(given) if given is not None else float(pos[0, j]))
    return out[0], out[1]


# -- loading --------------------------------------------------------------------------


def _set_path(doc: dict[str, Any], dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    node: Any = doc
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        key: str | int = (
            int(part) if part.lstrip("-").isdigit() and isinstance(node, list) else part
        )
        if isinstance(node, list):
            if not isinstance(key, int) or not -len(node) <= key < len(node):
                raise ScenarioError(f"--set {dotted}: {part!r} is not an index of the list")
            if last:
                node[key] = value
            else:
                node = node[key]
            continue
        if not isinstance(node, dict):
            raise ScenarioError(f"--set {dotted}: {'.'.join(parts[:i])} is not a mapping")
        if last:
            node[key] = value
        else:
            if node.get(key) is None:
                node[key] = {}
            node = node[key]


def parse_override(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise ScenarioError(f"--set {text!r}: expected KEY.PATH=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not p for p in key.split(".")):
        raise ScenarioError(f"--set {text!r}: empty key")
    try:
        value = load_value(raw, f"--set {key}") if raw.strip() else None
    except YamlSourceError as exc:
        raise ScenarioError(str(exc)) from None
    return key, value


def _format_loc(loc: tuple[Any, ...]) -> KeyPath:
    """Drop pydantic's union tags and wrapper names from an error location."""
    return tuple(
        p
        for p in loc
        if not (
            isinstance(p, str)
            and (p in SEGMENT_TAGS or p in TORQUE_SEGMENT_TAGS or p in FAULT_KINDS or "[" in p)
        )
    )


def _errors(exc: ValidationError, located: Located, overridden: dict[str, str]) -> list[str]:
    lines: list[str] = []
    for err in exc.errors():
        ctx_err = err.get("ctx", {}).get("error")
        path = _format_loc(tuple(err["loc"]))
        if isinstance(ctx_err, KeyedProblems):
            for sub, msg in ctx_err.problems:
                lines.append(_line(located, (*path, *sub), msg, overridden))
            continue
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            from hil_bench.scenario.keys import did_you_mean  # keys reads this schema

            msg = "unknown key" + did_you_mean(".".join(map(str, path)))
        elif err["type"] == "fault_kind" and isinstance(err.get("input"), dict):
            kind = err["input"].get("kind")
            if kind is None:
                msg = "required key is missing; one of " + ", ".join(FAULT_KINDS)
            else:
                msg = f"unknown fault kind {kind!r}; one of " + ", ".join(FAULT_KINDS)
            path = (*path, "kind")
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        if err["type"] == "missing":
            msg = "required key is missing"
        lines.append(_line(located, path, msg, overridden))
    return list(dict.fromkeys(lines))


def _key_text(key: str | int) -> str:
    """A key as it reads in a message: odd keys (empty, blanks, control characters) quoted."""
    text = str(key)
    if isinstance(key, int) or (text and text.isprintable() and text.strip() == text):
        return text
    return repr(text)


def _line(located: Located, path: KeyPath, msg: str, overridden: dict[str, str]) -> str:
    dotted = ".".join(map(_key_text, path)) or "<top level>"
    for key, text in overridden.items():
        if dotted == key or dotted.startswith(key + "."):
            return f"--set {text}: {dotted}: {msg}"
    line = located.line_of(path)
    where = f"{located.source}:{line}" if line is not None else located.source
    return f"{where}: {dotted}: {msg}"


def load_located(located: Located, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    data = located.data
    if data is None:
        raise ScenarioError(f"{located.source}: the file is empty")
    if not isinstance(data, dict):
        raise ScenarioError(
            f"{located.source}:1: a scenario is a mapping of keys, not a {type(data).__name__}"
        )
    overridden: dict[str, str] = {}
    for text in overrides:
        key, value = parse_override(text)
        _set_path(data, key, value)
        overridden[key] = text
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError("\n".join(_errors(exc, located, overridden))) from None


def load_scenario(path: Path | str, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load and validate a scenario file; raises ``ScenarioError`` with file:line: key: msg."""
    try:
        located = load_file(path)
    except YamlSourceError as exc:
        raise ScenarioError(str(exc)) from None
    return load_located(located, overrides)


def load_scenario_text(
    text: str, source: str = "<text>", overrides: list[str] | tuple[str, ...] = ()
) -> Scenario:
    try:
        located = load_text(text, source)
    except YamlSourceError as exc:
        raise ScenarioError(str(exc)) from None
    return load_located(located, overrides)


def scenario_paths(paths: list[Path]) -> list[Path]:
    """Expand directories to the ``*.yaml`` files in them, sorted."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            out += sorted(p.glob("*.yaml")) + sorted(p.glob("*.yml"))
        else:
            out.append(p)
    return out


#: The override keys of the paper's stability map (plate stiffness × integral gain).
KE_KEY = "plant.plate.stiffness_nmm_per_deg"
KFI_KEY = "controller.gains.kfi_per_sample"

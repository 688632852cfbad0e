"""The frames of the finger bus as typed dataclasses, and one declarative spec per frame.

A ``FrameSpec`` names the DBC message, the dataclass and, field by field,
which signals carry the field and how a value that does not fit is treated
(``Rule``). Everything else (signal positions, scaling, ranges, the E2E data
ID) comes from the DBC when ``hil_bench.bus.codec.Contract`` loads it, and the
fast path, the cantools oracle and the decoders are all derived from these
specs, so the mapping is written once.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, fields
from typing import ClassVar, Literal

from hil_bench.core.frozen import quick_init

Pair = tuple[float, float]


class DspState(enum.IntEnum):
    """The DSP state machine (DBC value table DSP_STATUS.State)."""

    BOOT = 0
    READY = 1
    ENABLED = 2
    FAULT = 3


class Fault(enum.IntFlag):
    """DSP fault bits (DSP_STATUS.Fault*)."""

    NONE = 0
    WATCHDOG = 1
    JOINT_LIMIT = 2
    OVER_TORQUE = 4
    E2E = 8
    INTERNAL = 16


#: Report names of the fault bits, as used in scenarios' ``expect.faults``.
FAULT_NAMES: dict[Fault, str] = {
    Fault.WATCHDOG: "watchdog",
    Fault.JOINT_LIMIT: "joint_limit",
    Fault.OVER_TORQUE: "over_torque",
    Fault.E2E: "e2e",
    Fault.INTERNAL: "internal",
}


def fault_names(faults: Fault) -> list[str]:
    """The report names of the bits set in ``faults``."""
    return [name for bit, name in FAULT_NAMES.items() if faults & bit]


class DspRequest(enum.IntEnum):
    """Host requests to the state machine (DBC value table DSP_CONTROL.Request)."""

    NONE = 0
    ENABLE = 1
    DISABLE = 2
    RESET_FAULT = 3


class SensorStatus(enum.IntFlag):
    """Torque-sensor status bits (JOINT_TORQUES.Sensor*)."""

    OK = 0
    SENSOR1_FAULT = 1
    SENSOR2_FAULT = 2
    SENSOR1_SATURATED = 4
    SENSOR2_SATURATED = 8


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """HOST -> DSP every period: actuator torque commands (N·mm, actuator output)."""

    MESSAGE: ClassVar[str] = "ACTUATOR_CMD"
    torque_nmm: Pair
    mode: tuple[int, int] = (0, 0)
    counter: int = 0


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class Encoders:
    """DSP -> HOST every period: actuator-side angles answering command ``cmd_counter``."""

    MESSAGE: ClassVar[str] = "ENCODERS"
    actuator_deg: Pair
    cmd_counter: int
    counter: int = 0


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class JointTorques:
    """DSP -> HOST every period: link-side joint torque sensors."""

    MESSAGE: ClassVar[str] = "JOINT_TORQUES"
    torque_nmm: Pair
    status: SensorStatus
    cmd_counter: int
    counter: int = 0


@dataclass(frozen=True, slots=True)
class DspStatus:
    """DSP -> HOST every 10 ms of DSP time and on each state change."""

    MESSAGE: ClassVar[str] = "DSP_STATUS"
    state: DspState
    faults: Fault
    rejected_frames: int
    last_cmd_counter: int
    max_cmd_interval_us: int
    counter: int = 0


@dataclass(frozen=True, slots=True)
class DspControl:
    """HOST -> DSP on demand: enable, disable, reset fault."""

    MESSAGE: ClassVar[str] = "DSP_CONTROL"
    request: DspRequest
    counter: int = 0


Frame = ActuatorCommand | Encoders | JointTorques | DspStatus | DspControl


class Check(enum.Enum):
    """The outcome of receiving one frame."""

    OK = "ok"
    BAD_CRC = "bad_crc"
    BAD_DLC = "bad_dlc"
    REPEATED_COUNTER = "repeated_counter"
    SKIPPED_COUNTER = "skipped_counter"
    UNKNOWN_ID = "unknown_id"
    NOT_FOR_US = "not_for_us"  # a frame this node itself sends (udp_multicast echoes them)
    BAD_FRAME = "bad_frame"  # remote, error or FD frame where a classic data frame is due

    # Counted per frame in a dict (``Receiver.counts``, also by the compiled receiver):
    # Enum's own ``__hash__`` is Python code hashing the member's name, called on every
    # count. Members are singletons compared by identity, so the identity hash is as
    # good, and it is C.
    __hash__ = object.__hash__


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class Received:
    """A classified frame: ``frame`` is set only when ``check`` is OK."""

    check: Check
    arbitration_id: int
    frame: Frame | None = None
    lost: int = 0  # frames missed before this one (counter gap within the tolerance)
    timestamp: float = 0.0


# -- the specs -------------------------------------------------------------------


class Rule(enum.Enum):
    """What the encoder does with a field value, before the signal's own scaling."""

    #: A physical float: clamped to the signal's DBC range, each clamp counted in
    #: ``Sender.clamped`` (cantools would pass it inside the raw width, raise beyond).
    CLAMP = "clamp"
    #: An integer that wraps (counters, totals): ``int(value & mask)`` of the signal width.
    WRAP = "wrap"
    #: An integer that saturates at the signal's raw range (a longest interval).
    SATURATE = "saturate"
    #: An integer code (a state, a request): ``int(value)``; wider than the signal raises
    #: ``OverflowError``, as cantools does.
    EXACT = "exact"


#: How a field maps onto signals: one signal, a pair (a tuple of two), or flag bits
#: (an ``IntFlag``, one 1-bit signal per bit, least significant first).
Shape = Literal["scalar", "pair", "bits"]


@dataclass(frozen=True, slots=True)
class FieldMap:
    """One dataclass field and the signal(s) that carry it."""

    field: str
    shape: Shape
    signals: tuple[str, ...]
    rule: Rule
    #: The decoded value's type: ``float``, ``int`` or the enum/flag class.
    kind: type


def scalar(field: str, signal: str, rule: Rule, kind: type = int) -> FieldMap:
    return FieldMap(field, "scalar", (signal,), rule, kind)


def pair(field: str, signals: tuple[str, str], rule: Rule, kind: type = float) -> FieldMap:
    return FieldMap(field, "pair", signals, rule, kind)


def bits(field: str, signals: tuple[str, ...], flag: type[enum.IntFlag]) -> FieldMap:
    return FieldMap(field, "bits", signals, Rule.WRAP, flag)


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """One DBC message as one dataclass: its fields, in the dataclass's order, then the counter.

    The E2E signals (``E2E_CRC`` in byte 0, ``E2E_Counter`` in the low nibble
    of byte 1) are common to every frame and not listed; the counter is the
    dataclass's last field, ``counter``. The E2E data ID is the message's DBC
    attribute ``E2EDataId`` (``hil_bench.bus.e2e``).
    """

    frame_type: type[Frame]
    fields: tuple[FieldMap, ...]

    @property
    def message(self) -> str:
        return self.frame_type.MESSAGE

    @property
    def signals(self) -> tuple[str, ...]:
        """The mapped signals, in field order (the E2E signals excluded)."""
        return tuple(s for f in self.fields for s in f.signals)

    def __post_init__(self) -> None:
        names = [f.name for f in fields(self.frame_type)]
        if names != [*(f.field for f in self.fields), "counter"]:
            raise TypeError(f"{self.message}: spec fields do not match {names}")


_T = ("Torque1", "Torque2")

SPECS: tuple[FrameSpec, ...] = (
    FrameSpec(
        ActuatorCommand,
        (
            pair("torque_nmm", _T, Rule.CLAMP),
            pair("mode", ("ModeAbduction", "ModeFlexion"), Rule.WRAP, int),
        ),
    ),
    FrameSpec(
        Encoders,
        (
            pair("actuator_deg", ("Angle1", "Angle2"), Rule.CLAMP),
            scalar("cmd_counter", "CmdCounter", Rule.WRAP),
        ),
    ),
    FrameSpec(
        JointTorques,
        (
            pair("torque_nmm", _T, Rule.CLAMP),
            bits(
                "status",
                ("Sensor1Fault", "Sensor2Fault", "Sensor1Saturated", "Sensor2Saturated"),
                SensorStatus,
            ),
            scalar("cmd_counter", "CmdCounter", Rule.WRAP),
        ),
    ),
    FrameSpec(
        DspStatus,
        (
            scalar("state", "State", Rule.EXACT, DspState),
            bits(
                "faults",
                (
                    "FaultWatchdog",
                    "FaultJointLimit",
                    "FaultOverTorque",
                    "FaultE2E",
                    "FaultInternal",
                ),
                Fault,
            ),
            scalar("rejected_frames", "RejectedFrames", Rule.WRAP),
            scalar("last_cmd_counter", "LastCmdCounter", Rule.WRAP),
            scalar("max_cmd_interval_us", "MaxCmdInterval", Rule.SATURATE),
        ),
    ),
    FrameSpec(DspControl, (scalar("request", "Request", Rule.EXACT, DspRequest),)),
)

SPEC_BY_TYPE: dict[type[Frame], FrameSpec] = {s.frame_type: s for s in SPECS}
FRAME_TYPES: tuple[type[Frame], ...] = tuple(s.frame_type for s in SPECS)

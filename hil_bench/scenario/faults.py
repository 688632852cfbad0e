"""The schema of a scenario's ``faults:`` section (what ``hil_bench.faults`` injects).

Each fault is scheduled by time (``at_s``) or by cycle (``at_cycle``) from the
first cycle of the control loop, lasts ``duration_s`` (omitted: to the end of
the run) and has its own parameters. Faults are injected where they would
happen on a real bench, never by branches in the controller:

- ``host``: the host loop itself (``host_stall``), in ``hil_bench.run.runner``;
- ``bus``: a ``can.BusABC`` wrapper between the runner and the bus
  (``hil_bench.faults.bus``), in either direction;
- ``sensor``, ``firmware``, ``plant``: inside the emulated DSP
  (``firmware_emulator.faults``), so they need the in-process emulator; the
  emulator declares these kinds itself (``firmware_emulator.fault_kinds``).

Every kind is one pydantic model with ``extra="forbid"``, so an unknown key, a
wrong type or an out-of-range value is a validation error with its key path
(``faults.2.percent: ...``), like everything else in a scenario.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import Discriminator, Tag, ValidationInfo, field_validator, model_validator

from firmware_emulator.fault_kinds import (
    EMULATOR_FAULT_TYPES,
    DspReset,
    EncoderFrozen,
    EncoderGlitch,
    FrictionChange,
    PlateMove,
    PlateRemove,
    SpuriousFault,
    TorqueNoise,
    TorqueOffset,
    TorqueSaturated,
    TorqueStuck,
    WatchdogShortened,
)
from hil_bench.bus.codec import FAULT_NAMES, contract
from hil_bench.core.declared import param
from hil_bench.core.scheduled import ScheduledFault, Target

_Fault = ScheduledFault
Direction = Literal["to_host", "to_dsp", "both"]


# -- host ---------------------------------------------------------------------------


class HostStall(_Fault):
    """The host loop stops (no commands sent, nothing received) for ``duration_s``."""

    kind: Literal["host_stall"]


# -- bus ----------------------------------------------------------------------------

_TO_HOST = {"ENCODERS", "JOINT_TORQUES", "DSP_STATUS"}
_TO_DSP = {"ACTUATOR_CMD", "DSP_CONTROL"}


class _BusFault(_Fault):
    target: ClassVar[Target] = "bus"

    direction: Direction = param(
        "to_host", unit="", doc="to_host: frames the DSP sends; to_dsp: frames the host sends"
    )
    messages: list[str] | None = param(
        None, unit="", doc="DBC message names to affect (omitted: every frame in the direction)"
    )

    @field_validator("messages")
    @classmethod
    def _known_messages(cls, value: list[str] | None, info: ValidationInfo) -> list[str] | None:
        if value is None:
            return None
        if not value:
            raise ValueError("an empty list affects nothing; omit messages for all frames")
        known = set(contract().messages)
        direction = info.data.get("direction", "to_host")
        for name in value:
            if name not in known:
                raise ValueError(f"unknown message {name!r}; the DBC has {sorted(known)}")
            if direction == "to_host" and name in _TO_DSP:
                raise ValueError(f"{name} is sent by the host; use direction: to_dsp or both")
            if direction == "to_dsp" and name in _TO_HOST:
                raise ValueError(f"{name} is sent by the DSP; use direction: to_host or both")
        return value

    def frame_ids(self) -> frozenset[int] | None:
        if self.messages is None:
            return None
        by_name = contract().messages
        return frozenset(int(by_name[n].frame_id) for n in self.messages)


class BusDrop(_BusFault):
    """Drop the first ``count`` matching frames, or each one with probability ``percent``."""

    kind: Literal["bus_drop"]
    count: int | None = param(None, unit="frames", ge=1, le=1_000_000, doc="drop this many")
    percent: float | None = param(None, unit="%", gt=0, le=100, doc="drop each with this chance")

    @model_validator(mode="after")
    def _count_or_percent(self) -> BusDrop:
        if (self.count is None) == (self.percent is None):
            raise ValueError("give exactly one of count or percent")
        return self


class BusDelay(_BusFault):
    """Hold every matching frame back by ``delay_ms`` (later frames may overtake it)."""

    kind: Literal["bus_delay"]
    delay_ms: float = param(..., unit="ms", gt=0, le=10_000, doc="added latency")


class BusDuplicate(_BusFault):
    """Send every matching frame twice (or only the first ``count``)."""

    kind: Literal["bus_duplicate"]
    count: int | None = param(None, unit="frames", ge=1, le=1_000_000, doc="omitted: all")


class BusReorder(_BusFault):
    """Swap each consecutive pair of matching frames (the first is held until the second)."""

    kind: Literal["bus_reorder"]


class BusCorrupt(_BusFault):
    """XOR one payload byte of matching frames (the E2E CRC then fails)."""

    kind: Literal["bus_corrupt"]
    byte: int = param(2, unit="", ge=0, le=7, doc="payload byte (modulo the frame's length)")
    xor: int = param(0x01, unit="", ge=1, le=255, doc="bits to flip")
    count: int | None = param(None, unit="frames", ge=1, le=1_000_000, doc="omitted: all")


class BusStaleCounter(_BusFault):
    """Re-send matching frames with the previous alive counter and a valid CRC."""

    kind: Literal["bus_stale_counter"]
    count: int | None = param(None, unit="frames", ge=1, le=1_000_000, doc="omitted: all")


class BusWrongDlc(_BusFault):
    """Truncate or zero-pad matching frames to ``dlc`` bytes."""

    kind: Literal["bus_wrong_dlc"]
    dlc: int = param(7, unit="bytes", ge=0, le=8, doc="wrong length (if equal: one less)")
    count: int | None = param(None, unit="frames", ge=1, le=1_000_000, doc="omitted: all")


class BusFlood(_BusFault):
    """Frames with an id outside the DBC at ``rate_hz``, seen by the host, the DSP or both.

    A real 1 Mbit/s bus carries at most ≈7 400 eight-byte frames a second; the
    ``virtual`` bus has no bandwidth, so higher rates test the software only.
    """

    kind: Literal["bus_flood"]
    direction: Direction = param("both", unit="", doc="who receives the flood")
    rate_hz: float = param(..., unit="Hz", gt=0, le=100_000, doc="flood frames per second")
    arbitration_id: int = param(0x001, unit="", ge=0, le=0x7FF, doc="an id not in the DBC")
    dlc: int = param(8, unit="bytes", ge=0, le=8, doc="flood frame length")

    @field_validator("arbitration_id")
    @classmethod
    def _unknown_id(cls, value: int) -> int:
        if value in contract().ids:
            name = contract().ids[value].name
            raise ValueError(f"0x{value:03X} is {name} in the DBC; a flood uses an unknown id")
        return value

    @field_validator("messages")
    @classmethod
    def _no_messages(cls, value: list[str] | None) -> list[str] | None:
        if value is not None:
            raise ValueError("a flood sends its own frames; messages does not apply")
        return value


class BusSilence(_BusFault):
    """Nothing passes in either direction (bus-off as seen from the host)."""

    kind: Literal["bus_silence"]
    direction: Direction = param("both", unit="", doc="which direction goes silent")


# -- the union ------------------------------------------------------------------------

FAULT_TYPES: tuple[type[_Fault], ...] = (
    HostStall,
    BusDrop,
    BusDelay,
    BusDuplicate,
    BusReorder,
    BusCorrupt,
    BusStaleCounter,
    BusWrongDlc,
    BusFlood,
    BusSilence,
    *EMULATOR_FAULT_TYPES,  # the emulator owns its kinds (firmware_emulator.fault_kinds)
)
FAULT_KINDS: dict[str, type[_Fault]] = {t.kind_name(): t for t in FAULT_TYPES}
BUS_FAULTS = tuple(t for t in FAULT_TYPES if t.target == "bus")
EMULATOR_FAULTS = EMULATOR_FAULT_TYPES
assert set(FAULT_NAMES.values()) == {"watchdog", "joint_limit", "over_torque", "e2e", "internal"}


def _fault_tag(value: Any) -> str | None:
    if isinstance(value, dict):
        kind = value.get("kind")
        return kind if isinstance(kind, str) else None  # unknown: pydantic names the tag
    if isinstance(value, _Fault):
        return value.kind_name()
    return None


FaultSpec = Annotated[
    Annotated[HostStall, Tag("host_stall")]
    | Annotated[BusDrop, Tag("bus_drop")]
    | Annotated[BusDelay, Tag("bus_delay")]
    | Annotated[BusDuplicate, Tag("bus_duplicate")]
    | Annotated[BusReorder, Tag("bus_reorder")]
    | Annotated[BusCorrupt, Tag("bus_corrupt")]
    | Annotated[BusStaleCounter, Tag("bus_stale_counter")]
    | Annotated[BusWrongDlc, Tag("bus_wrong_dlc")]
    | Annotated[BusFlood, Tag("bus_flood")]
    | Annotated[BusSilence, Tag("bus_silence")]
    | Annotated[EncoderGlitch, Tag("encoder_glitch")]
    | Annotated[EncoderFrozen, Tag("encoder_frozen")]
    | Annotated[TorqueStuck, Tag("torque_stuck")]
    | Annotated[TorqueSaturated, Tag("torque_saturated")]
    | Annotated[TorqueOffset, Tag("torque_offset")]
    | Annotated[TorqueNoise, Tag("torque_noise")]
    | Annotated[DspReset, Tag("dsp_reset")]
    | Annotated[SpuriousFault, Tag("spurious_fault")]
    | Annotated[WatchdogShortened, Tag("watchdog_shortened")]
    | Annotated[PlateMove, Tag("plate_move")]
    | Annotated[PlateRemove, Tag("plate_remove")]
    | Annotated[FrictionChange, Tag("friction_change")],
    Discriminator(
        _fault_tag,
        custom_error_type="fault_kind",
        custom_error_message="a fault is a mapping with `kind:`, one of " + ", ".join(FAULT_KINDS),
    ),
]
"""One entry of ``faults:``: any of ``FAULT_TYPES``, chosen by ``kind``."""

AnyFault = (
    HostStall
    | BusDrop
    | BusDelay
    | BusDuplicate
    | BusReorder
    | BusCorrupt
    | BusStaleCounter
    | BusWrongDlc
    | BusFlood
    | BusSilence
    | EncoderGlitch
    | EncoderFrozen
    | TorqueStuck
    | TorqueSaturated
    | TorqueOffset
    | TorqueNoise
    | DspReset
    | SpuriousFault
    | WatchdogShortened
    | PlateMove
    | PlateRemove
    | FrictionChange
)

__all__ = [
    "BUS_FAULTS",
    "EMULATOR_FAULTS",
    "FAULT_KINDS",
    "FAULT_TYPES",
    "AnyFault",
    "FaultSpec",
    "HostStall",
]

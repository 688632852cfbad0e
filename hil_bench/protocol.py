"""The typed codec for the finger bus: frames <-> dataclasses, counters and CRC.

This is the only module that touches raw bytes or arbitration ids; host and
emulator both use it, so the DBC in ``dbc/`` stays the single contract between
them (as it would be between a host PC and real firmware).

E2E protection follows AUTOSAR profile 2 (CRC in byte 0, alive counter in the
low nibble of byte 1, CRC-8 0x2F over bytes 1.. plus a data-ID byte chosen by
the counter); the data ID of each message comes from the DBC attribute
``E2EDataId``. The CRC is anycrc's C implementation of CRC8-AUTOSAR (0.3 µs a
frame; ``cantools.autosar.end_to_end.compute_profile2_crc`` computes the same
value in 6.5 µs, and the tests check the two agree), because six CRCs per
1 ms cycle with the cantools helper cost a third of the lock-step budget. A ``Sender`` owns the
transmit counters; a ``Receiver`` owns the receive counters and classifies every
frame. Neither ever raises on bad input: a bad frame is a status, not an
exception, so garbage on the bus cannot crash either side.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import anycrc
import can
import cantools

Pair = tuple[float, float]

#: The packaged copy of ``dbc/finger_base_joint.dbc`` (a link to it in the source tree).
DBC_PATH = Path(__file__).with_name("data") / "finger_base_joint.dbc"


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


@dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """HOST -> DSP every period: actuator torque commands (N·mm, actuator output)."""

    MESSAGE: ClassVar[str] = "ACTUATOR_CMD"
    torque_nmm: Pair
    mode: tuple[int, int] = (0, 0)
    counter: int = 0


@dataclass(frozen=True, slots=True)
class Encoders:
    """DSP -> HOST every period: actuator-side angles answering command ``cmd_counter``."""

    MESSAGE: ClassVar[str] = "ENCODERS"
    actuator_deg: Pair
    cmd_counter: int
    counter: int = 0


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
FRAME_TYPES: tuple[type[Frame], ...] = (
    ActuatorCommand,
    Encoders,
    JointTorques,
    DspStatus,
    DspControl,
)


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


@dataclass(frozen=True, slots=True)
class Received:
    """A classified frame: ``frame`` is set only when ``check`` is OK."""

    check: Check
    arbitration_id: int
    frame: Frame | None = None
    lost: int = 0  # frames missed before this one (counter gap within the tolerance)
    timestamp: float = 0.0


class Contract:
    """The DBC loaded once: messages by name and id, their E2E data IDs, senders."""

    def __init__(self, path: Path | str = DBC_PATH) -> None:
        self.path = Path(path)
        db = cantools.database.load_file(str(self.path), strict=True)
        if not isinstance(db, cantools.database.can.Database):
            raise ValueError(f"{self.path}: not a CAN database")
        self.db: cantools.database.can.Database = db
        self.by_name = {m.name: m for m in self.db.messages}
        self.by_id = {m.frame_id: m for m in self.db.messages}
        self.data_id: dict[int, int] = {}
        for m in self.db.messages:
            attr = m.dbc.attributes.get("E2EDataId") if m.dbc is not None else None
            self.data_id[m.frame_id] = int(attr.value) if attr is not None else 0
        self.type_by_name: dict[str, type[Frame]] = {t.MESSAGE: t for t in FRAME_TYPES}
        missing = set(self.type_by_name) - set(self.by_name)
        if missing:
            raise ValueError(f"{self.path}: DBC lacks messages {sorted(missing)}")

    def frame_id(self, frame_type: type[Frame]) -> int:
        return int(self.by_name[frame_type.MESSAGE].frame_id)

    def sent_by(self, node: str) -> set[int]:
        """Arbitration ids of the messages ``node`` transmits."""
        return {m.frame_id for m in self.db.messages if node in m.senders}

    def crc(self, frame_id: int, payload: bytes | bytearray, counter: int) -> int:
        """Profile 2 CRC: over bytes 1.. and the data ID chosen by ``counter``."""
        data_id = (self.data_id[frame_id] + counter) & 0xFF
        return int(_CRC8_AUTOSAR.calc(bytes(payload[1:]) + bytes((data_id,))))


_CRC8_AUTOSAR = anycrc.Model("CRC8-AUTOSAR")
_CONTRACT: Contract | None = None


def contract() -> Contract:
    """The packaged contract, loaded once per process."""
    global _CONTRACT
    if _CONTRACT is None:
        _CONTRACT = Contract()
    return _CONTRACT


def _clamp(value: float, lo: float, hi: float) -> tuple[float, bool]:
    if value < lo:
        return lo, True
    if value > hi:
        return hi, True
    return value, False


class Sender:
    """Encodes typed frames for one node; owns its alive counters.

    Values outside the DBC range are clamped and counted in ``clamped`` (cantools
    would silently pass values inside the raw width and raise beyond it).
    """

    def __init__(self, node: str, contract_: Contract | None = None) -> None:
        self.contract = contract_ or contract()
        self.node = node
        self._counters: dict[int, int] = {}
        self.clamped = 0
        c = self.contract
        self._messages = {t: c.by_name[t.MESSAGE] for t in FRAME_TYPES}
        self._ranges: dict[tuple[type[Frame], str], tuple[float, float]] = {}
        for t, m in self._messages.items():
            for s in m.signals:
                lo = s.minimum if s.minimum is not None else float("-inf")
                hi = s.maximum if s.maximum is not None else float("inf")
                self._ranges[(t, s.name)] = (float(lo), float(hi))
        self._signals: dict[type[Frame], Callable[[Any], dict[str, float]]] = {
            ActuatorCommand: self._cmd_signals,
            Encoders: self._enc_signals,
            JointTorques: self._trq_signals,
            DspStatus: self._status_signals,
            DspControl: self._control_signals,
        }

    def last_counter(self, frame_type: type[Frame]) -> int:
        """The counter used by the last frame of this type (-1 before the first)."""
        fid = self.contract.frame_id(frame_type)
        if fid not in self._counters:
            return -1
        return (self._counters[fid] - 1) & 0xF

    def _r(self, t: type[Frame], name: str, value: float) -> float:
        lo, hi = self._ranges[(t, name)]
        v, hit = _clamp(value, lo, hi)
        if hit:
            self.clamped += 1
        return v

    def _cmd_signals(self, f: ActuatorCommand) -> dict[str, float]:
        t = ActuatorCommand
        return {
            "ModeAbduction": int(f.mode[0]) & 1,
            "ModeFlexion": int(f.mode[1]) & 1,
            "Torque1": self._r(t, "Torque1", f.torque_nmm[0]),
            "Torque2": self._r(t, "Torque2", f.torque_nmm[1]),
        }

    def _enc_signals(self, f: Encoders) -> dict[str, float]:
        t = Encoders
        return {
            "CmdCounter": f.cmd_counter & 0xF,
            "Angle1": self._r(t, "Angle1", f.actuator_deg[0]),
            "Angle2": self._r(t, "Angle2", f.actuator_deg[1]),
        }

    def _trq_signals(self, f: JointTorques) -> dict[str, float]:
        t = JointTorques
        s = int(f.status)
        return {
            "CmdCounter": f.cmd_counter & 0xF,
            "Torque1": self._r(t, "Torque1", f.torque_nmm[0]),
            "Torque2": self._r(t, "Torque2", f.torque_nmm[1]),
            "Sensor1Fault": s & 1,
            "Sensor2Fault": (s >> 1) & 1,
            "Sensor1Saturated": (s >> 2) & 1,
            "Sensor2Saturated": (s >> 3) & 1,
        }

    def _status_signals(self, f: DspStatus) -> dict[str, float]:
        fl = int(f.faults)
        return {
            "State": int(f.state),
            "FaultWatchdog": fl & 1,
            "FaultJointLimit": (fl >> 1) & 1,
            "FaultOverTorque": (fl >> 2) & 1,
            "FaultE2E": (fl >> 3) & 1,
            "FaultInternal": (fl >> 4) & 1,
            "RejectedFrames": f.rejected_frames & 0xFFFF,
            "LastCmdCounter": f.last_cmd_counter & 0xF,
            "MaxCmdInterval": min(max(int(f.max_cmd_interval_us), 0), 0xFFFF),
        }

    def _control_signals(self, f: DspControl) -> dict[str, float]:
        return {"Request": int(f.request)}

    def encode(self, frame: Frame, *, counter: int | None = None) -> can.Message:
        """Encode ``frame`` with the next alive counter (or a forced one) and its CRC."""
        t = type(frame)
        message = self._messages[t]
        fid = message.frame_id
        if counter is None:
            counter = self._counters.get(fid, 0)
            self._counters[fid] = (counter + 1) & 0xF
        counter &= 0xF
        signals = self._signals[t](frame)
        signals["E2E_CRC"] = 0
        signals["E2E_Counter"] = counter
        payload = bytearray(message.encode(signals, scaling=True, strict=False))
        payload[0] = self.contract.crc(fid, payload, counter)
        return can.Message(arbitration_id=fid, data=payload, is_extended_id=False, is_fd=False)


class Receiver:
    """Checks and decodes frames addressed to one node; owns its receive counters.

    ``max_counter_gap`` is the largest counter step still accepted (1: every
    skipped counter is rejected, as the DSP does; more: lost frames are counted
    in ``Received.lost`` but the frame is used). A rejected counter resyncs, so
    one bad frame costs one frame, not a stream.
    """

    def __init__(
        self, node: str, contract_: Contract | None = None, *, max_counter_gap: int = 1
    ) -> None:
        self.contract = contract_ or contract()
        self.node = node
        self.max_counter_gap = max_counter_gap
        c = self.contract
        self._own = c.sent_by(node)
        self._accepts = {m.frame_id: m for m in c.db.messages if m.frame_id not in self._own}
        self._last: dict[int, int] = {}
        self.counts: dict[Check, int] = dict.fromkeys(Check, 0)
        self._decoders: dict[int, Callable[[dict[str, Any], int], Frame]] = {
            c.frame_id(ActuatorCommand): _dec_cmd,
            c.frame_id(Encoders): _dec_enc,
            c.frame_id(JointTorques): _dec_trq,
            c.frame_id(DspStatus): _dec_status,
            c.frame_id(DspControl): _dec_control,
        }

    @property
    def rejected(self) -> int:
        """Frames rejected (everything but OK and our own echoes)."""
        return sum(n for k, n in self.counts.items() if k not in (Check.OK, Check.NOT_FOR_US))

    def resync(self, frame_type: type[Frame] | None = None) -> None:
        """Forget the receive counter(s), e.g. after the peer rebooted."""
        if frame_type is None:
            self._last.clear()
        else:
            self._last.pop(self.contract.frame_id(frame_type), None)

    def _result(
        self, check: Check, msg: can.Message, frame: Frame | None = None, lost: int = 0
    ) -> Received:
        self.counts[check] += 1
        return Received(check, msg.arbitration_id, frame, lost, msg.timestamp)

    def receive(self, msg: can.Message) -> Received:
        """Classify and decode one frame; never raises."""
        fid = msg.arbitration_id
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            return self._result(Check.BAD_FRAME, msg)
        message = self._accepts.get(fid)
        if message is None:
            return self._result(Check.NOT_FOR_US if fid in self._own else Check.UNKNOWN_ID, msg)
        data = msg.data
        if len(data) != message.length:
            return self._result(Check.BAD_DLC, msg)
        counter = data[1] & 0xF
        if self.contract.crc(fid, data, counter) != data[0]:
            return self._result(Check.BAD_CRC, msg)
        lost = 0
        last = self._last.get(fid)
        self._last[fid] = counter
        if last is not None:
            gap = (counter - last) & 0xF
            if gap == 0:
                return self._result(Check.REPEATED_COUNTER, msg)
            if gap > self.max_counter_gap:
                return self._result(Check.SKIPPED_COUNTER, msg, lost=gap - 1)
            lost = gap - 1
        try:
            values = message.decode(bytes(data), decode_choices=False, scaling=True)
            frame = self._decoders[fid](values, counter)  # type: ignore[arg-type]
        except Exception:  # a CRC-valid frame that still does not decode: reject, count
            return self._result(Check.BAD_FRAME, msg)
        return self._result(Check.OK, msg, frame, lost)


def _dec_cmd(v: dict[str, Any], counter: int) -> ActuatorCommand:
    return ActuatorCommand(
        (float(v["Torque1"]), float(v["Torque2"])),
        (int(v["ModeAbduction"]), int(v["ModeFlexion"])),
        counter,
    )


def _dec_enc(v: dict[str, Any], counter: int) -> Encoders:
    return Encoders((float(v["Angle1"]), float(v["Angle2"])), int(v["CmdCounter"]), counter)


def _dec_trq(v: dict[str, Any], counter: int) -> JointTorques:
    status = SensorStatus(
        int(v["Sensor1Fault"])
        | int(v["Sensor2Fault"]) << 1
        | int(v["Sensor1Saturated"]) << 2
        | int(v["Sensor2Saturated"]) << 3
    )
    return JointTorques(
        (float(v["Torque1"]), float(v["Torque2"])), status, int(v["CmdCounter"]), counter
    )


def _dec_status(v: dict[str, Any], counter: int) -> DspStatus:
    faults = Fault(
        int(v["FaultWatchdog"])
        | int(v["FaultJointLimit"]) << 1
        | int(v["FaultOverTorque"]) << 2
        | int(v["FaultE2E"]) << 3
        | int(v["FaultInternal"]) << 4
    )
    state = int(v["State"])
    if state not in DspState._value2member_map_:
        raise ValueError(f"state {state}")
    return DspStatus(
        DspState(state),
        faults,
        int(v["RejectedFrames"]),
        int(v["LastCmdCounter"]),
        int(v["MaxCmdInterval"]),
        counter,
    )


def _dec_control(v: dict[str, Any], counter: int) -> DspControl:
    return DspControl(DspRequest(int(v["Request"])), counter)

"""The finger DSP's firmware: state machine, command watchdog, E2E checks, frame I/O.

The DSP is written as the firmware would be: it sees frames and the time of
its own clock, and it answers with frames. It owns no bus and reads no clock
(``on_frame`` and ``on_time`` are given ``now_ns``), so the same object runs
in lock-step under a simulated clock and in real time in its own thread or
process (``firmware_emulator.node``).

State machine (ros2_control's lifecycle in firmware terms): BOOT -> READY after
the boot time; READY -> ENABLED on ENABLE; ENABLED -> READY on DISABLE; any ->
FAULT on a watchdog, joint-limit, over-torque or internal fault, with the motors
off; FAULT -> READY on RESET_FAULT. Motors produce torque only while ENABLED.

Time modes:
- lock-step: each valid command advances the plant by exactly one control
  period, so a run is bit-for-bit repeatable for a seed;
- real time: the plant is integrated up to ``now_ns`` in fixed sub-steps
  whenever the DSP is called, so a host that stalls sees the plant keep moving
  under the last command until the watchdog trips.

Invalid frames (bad CRC, repeated or skipped counter, wrong DLC, unknown id)
are rejected and counted, never raised; they do not refresh the watchdog.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import can

from firmware_emulator import plant, sensors
from firmware_emulator.params import PlantParams
from hil_bench.bus import frames
from hil_bench.bus.codec import Receiver, Sender
from hil_bench.core import transmission
from hil_bench.core.declared import Declared, param

Pair = tuple[float, float]
TimeMode = Literal["lockstep", "realtime"]

# Enum members as module constants: on Python 3.11 each ``Enum.MEMBER`` lookup goes
# through the enum class's descriptor, and one command's path made a dozen of them.
_BOOT, _READY = frames.DspState.BOOT, frames.DspState.READY
_ENABLED, _FAULT = frames.DspState.ENABLED, frames.DspState.FAULT
_CHECK_OK, _NOT_FOR_US = frames.Check.OK, frames.Check.NOT_FOR_US
_SENSOR_OK = frames.SensorStatus.OK


class DspConfig(Declared):
    """Firmware settings of the emulated DSP."""

    watchdog_ms: float = param(
        10.0,
        unit="ms",
        gt=0,
        le=10_000,
        doc="No valid command for this long while ENABLED -> FAULT",
    )
    heartbeat_ms: float = param(10.0, unit="ms", gt=0, le=1000, doc="DSP_STATUS period (DBC)")
    boot_ms: float = param(20.0, unit="ms", ge=0, le=10_000, doc="Self-test time in BOOT")
    period_us: int = param(
        1000, unit="us", ge=100, le=100_000, doc="Plant time per command in lock-step"
    )
    over_torque_nmm: float = param(
        1400.0, unit="N·mm", gt=0, le=1600, doc="Joint torque sensor limit; below the 1500 range"
    )
    joint_limit_margin_deg: float = param(
        3.0, unit="deg", ge=0, le=20, doc="How far past a joint range is a joint-limit fault"
    )


class DspEventKind(enum.Enum):
    STATE = "state"
    FAULT = "fault"
    REJECTED = "rejected"


@dataclass(frozen=True, slots=True)
class DspEvent:
    """A state change or fault, for the emulator's log (not sent on the bus)."""

    t_ns: int
    kind: DspEventKind
    detail: str


SensorHook = Callable[[sensors.SensorSample, int], sensors.SensorSample]


@dataclass
class DspCounters:
    commands_applied: int = 0
    frames_sent: int = 0
    rejected: int = 0
    rejected_by: dict[str, int] = field(default_factory=dict)


class Dsp:
    """The emulated finger DSP: call ``on_frame`` per received frame, ``on_time`` often."""

    def __init__(
        self,
        plant_params: PlantParams | None = None,
        config: DspConfig | None = None,
        *,
        seed: int = 0,
        mode: TimeMode = "lockstep",
        now_ns: int = 0,
        initial_joint_deg: Pair = (0.0, 0.0),
    ) -> None:
        self.plant_params = plant_params or PlantParams()
        self.config = config or DspConfig()
        self.mode: TimeMode = mode
        self.sender = Sender("FINGER_DSP")
        self.receiver = Receiver("FINGER_DSP", max_counter_gap=1)
        self.noise = sensors.NoiseSource(seed)
        self.plant_state = plant.initial_state(self.plant_params, initial_joint_deg)
        self.state = _BOOT
        self.faults = frames.Fault.NONE
        self.counters = DspCounters()
        self.events: list[DspEvent] = []
        #: Optional sensor fault injection (issue 7): maps a sample to a faulty one.
        self.sensor_hook: SensorHook | None = None
        #: Optional timed fault injection (issue 7): called first in ``on_time``; the
        #: frames it returns are sent (e.g. the status frame of an injected reset).
        self.time_hook: Callable[[int], list[can.Message]] | None = None
        self._command: Pair = (0.0, 0.0)
        self._boot_ns = now_ns
        self._plant_ns = now_ns
        self._last_cmd_ns: int | None = None
        self._last_cmd_counter = 0
        self._max_interval_us = 0
        self._e2e_since_status = False
        self._next_status_ns = now_ns + self._heartbeat_ns
        self._last_sample: sensors.SensorSample | None = None
        self._chain = sensors.ChainState()
        #: Samples taken but not yet reported, with their plant time in ns
        #: (plant.sensors.delay_cycles, the host↔DSP delay).
        self._pending: deque[tuple[int, sensors.SensorSample]] = deque()
        #: The instant ``on_time`` last ran (every ``on_frame`` runs it first). A second call
        #: at that instant has nothing to do: each timer's condition was settled then, and
        #: no frame arms one that is due at once (a command or ENABLE starts the watchdog).
        self.timers_ns: int | None = None

    # -- configuration -------------------------------------------------
    @property
    def _heartbeat_ns(self) -> int:
        return int(self.config.heartbeat_ms * 1e6)

    @property
    def _period_ns(self) -> int:
        return self.config.period_us * 1000

    @property
    def enabled(self) -> bool:
        return self.state is _ENABLED

    # -- state machine -------------------------------------------------
    def _set_state(
        self, new: frames.DspState, now_ns: int, out: list[can.Message], why: str
    ) -> None:
        if new is self.state:
            return
        self.events.append(
            DspEvent(now_ns, DspEventKind.STATE, f"{self.state.name}->{new.name}: {why}")
        )
        self.state = new
        if new is not _ENABLED:
            self._command = (0.0, 0.0)
        out.append(self._status_frame())

    def _fault(self, bit: frames.Fault, now_ns: int, out: list[can.Message], why: str) -> None:
        self.faults |= bit
        self.events.append(DspEvent(now_ns, DspEventKind.FAULT, f"{bit.name}: {why}"))
        if self.state is _FAULT:
            out.append(self._status_frame())
        else:
            self._set_state(_FAULT, now_ns, out, why)

    def inject_fault(
        self, bit: frames.Fault, now_ns: int, why: str = "injected"
    ) -> list[can.Message]:
        """Raise a fault from outside (fault injection: a spurious fault)."""
        out: list[can.Message] = []
        self._fault(bit, now_ns, out, why)
        return out

    def reset(self, now_ns: int) -> list[can.Message]:
        """A DSP reset: back to BOOT, motors off, counters forgotten; the plant keeps its state."""
        out: list[can.Message] = []
        self.events.append(DspEvent(now_ns, DspEventKind.STATE, f"{self.state.name}->BOOT: reset"))
        self.state = _BOOT
        self.faults = frames.Fault.NONE
        self._command = (0.0, 0.0)
        self._boot_ns = now_ns
        self._last_cmd_ns = None
        self.receiver.resync()
        self.sender = Sender("FINGER_DSP")
        out.append(self._status_frame())
        return out

    # -- frames ---------------------------------------------------------
    def _status_frame(self) -> can.Message:
        faults = self.faults | (frames.Fault.E2E if self._e2e_since_status else frames.Fault.NONE)
        msg = self.sender.encode(
            frames.DspStatus(
                self.state,
                faults,
                self.counters.rejected,
                self._last_cmd_counter,
                self._max_interval_us,
            )
        )
        self._e2e_since_status = False
        self._max_interval_us = 0
        self.counters.frames_sent += 1
        return msg

    def _reject(self, check: frames.Check) -> None:
        self.counters.rejected += 1
        key = check.value
        self.counters.rejected_by[key] = self.counters.rejected_by.get(key, 0) + 1
        if check in (
            frames.Check.BAD_CRC,
            frames.Check.REPEATED_COUNTER,
            frames.Check.SKIPPED_COUNTER,
            frames.Check.BAD_DLC,
        ):
            self._e2e_since_status = True

    def on_frame(self, msg: can.Message, now_ns: int) -> list[can.Message]:
        """Handle one received frame; returns the frames to send (never raises on bad data)."""
        out = self.on_time(now_ns)
        rx = self.receiver.receive(msg)
        if rx.check is _NOT_FOR_US:
            return out  # our own frame echoed back (udp_multicast)
        if rx.check is not _CHECK_OK:
            self._reject(rx.check)
            return out
        frame = rx.frame
        if isinstance(frame, frames.ActuatorCommand):
            self._on_command(frame, now_ns, out)
        elif isinstance(frame, frames.DspControl):
            self._on_control(frame, now_ns, out)
        return out

    def _on_control(self, frame: frames.DspControl, now_ns: int, out: list[can.Message]) -> None:
        req = frame.request
        if req is frames.DspRequest.ENABLE and self.state is _READY:
            self._last_cmd_ns = now_ns  # the watchdog runs from the moment of enabling
            self._set_state(_ENABLED, now_ns, out, "enable requested")
        elif req is frames.DspRequest.DISABLE and self.state is _ENABLED:
            self._set_state(_READY, now_ns, out, "disable requested")
        elif req is frames.DspRequest.RESET_FAULT and self.state is _FAULT:
            self.faults = frames.Fault.NONE
            self._set_state(_READY, now_ns, out, "fault reset requested")
        else:
            out.append(self._status_frame())  # answer a request that changes nothing

    def _on_command(
        self, frame: frames.ActuatorCommand, now_ns: int, out: list[can.Message]
    ) -> None:
        if self.state is _BOOT:
            return
        if self._last_cmd_ns is not None:
            interval_us = (now_ns - self._last_cmd_ns) // 1000
            if interval_us > self._max_interval_us:
                self._max_interval_us = int(interval_us)
        self._last_cmd_ns = now_ns
        self._last_cmd_counter = frame.counter
        if self.state is _ENABLED:
            self._command = frame.torque_nmm
        self.counters.commands_applied += 1
        if self.mode == "lockstep":
            self._step_plant(self._period_ns)
            self._plant_ns = now_ns
        self._check_limits(now_ns, out)
        self._answer(frame.counter, out)

    def _answer(self, cmd_counter: int, out: list[can.Message]) -> None:
        p = self.plant_params.sensors
        sample, self._chain = sensors.read(
            self.plant_state,
            self.noise.next_pair(p.torque_noise_sigma_nmm),
            p,
            self._chain,
            self.config.period_us * 1e-6,
        )
        if self.sensor_hook is not None:
            sample = self.sensor_hook(sample, self._plant_ns)
        if p.delay_cycles:
            # The answer carries the sample of delay_cycles periods ago (the first one until
            # the pipeline has filled): the latency of the DSP's sensor path.
            pending = self._pending
            pending.append((self._plant_ns, sample))
            if self.mode == "lockstep":  # one command, one period of plant time
                while len(pending) > p.delay_cycles + 1:
                    pending.popleft()
            else:
                # Real time: commands need not come every period (a late or stalled host),
                # so the delay is a time: the sample nearest delay_cycles periods old. Counted
                # in answers, the first ones after a pause carried the state from before it,
                # and then the whole pause's motion in one period.
                target_ns = self._plant_ns - p.delay_cycles * self._period_ns
                while len(pending) > 1 and abs(pending[1][0] - target_ns) <= abs(
                    pending[0][0] - target_ns
                ):
                    pending.popleft()
            sample = pending[0][1]
        self._last_sample = sample
        status = _SENSOR_OK
        if sample.saturated[0]:
            status |= frames.SensorStatus.SENSOR1_SATURATED
        if sample.saturated[1]:
            status |= frames.SensorStatus.SENSOR2_SATURATED
        out.append(self.sender.encode(frames.Encoders(sample.actuator_deg, cmd_counter)))
        out.append(
            self.sender.encode(frames.JointTorques(sample.joint_torque_nmm, status, cmd_counter))
        )
        self.counters.frames_sent += 2

    # -- time -----------------------------------------------------------
    def _step_plant(self, dt_ns: int) -> None:
        self.plant_state = plant.step(
            self.plant_state, self._command, self.enabled, dt_ns * 1e-9, self.plant_params
        )

    def _advance_realtime(self, now_ns: int) -> None:
        period = self._period_ns
        while now_ns - self._plant_ns >= period:
            self._step_plant(period)
            self._plant_ns += period
        # A remainder of at least one internal sub-step is integrated too, so a
        # command applies to the plant as it is now, not as it was up to 1 ms ago.
        rest = now_ns - self._plant_ns
        if rest * self.plant_params.substeps >= period:
            self._step_plant(rest)
            self._plant_ns = now_ns

    def _check_limits(self, now_ns: int, out: list[can.Message]) -> None:
        if self.state is not _ENABLED:
            return
        # written out for both joints: this runs for every command
        ps = self.plant_state
        margin = self.config.joint_limit_margin_deg
        (lo1, hi1), (lo2, hi2) = transmission.JOINT_RANGE_DEG
        q1, q2 = ps.joint_deg
        bad = ("abduction", q1) if q1 < lo1 - margin or q1 > hi1 + margin else None
        if bad is None and (q2 < lo2 - margin or q2 > hi2 + margin):
            bad = ("flexion", q2)
        if bad is not None:
            self._fault(frames.Fault.JOINT_LIMIT, now_ns, out, f"{bad[0]} at {bad[1]:.2f} deg")
            return
        limit = self.config.over_torque_nmm
        t1, t2 = ps.link_torque_nmm
        if abs(t1) > limit or abs(t2) > limit:
            name, t = ("joint1", t1) if abs(t1) > limit else ("joint2", t2)
            self._fault(frames.Fault.OVER_TORQUE, now_ns, out, f"{name} torque {t:.0f} N·mm")

    def on_time(self, now_ns: int) -> list[can.Message]:
        """Run the DSP's timers up to ``now_ns``: boot, watchdog, plant (real time), heartbeat."""
        self.timers_ns = now_ns
        out: list[can.Message] = [] if self.time_hook is None else self.time_hook(now_ns)
        if self.mode == "realtime":
            self._advance_realtime(now_ns)
        if self.state is _BOOT and now_ns - self._boot_ns >= self.config.boot_ms * 1e6:
            self.receiver.resync()
            self._set_state(_READY, now_ns, out, "self-test passed")
        if (
            self.state is _ENABLED
            and self._last_cmd_ns is not None
            and now_ns - self._last_cmd_ns > self.config.watchdog_ms * 1e6
        ):
            gap_ms = (now_ns - self._last_cmd_ns) / 1e6
            self._fault(frames.Fault.WATCHDOG, now_ns, out, f"no valid command for {gap_ms:.1f} ms")
        if now_ns >= self._next_status_ns:
            out.append(self._status_frame())
            hb = self._heartbeat_ns
            self._next_status_ns += hb
            if self._next_status_ns <= now_ns:  # after a stall: no burst of stale heartbeats
                self._next_status_ns = now_ns + hb
        return out

    def next_deadline_ns(self) -> int:
        """When ``on_time`` next has something to do (heartbeat or watchdog)."""
        deadline = self._next_status_ns
        if self.state is _ENABLED and self._last_cmd_ns is not None:
            deadline = min(deadline, self._last_cmd_ns + int(self.config.watchdog_ms * 1e6) + 1)
        if self.state is _BOOT:
            deadline = min(deadline, self._boot_ns + int(self.config.boot_ms * 1e6))
        return deadline

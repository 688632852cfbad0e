"""The host's end of the CAN conversation with the DSP: write, poll, await, the latest state.

The link owns the bus, the codec's ``Sender``/``Receiver`` and what the frames
said (the DSP's state and faults, the latest measurement, the frame counters).
It never looks at bytes or ids: the codec (``hil_bench.bus.codec``) does.

Freshness is exact for any hold limit: every command gets a per-run sequence
number, and a measurement answers it only when both its frames echo that
command's alive counter *and* arrive after it was sent. The 4-bit echoed
counter alone repeats every 16 commands, so a frozen measurement would look
fresh again every 16th cycle, and an answer held back 16 cycles would pass
for the answer to the command that reuses its counter if it arrived before
that command was sent. One limit remains, set by the contract: an old answer
that arrives *after* a command with the same 4-bit counter was sent carries
nothing (no timestamp, no wider counter) that tells it from the real answer.
"""

from __future__ import annotations

from collections.abc import Callable

import can

from hil_bench.bus import frames
from hil_bench.bus.canerror import decode_error_frame, explain
from hil_bench.bus.codec import Receiver, Sender
from hil_bench.bus.trafficlog import TrafficLog
from hil_bench.control import Measurement
from hil_bench.core import transmission
from hil_bench.core.clock import Clock
from hil_bench.faults.injection import Injection
from hil_bench.output.trace import EventKind, Recorder

# Enum members as module constants: on Python 3.11 each ``Enum.MEMBER`` lookup goes
# through the enum class's descriptor, many times a global's cost; two a frame here.
_CHECK_OK, _NOT_FOR_US = frames.Check.OK, frames.Check.NOT_FOR_US


class LinkError(Exception):
    """The bus refused a frame, failed under the loop, or went bus-off."""


class Link:
    """See the module docstring; one per run."""

    def __init__(
        self,
        bus: can.BusABC,
        clock: Clock,
        recorder: Recorder,
        inj: Injection,
        *,
        bus_name: str,
        canlog: TrafficLog | None = None,
        t0_ns: int = 0,
    ) -> None:
        self.bus = bus
        self.clock = clock
        self.rec = recorder
        self.inj = inj
        self.bus_name = bus_name
        self.canlog = canlog
        self._t0_ns = t0_ns
        self.sender = Sender("HOST")
        self.receiver = Receiver("HOST", max_counter_gap=3)
        # what the DSP said
        self.dsp_state: frames.DspState | None = None
        self.dsp_faults = frames.Fault.NONE
        self.faults_seen: dict[str, float] = {}
        self.fault_rx_ns: int | None = None
        self.status_count = 0
        self.dsp_intervals_us: list[int] = []
        self.dsp_rejected = 0
        # the latest valid measurement, and which command it answers
        self.meas: Measurement | None = None
        self.meas_rx_ns = 0
        self.meas_seq = 0  # sequence number of the command the latest answer answers
        self.meas_count = 0  # valid measurements taken (``Measurement.sample``)
        self._enc: frames.Encoders | None = None
        self._trq: frames.JointTorques | None = None
        # the latest command
        self.cmd_seq = 0  # commands sent in this run
        self.cmd_counter = -1  # its alive counter, as the DSP will echo it
        self.last_cmd_ns = 0
        self.frames_sent = 0
        self.frames_received = 0
        self.error_frames: dict[str, int] = {}  # CAN error frames by kind (bus.canerror)

    # -- write ----------------------------------------------------------------------------
    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
            self.frames_sent += 1
        except can.CanError as exc:
            raise LinkError(f"cannot send on the bus {self.bus_name}: {explain(exc)}") from exc
        if self.canlog is not None:
            self.canlog.add(msg, is_rx=False, t_s=(self.clock.now_ns() - self._t0_ns) / 1e9)

    def command(self, cmd: frames.ActuatorCommand) -> int:
        """Send one actuator command; returns its sequence number (see ``fresh``)."""
        self._send(self.sender.encode(cmd))
        self.last_cmd_ns = self.clock.now_ns()
        self.cmd_seq += 1
        self.cmd_counter = self.sender.last_counter(frames.ActuatorCommand)
        return self.cmd_seq

    def request(self, request: frames.DspRequest) -> None:
        self._send(self.sender.encode(frames.DspControl(request)))

    # -- read -----------------------------------------------------------------------------
    @property
    def fresh(self) -> bool:
        """Does the latest measurement answer the latest command?"""
        return self.cmd_seq > 0 and self.meas_seq == self.cmd_seq

    def answered(self, seq: int) -> bool:
        return self.meas_seq >= seq

    def _bus_failed(self, exc: can.CanError) -> LinkError:
        """The bus failed under the loop (interface down, gone)."""
        return LinkError(f"CAN bus error on {self.bus_name}: {explain(exc)}")

    def _recv(self, timeout_s: float) -> can.Message | None:
        try:
            return self.bus.recv(timeout_s)
        except can.CanError as exc:
            raise self._bus_failed(exc) from exc

    def poll(self) -> None:
        """Handle every frame already received (three receives a lock-step cycle: the
        bus's ``recv`` is called here directly, ``_recv``'s error wrapping inlined)."""
        recv, handle = self.bus.recv, self.handle
        while True:
            try:
                msg = recv(0.0)
            except can.CanError as exc:
                raise self._bus_failed(exc) from exc
            if msg is None:
                return
            handle(msg)

    def await_answer(self, seq: int, limit_ns: int, now_ns: Callable[[], int]) -> bool:
        """Receive until command ``seq`` is answered or ``now_ns()`` reaches ``limit_ns``."""
        while not self.answered(seq):
            remaining = limit_ns - now_ns()
            if remaining <= 0:
                return False
            m = self._recv(remaining / 1e9)
            if m is not None:
                self.handle(m)
        return True

    def handle(self, msg: can.Message) -> None:
        if msg.is_error_frame:  # the controller's report on the bus, not a frame of the DBC
            self._on_error_frame(msg)
            return
        rx = self.receiver.receive(msg)
        check = rx.check
        if check is _NOT_FOR_US:
            return
        rec = self.rec
        self.frames_received += 1
        if check is not _CHECK_OK or rx.lost:
            self.inj.frame(rx, rec.cycle, rec.t_s)
        if self.canlog is not None:
            self.canlog.add(msg, is_rx=True, t_s=(self.clock.now_ns() - self._t0_ns) / 1e9)
        frame = rx.frame
        if frame is None:
            return
        if isinstance(frame, frames.Encoders):
            self._enc = frame
        elif isinstance(frame, frames.JointTorques):
            self._trq = frame
        elif isinstance(frame, frames.DspStatus):
            self._on_status(frame)
            return
        enc, trq = self._enc, self._trq
        if enc is not None and trq is not None and enc.cmd_counter == trq.cmd_counter:
            meas = Measurement(
                transmission.actuator_to_joint_angle(enc.actuator_deg),
                trq.torque_nmm,
                self.meas_count + 1,
            )
            self._enc = self._trq = None
            if not self.inj.measurement(meas, enc, trq, rec.cycle, rec.t_s):
                return  # implausible: the controller keeps the last valid measurement
            self.meas = meas
            self.meas_count += 1
            self.meas_rx_ns = self.clock.now_ns()
            # Received now, so after every command sent so far: it answers the latest
            # one if it echoes that command's counter, else none that is still open.
            self.meas_seq = self.cmd_seq if enc.cmd_counter == self.cmd_counter else 0

    def _on_error_frame(self, msg: can.Message) -> None:
        err = decode_error_frame(msg)
        if self.canlog is not None:
            self.canlog.add(msg, is_rx=True, t_s=(self.clock.now_ns() - self._t0_ns) / 1e9)
        seen = self.error_frames.get(err.kind, 0)
        self.error_frames[err.kind] = seen + 1
        if seen == 0:  # each kind once as an event; the report counts them all
            self.rec.event(
                EventKind.CAN_ERROR, f"CAN error frame on {self.bus_name}: {err.describe()}", "WARN"
            )
        if err.bus_off:
            raise LinkError(
                f"CAN bus-off on {self.bus_name} ({err.describe()}): this node can no longer "
                "send; the DSP's command watchdog takes the motors off"
            )

    def _on_status(self, st: frames.DspStatus) -> None:
        self.status_count += 1
        rec = self.rec
        if st.state is not self.dsp_state:
            old = self.dsp_state.name if self.dsp_state is not None else None
            rec.dsp_state_event(old, st.state.name, error=st.state is frames.DspState.FAULT)
        self.dsp_state = st.state
        self.dsp_faults = st.faults
        names = frames.fault_names(st.faults)
        if st.faults:
            self.inj.dsp_faults(names, rec.cycle, rec.t_s)
        self.dsp_rejected = st.rejected_frames
        if st.max_cmd_interval_us:
            self.dsp_intervals_us.append(st.max_cmd_interval_us)
        for name in names:
            if name not in self.faults_seen:
                self.faults_seen[name] = rec.t_s
                rec.event(EventKind.FAULT, f"DSP fault: {name}", "ERROR")
        if st.state is frames.DspState.FAULT and self.fault_rx_ns is None:
            self.fault_rx_ns = self.clock.now_ns()


__all__ = ["Link", "LinkError"]

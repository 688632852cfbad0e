"""The emulator on a bus: binds a ``Dsp`` to a ``can.BusABC`` and a clock.

Two ways to drive it, both speaking only CAN frames to the host:
- ``service()`` handles everything waiting on the bus and the timers due now,
  without blocking. In lock-step the runner calls it once per cycle after
  sending its command (the co-operative scheduling of two processors sharing a
  simulated clock), which keeps lock-step deterministic and free of thread
  hand-offs.
- ``run(stop)`` is the real-time loop: block on the bus until the next timer,
  handle, repeat. It runs in a thread (``EmulatorThread``) or as the
  ``firmware-emulator`` process.

In real time the DSP's own timers (the 10 ms heartbeat) run when a command
comes, not at their own instant, while commands come every period: in one
process the DSP thread shares the interpreter lock with the host loop, and a
heartbeat whose phase fell in the host's pre-deadline window held that lock when
the loop woke (its 200 µs spin then ran short, and the cycle was late). The
heartbeat then goes out up to one period late, as a real DSP's task scheduled
after its command interrupt would; the watchdog is never deferred
(``timer_wake_ns``).

Error frames (SocketCAN delivers the controller's reports to every socket) are
counted and logged, never handed to the DSP: firmware sees frames, not them.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import can

from firmware_emulator.dsp import Dsp
from hil_bench.bus.codec import ActuatorCommand, contract
from hil_bench.core.clock import Clock

log = logging.getLogger("firmware_emulator")


COMMAND_SLACK = 1.5  # periods after a command before the DSP wakes on its own


def timer_wake_ns(
    deadline_ns: int, last_command_ns: int | None, period_ns: int, watchdog_ns: int
) -> int:
    """When the real-time loop wakes for the DSP's timers (``deadline_ns``, its next).

    While commands come (one within ``COMMAND_SLACK`` periods), a timer due before the next
    one is expected waits for it, and runs when that command is handled. The watchdog
    (``watchdog_ns`` after the last command) is later than that wake, so it is never
    deferred; with a watchdog that short, nothing is."""
    if last_command_ns is None:
        return deadline_ns
    expected_ns = last_command_ns + int(COMMAND_SLACK * period_ns)
    if watchdog_ns <= expected_ns - last_command_ns:
        return deadline_ns
    return max(deadline_ns, expected_ns)


class EmulatorNode:
    def __init__(self, bus: can.BusABC, dsp: Dsp, clock: Clock) -> None:
        self.bus = bus
        self.dsp = dsp
        self.clock = clock
        self.frames_in = 0
        self.frames_out = 0
        self.send_errors = 0
        self.error_frames = 0
        self._events_logged = 0

    def _frame(self, msg: can.Message) -> list[can.Message]:
        """The DSP's answer to one received frame (none to an error frame)."""
        if msg.is_error_frame:
            self.error_frames += 1
            if self.error_frames == 1:
                # Raw: the emulator stands on the contract alone (hil_bench.bus.canerror decodes).
                log.warning(
                    "CAN error frame on the bus: id 0x%X data %s",
                    msg.arbitration_id,
                    bytes(msg.data).hex(),
                )
            return []
        self.frames_in += 1
        return self.dsp.on_frame(msg, self.clock.now_ns())

    def _send(self, frames: list[can.Message]) -> None:
        for msg in frames:
            try:
                self.bus.send(msg)
                self.frames_out += 1
            except can.CanError:
                self.send_errors += 1

    def _log_events(self) -> None:
        events = self.dsp.events
        while self._events_logged < len(events):
            ev = events[self._events_logged]
            self._events_logged += 1
            log.info("t=%.3f s %s %s", ev.t_ns / 1e9, ev.kind.value, ev.detail)

    def service(self) -> int:
        """Handle every frame waiting and the timers due; never blocks. Returns frames handled.

        The timers run once per instant: in lock-step the clock stands still while the DSP
        has its turn, and the frame just handled ran them (``Dsp.timers_ns``)."""
        handled = 0
        bus = self.bus
        dsp = self.dsp
        while True:
            msg = bus.recv(0.0)
            if msg is None:
                break
            handled += 1
            self._send(self._frame(msg))
        now_ns = self.clock.now_ns()
        if dsp.timers_ns != now_ns:
            self._send(dsp.on_time(now_ns))
        return handled

    def run(self, stop: threading.Event, *, max_wait_s: float = 0.002) -> None:
        """Real-time loop until ``stop`` is set: wait for a frame or the next timer."""
        bus = self.bus
        dsp = self.dsp
        clock = self.clock
        cmd_id = contract().frame_id(ActuatorCommand)
        period_ns = dsp.config.period_us * 1000
        watchdog_ns = int(dsp.config.watchdog_ms * 1e6)
        last_cmd_ns: int | None = None  # while ENABLED: when the last command came
        realtime = dsp.mode == "realtime"  # lock-step timers follow the commands anyway
        while not stop.is_set():
            now_ns = clock.now_ns()
            wake_ns = timer_wake_ns(dsp.next_deadline_ns(), last_cmd_ns, period_ns, watchdog_ns)
            timeout = min(max((wake_ns - now_ns) / 1e9, 0.0), max_wait_s)
            msg = bus.recv(timeout)
            if msg is not None:
                if realtime and msg.arbitration_id == cmd_id and not msg.is_error_frame:
                    last_cmd_ns = clock.now_ns()
                self._send(self._frame(msg))
                if not dsp.enabled:
                    last_cmd_ns = None
            elif last_cmd_ns is not None and clock.now_ns() < wake_ns:
                continue  # woken early (max_wait_s): the deferred timers are not due
            self._send(dsp.on_time(clock.now_ns()))
            if self._events_logged < len(dsp.events):
                self._log_events()

    def run_until(self, done: Callable[[], bool], *, timeout_s: float) -> bool:
        """Keep serving frames and timers until ``done()`` or ``timeout_s`` of clock time."""
        until = self.clock.now_ns() + int(timeout_s * 1e9)
        while not done():
            if self.clock.now_ns() >= until:
                return False
            msg = self.bus.recv(0.001)
            if msg is not None:
                self._send(self._frame(msg))
            self._send(self.dsp.on_time(self.clock.now_ns()))
        self._log_events()
        return True


class EmulatorThread:
    """The node's real-time loop in a daemon thread, stopped and joined on ``close``."""

    def __init__(self, node: EmulatorNode) -> None:
        self.node = node
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="firmware-emulator", daemon=True)

    def _main(self) -> None:
        try:
            self.node.run(self._stop)
        except BaseException as exc:  # surfaced to the runner through ``error``
            self.error = exc

    def start(self) -> EmulatorThread:
        self._thread.start()
        return self

    @property
    def native_id(self) -> int | None:
        """The OS thread id, so a real-time host can give the DSP thread its own policy."""
        return self._thread.native_id

    def close(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)

    def __enter__(self) -> EmulatorThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

"""The in-process DSP's own timers in real time: phased to the commands, never the watchdog.

The DSP thread shares the interpreter lock with the host loop. Its heartbeat timer
had a phase of its own: when it fell in the host's pre-deadline window, the DSP held
the lock as the loop woke, and the cycle was late. A scripted bus plays the host
here, on a ``SimClock``: a wait on the bus is a jump of the clock, not a sleep.
"""

from __future__ import annotations

import threading

import can

from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.node import EmulatorNode, timer_wake_ns
from firmware_emulator.params import PlantParams
from hil_bench.bus import codec
from hil_bench.core.clock import SimClock

US = 1_000
MS = 1_000_000


class ScriptedBus:
    """Delivers ``script`` (time, frame) on time; a wait moves ``clock``; ``stop`` at the end."""

    def __init__(self, clock: SimClock, script: list[tuple[int, can.Message]], end_ns: int):
        self.clock, self.script, self.end_ns = clock, script, end_ns
        self.stop = threading.Event()
        self.sent: list[tuple[int, object]] = []
        self.receiver = codec.Receiver("HOST", max_counter_gap=3)

    def recv(self, timeout: float) -> can.Message | None:
        until = self.clock.now_ns() + int(timeout * 1e9)
        if self.script and self.script[0][0] <= until:
            t, msg = self.script.pop(0)
            self.clock.sleep_until(t)
            return msg
        self.clock.sleep_until(until)
        if until >= self.end_ns:
            self.stop.set()
        return None

    def send(self, msg: can.Message) -> None:
        self.sent.append((self.clock.now_ns(), self.receiver.receive(msg).frame))


def run_dsp(commands_until_ns: int, end_ns: int) -> tuple[ScriptedBus, list[int], Dsp]:
    """A DSP whose heartbeat comes 150 µs before each command (commands at k ms + 300 µs)."""
    clock = SimClock(150 * US)
    host = codec.Sender("HOST")
    script = [(30 * MS, host.encode(codec.ActuatorCommand((0.0, 0.0))))]  # the prime
    script.append((30 * MS + 100 * US, host.encode(codec.DspControl(codec.DspRequest.ENABLE))))
    cmd_times = list(range(31 * MS + 300 * US, commands_until_ns, MS))
    script += [(t, host.encode(codec.ActuatorCommand((0.0, 0.0)))) for t in cmd_times]
    bus = ScriptedBus(clock, script, end_ns)
    dsp = Dsp(PlantParams(), DspConfig(), seed=1, mode="realtime", now_ns=clock.now_ns())
    EmulatorNode(bus, dsp, clock).run(bus.stop)  # type: ignore[arg-type]
    return bus, cmd_times, dsp


def test_while_commands_come_the_heartbeat_goes_out_with_one():
    bus, cmd_times, dsp = run_dsp(200 * MS, 200 * MS)
    assert dsp.enabled
    sent = [t for t, f in bus.sent if isinstance(f, codec.DspStatus)]
    status = [t for t in sent if 32 * MS < t <= cmd_times[-1]]  # while commands come
    assert len(status) >= 15  # one per 10 ms heartbeat: none lost
    assert set(status) <= set(cmd_times)  # each sent as a command was handled
    assert all(0 <= t % (10 * MS) - 150 * US <= MS for t in status)  # at most a period late


def test_the_watchdog_is_never_deferred():
    bus, cmd_times, dsp = run_dsp(100 * MS, 200 * MS)
    assert dsp.state is codec.DspState.FAULT
    fault = [
        t for t, f in bus.sent if isinstance(f, codec.DspStatus) and f.state is codec.DspState.FAULT
    ]
    watchdog_ns = int(DspConfig().watchdog_ms * MS)
    assert fault[0] - cmd_times[-1] <= watchdog_ns + 1


def test_timer_wake_waits_for_the_next_command_but_not_past_the_watchdog():
    assert timer_wake_ns(5 * MS, None, MS, 10 * MS) == 5 * MS  # no commands: its own time
    assert timer_wake_ns(MS + 200 * US, MS, MS, 10 * MS) == MS + 1500 * US  # deferred
    assert timer_wake_ns(4 * MS, MS, MS, 10 * MS) == 4 * MS  # due after the next command
    assert timer_wake_ns(MS + 200 * US, MS, MS, MS) == MS + 200 * US  # watchdog ≤ the wait

"""A firmware-emulator process in lock-step: its DSP's clock follows the host's commands.

The process's wall clock is played by a ``SimClock`` here, so a pause of the host
is a number, not a sleep.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator

import can
import pytest

from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.lockstep import CommandClock, LockstepNode
from firmware_emulator.node import EmulatorNode
from firmware_emulator.params import PlantParams
from hil_bench.bus import codec
from hil_bench.core.clock import Clock, SimClock

MS = 1_000_000


class Host:
    def __init__(self, bus: can.BusABC, node: EmulatorNode, wall: SimClock) -> None:
        self.bus, self.node, self.wall = bus, node, wall
        self.sender = codec.Sender("HOST")
        self.receiver = codec.Receiver("HOST", max_counter_gap=3)
        self.answers = 0

    def send(self, msg: can.Message) -> None:
        self.bus.send(msg)
        self.node.service()
        while (m := self.bus.recv(0.0)) is not None:
            if isinstance(self.receiver.receive(m).frame, codec.Encoders):
                self.answers += 1

    def command(self, *, corrupt: bool = False) -> None:
        msg = self.sender.encode(codec.ActuatorCommand((0.0, 0.0)))
        if corrupt:
            msg.data[0] ^= 0xFF  # a wrong CRC: a command slot, but no valid command
        self.send(msg)

    def enable(self) -> None:
        self.wall.advance(30 * MS)  # boot (20 ms) on the process's own clock
        self.node.service()
        self.command()  # the prime
        self.send(self.sender.encode(codec.DspControl(codec.DspRequest.ENABLE)))
        assert self.node.dsp.state is codec.DspState.ENABLED


def make(node_for: str) -> Iterator[Host]:
    channel = f"ls-{uuid.uuid4().hex[:8]}"
    wall = SimClock(1_000 * MS)
    with (
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as dsp_bus,
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as host_bus,
    ):
        clock: Clock = CommandClock(wall, MS) if node_for == "lockstep" else wall
        dsp = Dsp(PlantParams(), DspConfig(), seed=1, mode="lockstep", now_ns=clock.now_ns())
        node = (
            LockstepNode(dsp_bus, dsp, clock)
            if isinstance(clock, CommandClock)
            else EmulatorNode(dsp_bus, dsp, clock)
        )
        yield Host(host_bus, node, wall)


@pytest.fixture
def host() -> Iterator[Host]:
    yield from make("lockstep")


@pytest.fixture
def wall_host() -> Iterator[Host]:
    yield from make("wall")


def test_a_host_pausing_between_cycles_trips_nothing(host: Host) -> None:
    host.enable()
    for _ in range(5):
        host.command()
    host.wall.advance(500 * MS)  # the host's process pauses: 50 watchdogs of wall time
    host.node.service()
    assert host.node.dsp.state is codec.DspState.ENABLED
    host.command()
    assert host.node.dsp.state is codec.DspState.ENABLED
    assert host.answers == 7  # the prime and six commands, each answered


class SlowWall(SimClock):
    """A wall clock on a machine so slow that every look at it is 11 ms later."""

    def now_ns(self) -> int:
        self.advance(11 * MS)
        return super().now_ns()


def test_enabling_on_a_slow_machine_does_not_trip_the_watchdog() -> None:
    """Handling ENABLE and sending its answer took longer than the watchdog in the guest;
    simulated time must start when ENABLE was handled, not after the answer was sent."""
    channel = f"ls-{uuid.uuid4().hex[:8]}"
    wall = SlowWall(1_000 * MS)
    with (
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as dsp_bus,
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as host_bus,
    ):
        clock = CommandClock(wall, MS)
        dsp = Dsp(PlantParams(), DspConfig(), seed=1, mode="lockstep", now_ns=clock.now_ns())
        host = Host(host_bus, LockstepNode(dsp_bus, dsp, clock), wall)
        host.enable()
        for _ in range(5):
            host.command()
        assert dsp.state is codec.DspState.ENABLED
        assert host.answers == 6


def test_the_same_pause_trips_a_dsp_on_its_wall_clock(wall_host: Host) -> None:
    """Why the lock-step node exists: on the process's wall clock the pause is a fault."""
    host = wall_host
    host.enable()
    host.command()
    host.wall.advance(500 * MS)
    host.node.service()
    assert host.node.dsp.state is codec.DspState.FAULT


def test_invalid_commands_advance_simulated_time_until_the_watchdog_trips(host: Host) -> None:
    host.enable()
    host.command()
    for _ in range(10):  # 10 ms of simulated time without a valid command: not yet
        host.command(corrupt=True)
    assert host.node.dsp.state is codec.DspState.ENABLED
    host.command(corrupt=True)  # 11 ms > the 10 ms watchdog
    assert host.node.dsp.state is codec.DspState.FAULT
    assert "no valid command for 11.0 ms" in host.node.dsp.events[-1].detail


def test_heartbeats_follow_simulated_time_while_enabled(host: Host) -> None:
    host.enable()
    statuses_before = host.node.dsp.counters.frames_sent
    host.wall.advance(100 * MS)  # ten heartbeats of wall time, no command
    host.node.service()
    assert host.node.dsp.counters.frames_sent == statuses_before
    for _ in range(10):  # ten periods of simulated time: one heartbeat (plus the answers)
        host.command()
    assert host.node.dsp.counters.frames_sent == statuses_before + 2 * 10 + 1


def test_when_the_host_is_gone_the_watchdog_runs_on_the_wall_clock_again(host: Host) -> None:
    host.enable()
    host.command()
    host.node.host_gone()  # the emulator was told to stop while ENABLED
    host.wall.advance(11 * MS)
    host.node.service()
    assert host.node.dsp.state is codec.DspState.FAULT


def test_after_disable_the_clock_is_the_wall_clock(host: Host) -> None:
    host.enable()
    host.command()
    host.send(host.sender.encode(codec.DspControl(codec.DspRequest.DISABLE)))
    assert host.node.dsp.state is codec.DspState.READY
    assert not host.node.command_clock.driven
    t0 = host.node.clock.now_ns()
    host.wall.advance(7 * MS)
    assert host.node.clock.now_ns() == t0 + 7 * MS

"""Shared fixtures: a DSP on a private virtual bus, driven by a simulated clock."""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
from hypothesis import settings

from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.node import EmulatorNode
from firmware_emulator.params import PlantParams
from hil_bench.bus.codec import Receiver, Sender
from hil_bench.core.clock import SimClock

pytest_plugins = ["pytester"]

# No per-example deadline: a busy machine (a CPU hog on both cores) must not fail a
# property on its wall-clock time; explicit settings in a test still override the rest.
settings.register_profile("hil-bench", deadline=None)
settings.load_profile("hil-bench")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """``socketcan`` tests need vcan0; without it they are skipped, saying how to get one."""
    if Path("/sys/class/net/vcan0").exists():
        return
    skip = pytest.mark.skip(reason="no vcan0 here: see scripts/setup-vcan.sh")
    for item in items:
        if "socketcan" in item.keywords:
            item.add_marker(skip)


@dataclass
class Bench:
    clock: SimClock
    host_bus: can.BusABC
    node: EmulatorNode
    dsp: Dsp
    sender: Sender
    receiver: Receiver

    def send(self, msg: can.Message) -> None:
        self.host_bus.send(msg)

    def step(self, ms: float = 1.0) -> list:
        """Let the DSP handle what is on the bus, advance the clock, collect what it sent."""
        self.node.service()
        self.clock.advance(int(ms * 1e6))
        self.node.service()
        return self.collect()

    def collect(self) -> list:
        out = []
        while (msg := self.host_bus.recv(0.0)) is not None:
            out.append(self.receiver.receive(msg))
        return out


@pytest.fixture
def bench() -> Iterator[Bench]:
    channel = f"test-{uuid.uuid4().hex[:8]}"
    clock = SimClock()
    with (
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as dsp_bus,
        can.Bus(interface="virtual", channel=channel, ignore_config=True) as host_bus,
    ):
        dsp = Dsp(
            PlantParams(),
            DspConfig(),
            seed=1,
            mode="lockstep",
            now_ns=0,
            initial_joint_deg=(0.0, 20.0),
        )
        yield Bench(
            clock,
            host_bus,
            EmulatorNode(dsp_bus, dsp, clock),
            dsp,
            Sender("HOST"),
            Receiver("HOST", max_counter_gap=3),
        )

"""Where the firmware runs: the peer on the other end of the bus.

The runner talks to the DSP only through the bus. A ``Peer`` is what it knows
about placement: how to start and stop it, whether it is still alive, and, in
lock-step with an in-process emulator, a ``pump()`` that gives the emulated
DSP its turn (the two processors share the simulated clock; see
``firmware_emulator.node``). For a peer in another process or a real hand,
``pump`` does nothing: the DSP runs on its own.
"""

from __future__ import annotations

import uuid
from typing import Literal, Protocol

import can

from firmware_emulator.dsp import Dsp
from firmware_emulator.node import EmulatorNode, EmulatorThread
from hil_bench.bus import BusSpec, open_bus
from hil_bench.clock import Clock
from hil_bench.scenario import Scenario, initial_joint_deg

Placement = Literal["thread", "process", "none"]


def private_virtual_bus() -> BusSpec:
    """A ``virtual`` channel of its own, so concurrent runs in one process never cross."""
    return BusSpec("virtual", f"hil-bench-{uuid.uuid4().hex[:12]}")


class Peer(Protocol):
    description: str

    def pump(self) -> None:
        """Let an in-process lock-step emulator handle what the host just sent."""
        ...

    def failure(self) -> str | None:
        """Why the peer is gone, if it is known to be."""
        ...

    def close(self) -> None: ...


class InProcessEmulator:
    """The firmware emulator in this process on a private ``virtual`` channel."""

    def __init__(self, scenario: Scenario, clock: Clock, spec: BusSpec | None = None) -> None:
        self.spec = spec or private_virtual_bus()
        self.bus: can.BusABC = open_bus(self.spec)
        mode = scenario.mode
        self.dsp = Dsp(
            scenario.plant,
            scenario.dsp.model_copy(update={"period_us": scenario.period_us}),
            seed=scenario.seed,
            mode=mode,
            now_ns=clock.now_ns(),
            initial_joint_deg=initial_joint_deg(scenario),
        )
        self.node = EmulatorNode(self.bus, self.dsp, clock)
        self.lockstep = mode == "lockstep"
        self.thread: EmulatorThread | None = None
        if not self.lockstep:
            self.thread = EmulatorThread(self.node).start()
        self.description = f"in-process emulator ({'lock-step' if self.lockstep else 'thread'})"

    def pump(self) -> None:
        if self.lockstep:
            self.node.service()

    def failure(self) -> str | None:
        if self.thread is not None and self.thread.error is not None:
            return f"emulator thread died: {self.thread.error!r}"
        return None

    def close(self) -> None:
        if self.thread is not None:
            self.thread.close()
        self.bus.shutdown()

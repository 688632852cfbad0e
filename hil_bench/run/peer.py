"""Where the firmware runs: the peer on the other end of the bus.

The runner talks to the DSP only through the bus. A ``Peer`` is what it knows
about placement: how to start and stop it, whether it is still alive, and, in
lock-step with an in-process emulator, a ``pump()`` that gives the emulated
DSP its turn (the two processors share the simulated clock; see
``firmware_emulator.node``). For a peer in another process or a real hand,
``pump`` does nothing: the DSP runs on its own.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Literal, Protocol

import can
import yaml

from firmware_emulator.dsp import Dsp
from firmware_emulator.node import EmulatorNode, EmulatorThread
from hil_bench.bus.isolation import children_shielded, die_with_parent
from hil_bench.bus.open import BusSpec, open_bus
from hil_bench.bus.proof import admit
from hil_bench.core.clock import Clock
from hil_bench.scenario.schema import Scenario, initial_joint_deg

Placement = Literal["thread", "process", "none"]


def private_virtual_bus() -> BusSpec:
    """A ``virtual`` channel of its own, so concurrent runs in one process never cross."""
    return BusSpec("virtual", f"hil-bench-{uuid.uuid4().hex[:12]}")


class Peer(Protocol):
    description: str
    pumped: bool  # True: an in-process lock-step emulator that runs only when pumped
    startup_ms: float  # extra time the peer may need before its first status frame

    def pump(self) -> None:
        """Let an in-process lock-step emulator handle what the host just sent."""
        ...

    def failure(self) -> str | None:
        """Why the peer is gone, if it is known to be."""
        ...

    def close(self) -> None: ...


class InProcessEmulator:
    """The firmware emulator in this process on a private ``virtual`` channel."""

    def __init__(
        self,
        scenario: Scenario,
        clock: Clock,
        spec: BusSpec | None = None,
        *,
        hardware: bool = False,
    ) -> None:
        self.spec = spec or private_virtual_bus()
        self.bus: can.BusABC = open_bus(self.spec)
        admit(self.bus, hardware=hardware)  # before the emulated DSP sends anything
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
        self.pumped = self.lockstep
        self.startup_ms = 0.0
        self.thread: EmulatorThread | None = None
        if not self.lockstep:
            self.thread = EmulatorThread(self.node).start()
        self.description = f"in-process emulator ({'lock-step' if self.lockstep else 'thread'})"

    @property
    def rt_tid(self) -> int | None:
        """The DSP thread, which the run gives its real-time policy (None: lock-step)."""
        return self.thread.native_id if self.thread is not None else None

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


class ProcessEmulator:
    """``firmware-emulator`` as a child process on the same bus as the runner.

    It gets the scenario's plant, seed, time mode and DSP settings on its command
    line and its log goes to ``emulator.log``, whose first line names its pid. It is
    stopped with SIGTERM (then SIGKILL) at the end, on error and on Ctrl-C, and it
    dies with the runner. The bus is opened here first and judged, so that no child
    starts on a bus that is not provably virtual without ``--hardware``.
    """

    pumped = False
    # A fresh interpreter importing numpy/cantools: 0.4 s here, up to 15 s on a busy VM and
    # 40 s in a software-emulated guest (scripts/vcan-vm.sh). A child that exits is noticed
    # at once (``failure``), so this only bounds a child that lives but never answers.
    startup_ms = 120_000.0

    def __init__(
        self,
        scenario: Scenario,
        spec: BusSpec,
        work_dir: Path,
        *,
        hardware: bool = False,
        cpu: int | None = None,
        sched: tuple[int, int] | None = None,
    ) -> None:
        probe = open_bus(spec)
        admit(probe, hardware=hardware)  # raises (and closes it) on refusal
        probe.shutdown()
        work_dir.mkdir(parents=True, exist_ok=True)
        plant_file = work_dir / "emulator_plant.yaml"
        plant_file.write_text(yaml.safe_dump(scenario.plant.model_dump(mode="json")))
        a, f = initial_joint_deg(scenario)
        cmd = [
            sys.executable,
            "-m",
            "hil_bench.run.firmware_emulator",
            "--interface",
            spec.interface,
            "--channel",
            spec.channel,
            "--plant",
            str(plant_file),
            "--mode",
            scenario.mode,
            "--seed",
            str(scenario.seed),
            "--watchdog-ms",
            str(scenario.dsp.watchdog_ms),
            "--period-us",
            str(scenario.period_us),
            "--initial",
            str(a),
            str(f),
            "--log-level",
            "INFO",
        ]
        if spec.bitrate is not None:
            cmd += ["--bitrate", str(spec.bitrate)]
        for key, value in spec.args.items():
            cmd += ["--bus-arg", f"{key}={value}"]
        if spec.from_config:
            cmd.append("--bus-from-config")
        self.log_path = work_dir / "emulator.log"
        self._log = self.log_path.open("w")
        # a Ctrl-C while the interpreter starts would put a traceback into emulator.log
        with children_shielded(tracker=False):
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=self._log,
                stderr=subprocess.STDOUT,
                preexec_fn=_child_setup(cpu),
            )
        # the pid is an event the bench reports (tests signal the child by it)
        self._log.write(f"hil-bench: firmware-emulator pid {self.proc.pid}\n")
        self._log.flush()
        self.cpu = cpu
        self.sched = sched
        where = f", CPU {cpu}" if cpu is not None else ""
        where += f", priority {sched[1]}" if sched is not None else ""
        self.description = f"firmware-emulator process (pid {self.proc.pid}{where})"

    @property
    def rt_tid(self) -> int | None:
        """The thread the run gives its real-time policy once the child is up (its main
        thread runs the DSP); None: real time off."""
        return self.proc.pid if self.sched is not None else None

    def pump(self) -> None:
        pass

    def failure(self) -> str | None:
        rc = self.proc.poll()
        if rc is None:
            return None
        tail = (
            self.log_path.read_text(errors="replace").strip().splitlines()[-1:]
            if (self.log_path.exists())
            else []
        )
        return f"the emulator process exited (code {rc}){': ' + tail[0] if tail else ''}"

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()


def _child_setup(cpu: int | None) -> Callable[[], None]:
    """preexec: die with the parent; real time: run on ``cpu`` (the loop has another).

    Not the loop's policy: the child's start-up (a fresh interpreter's imports, 0.4 s
    here and up to 15 s on a busy VM) would run at SCHED_FIFO, with no RLIMIT_RTTIME,
    and hold its CPU against every thread of that priority or below (a cyclictest beside
    it on that CPU: 726 ms max, 6.2 ms without; measured). The run gives the policy to
    ``rt_tid`` once the DSP answers, as to the in-process DSP thread: at normal priority
    a loaded machine starves the DSP."""

    parent_pid = os.getpid()

    def setup() -> None:  # pragma: no cover - runs in the child before exec
        die_with_parent(parent_pid)
        with contextlib.suppress(OSError):  # best effort; the host's report has its own
            if cpu is not None:
                os.sched_setaffinity(0, {cpu})

    return setup


class PassivePeer:
    """A DSP that runs on its own: a real hand on the bus (``pumped=False``), or a
    recorded log standing in for it (``hil_bench.bus.replay``, ``pumped=True``: its frames
    are released as the runner sends). Nothing to start, pump or stop."""

    startup_ms = 0.0

    def __init__(self, description: str, *, pumped: bool = False) -> None:
        self.description = description
        self.pumped = pumped

    def pump(self) -> None:
        pass

    def failure(self) -> str | None:
        return None

    def close(self) -> None:
        pass

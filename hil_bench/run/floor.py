"""The concurrent reference floor: a bare sleep loop in its own process, beside the run.

A jitter figure from a shared VM means nothing alone. As cyclictest runs beside
a workload, this process runs an absolute-deadline sleep loop of the run's
period, on the same clock type and with the same scheduling policy and
priority, *while* the bench runs, so both see the same neighbours. The runner
keeps the floor's ticks whose deadlines fall inside its loop: a paired
comparison. (Before, the floor was measured before the run: not paired, and
up to 10 s of blank screen at the start of a real-time run.)

Placement, as cyclictest's practice: the measuring thread on the CPU whose
latency is wanted (the loop's), at the priority of interest: one above the
loop's, the latency of that CPU to a thread the bench cannot delay. Left free
to migrate (it did, 36-862 times in 3000 ticks, over 250 in 6 of 8 runs,
measured), it ran on whichever CPU was free and measured neither. At the
loop's own priority on its CPU the loop's cycle delayed it (``--emulator
process``: floor p99 141-232 µs beside a bench's 22-23 µs, against 16.8 µs
beside 79 µs one above; same minutes). Once the loop's first deadline is known
the floor's deadlines are put half a period (plus half the spin) after the
loop's, so that its spin never preempts the loop's wake.

Protocol on the child's stdout: one line ``ready <policy> <priority>`` once it
is scheduled and its first tick is in (the parent waits for it, not for a delay); on
SIGTERM, a line ``samples N`` and N (deadline_ns, lateness_ns) int64 pairs. On its
stdin, one line ``phase <t0_ns>``: the loop's first deadline, to keep clear of
(answered ``phased <deadline>`` once its first tick on that phase is in).
The child dies with its parent (PR_SET_PDEATHSIG). It imports nothing heavy:
its start-up overlaps the bench's own.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import select
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from array import array
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import IO, Any

from hil_bench.bus.isolation import child_of_this_process, children_shielded, shield_lifted
from hil_bench.core.clock import MonotonicClock
from hil_bench.output.sections import FloorReference
from hil_bench.run.realtime import _POLICIES, LinuxOs, OsApi

STOP_POLL_S = 0.05  # how often the wait for ``ready`` looks at the run's stop flag
READY_TIMEOUT_S = 30.0  # a fresh interpreter on a loaded 2-core VM; a safety net, not a pace


class FloorError(Exception):
    """The floor process did not start; the message has its own words."""


class FloorStopped(Exception):
    """``stop`` was set while the floor started (the run is being interrupted)."""


class _Stop(Exception):
    pass


@dataclass(frozen=True)
class FloorSamples:
    deadline_ns: array[int]
    lateness_ns: array[int]
    policy: str
    priority: int

    def window_us(self, start_ns: int, end_ns: int) -> list[float]:
        """Lateness (µs) of the ticks whose deadline is in ``[start_ns, end_ns]``."""
        return [
            late / 1000.0
            for d, late in zip(self.deadline_ns, self.lateness_ns, strict=True)
            if start_ns <= d <= end_ns
        ]


def floor_main(argv: list[str] | None = None, osapi: OsApi | None = None) -> int:
    """The child: apply the policy, say ready, sleep-loop until SIGTERM, dump the ticks."""
    p = argparse.ArgumentParser(prog="python -m hil_bench.run.floor")
    p.add_argument("--period-us", type=int, required=True)
    p.add_argument("--policy", choices=["normal", *_POLICIES], default="normal")
    p.add_argument("--priority", type=int, default=0)
    p.add_argument("--spin-ns", type=int, default=200_000)
    p.add_argument("--rttime-us", type=int, default=200_000)
    p.add_argument("--cpu", type=int, default=None, help="the loop's CPU")
    a = p.parse_args(argv)
    api = osapi or LinuxOs()
    granted, prio = "normal", 0
    if a.cpu is not None:
        try:
            api.set_affinity({a.cpu})
        except OSError as exc:
            print(f"floor: CPU {a.cpu} refused: {exc}", file=sys.stderr)
    if a.policy != "normal":
        try:
            api.set_scheduler(_POLICIES[a.policy], a.priority)
            granted, prio = f"SCHED_{a.policy.upper()}", a.priority
            # a spin past this much CPU without blocking: SIGXCPU ends this process
            api.set_rttime((a.rttime_us, api.get_rttime()[1]))
        except (OSError, ValueError) as exc:
            print(f"floor: {a.policy} refused: {exc}", file=sys.stderr)
        with contextlib.suppress(OSError):
            api.mlockall()
    gc.disable()

    def stop(signum: int, frame: Any) -> None:
        raise _Stop

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's; it stops us
    shield_lifted()  # started with SIGINT blocked (``children_shielded``)
    deadlines, late = array("q"), array("q")
    clock = MonotonicClock(spin_ns=a.spin_ns)
    out = sys.stdout.buffer
    period_ns = a.period_us * 1000
    phase_in = _phase_input()
    phased = False
    try:
        t0 = clock.now_ns() + period_ns
        k = 0
        while True:
            deadline = t0 + k * period_ns
            clock.sleep_until(deadline)
            late.append(clock.now_ns() - deadline)
            deadlines.append(deadline)
            if len(late) == 1 or phased:  # looping; or the first tick at the loop's phase
                line = f"phased {deadline}" if phased else f"ready {granted} {prio}"
                out.write(f"{line}\n".encode())
                out.flush()
                phased = False
            k += 1
            if phase_in is not None and select.select([phase_in], [], [], 0)[0]:
                loop_t0 = _phase(phase_in.readline())
                phase_in = None  # one phase a run (or EOF): no more polling
                if loop_t0 is not None:
                    t0 = beside_ns(loop_t0, period_ns, a.spin_ns, clock.now_ns())
                    k = 0
                    phased = True
    except _Stop:
        pass
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    n = min(len(deadlines), len(late))  # SIGTERM may land between the two appends
    out.write(f"samples {n}\n".encode())
    for d, x in zip(deadlines[:n], late[:n], strict=True):
        out.write(struct.pack("<qq", d, x))
    out.flush()
    return 0


def above(policy: str, priority: int) -> int:
    """The floor's priority: one above the loop's (a real-time policy), so that nothing of
    the bench can delay it on the loop's CPU."""
    return min(priority + 1, 99) if policy != "normal" else priority


def offset_ns(period_ns: int, spin_ns: int) -> int:
    """How far the floor's deadlines are after the loop's: (period + spin) / 2, so that
    each one's spin ends half a period from the other's."""
    return (period_ns + spin_ns) // 2


def beside_ns(loop_t0_ns: int, period_ns: int, spin_ns: int, now_ns: int) -> int:
    """The floor's next deadline after ``now_ns`` on its grid ``offset_ns`` after the
    loop's (``loop_t0_ns`` + k periods)."""
    grid = loop_t0_ns + offset_ns(period_ns, spin_ns)
    k = max(0, -(-(now_ns + spin_ns - grid) // period_ns))  # the first one not yet spun into
    return grid + k * period_ns


def _phase_input() -> IO[bytes] | None:
    try:
        sys.stdin.buffer.fileno()  # not a real file (e.g. under a test runner): no phase
    except (AttributeError, OSError, ValueError):
        return None
    return sys.stdin.buffer


def _phase(line: bytes) -> int | None:
    words = line.split()
    if len(words) == 2 and words[0] == b"phase" and words[1].lstrip(b"-").isdigit():
        return int(words[1])
    return None


class ReferenceFloor:
    """The parent's handle: ``start`` (returns once the child is looping), ``stop``, ``close``."""

    def __init__(
        self,
        *,
        period_us: int,
        policy: str = "normal",
        priority: int = 0,
        spin_ns: int = 200_000,
        cpu: int | None = None,
    ) -> None:
        self.cmd = [
            sys.executable,
            "-m",
            "hil_bench.run.floor",
            "--period-us",
            str(period_us),
            "--policy",
            policy,
            "--priority",
            str(priority),
            "--spin-ns",
            str(spin_ns),
            *(["--cpu", str(cpu)] if cpu is not None else []),
        ]
        self.proc: subprocess.Popen[bytes] | None = None
        self._stderr: IO[bytes] | None = None
        self.policy = "normal"
        self.priority = 0

    def start(
        self, timeout_s: float = READY_TIMEOUT_S, *, stop: threading.Event | None = None
    ) -> ReferenceFloor:
        """Start the child and wait for its ``ready``; setting ``stop`` (a signal during
        the start-up) ends the wait: the child is closed and ``FloorStopped`` raised."""
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed in close()
        # a Ctrl-C while the interpreter starts would end it with a traceback on stderr
        with children_shielded(tracker=False):
            self.proc = subprocess.Popen(
                self.cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=self._stderr,
                preexec_fn=child_of_this_process(),
            )
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        ready: list[Any] = []
        while not ready:
            if stop is not None and stop.is_set():
                self.close()
                raise FloorStopped("stopped while the reference floor started")
            left = deadline - time.monotonic()
            if left <= 0:
                break
            ready, _, _ = select.select([self.proc.stdout], [], [], min(left, STOP_POLL_S))
        line = self.proc.stdout.readline().decode(errors="replace").split() if ready else []
        if len(line) != 3 or line[0] != "ready":
            why = self._errors() or (f"no 'ready' within {timeout_s:g} s" if not ready else "")
            self.close()
            raise FloorError(f"the reference floor process did not start: {why or line}")
        self.policy, self.priority = line[1], int(line[2])
        return self

    def phase(self, loop_t0_ns: int) -> None:
        """Tell the child the loop's first deadline: it keeps its own clear of the loop's."""
        proc = self.proc
        if proc is None or proc.stdin is None:
            return
        with contextlib.suppress(OSError):  # a floor that is gone is reported at stop
            proc.stdin.write(f"phase {loop_t0_ns}\n".encode())
            proc.stdin.flush()

    def stop(self, timeout_s: float = 10.0) -> FloorSamples | None:
        """End the child and return its ticks (None if it is gone, never started, or does
        not answer SIGTERM within ``timeout_s``: the end of a run must never hang on it)."""
        proc = self.proc
        if proc is None or proc.stdout is None:
            return None
        self.proc = None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            answered, _, _ = select.select([proc.stdout], [], [], timeout_s)
            if not answered:
                proc.kill()
                return None
            head = proc.stdout.readline().split()
            while head and head[0] == b"phased":
                head = proc.stdout.readline().split()
            n = int(head[1]) if len(head) == 2 and head[0] == b"samples" else 0
            raw = proc.stdout.read(16 * n)
        finally:
            proc.stdout.close()
            if proc.stdin is not None:
                proc.stdin.close()
            _reap(proc)
        pairs = array("q", raw[: 16 * (len(raw) // 16)])
        if sys.byteorder != "little":  # pragma: no cover
            pairs.byteswap()
        return FloorSamples(pairs[0::2], pairs[1::2], self.policy, self.priority)

    def close(self) -> None:
        """Idempotent; every exit path of the run calls it."""
        proc, self.proc = self.proc, None
        if proc is not None:
            for pipe in (proc.stdin, proc.stdout):
                if pipe is not None:
                    with contextlib.suppress(OSError):  # stdin: a child already gone
                        pipe.close()
            if proc.poll() is None:
                proc.kill()
            _reap(proc)
        if self._stderr is not None:
            self._stderr.close()
            self._stderr = None

    def _errors(self) -> str:
        if self._stderr is None:
            return ""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
        if self.proc is not None:
            _reap(self.proc)
        self._stderr.seek(0)
        return " ".join(self._stderr.read().decode(errors="replace").split()[-30:])

    def __enter__(self) -> ReferenceFloor:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


class ConcurrentFloor:
    """The runner's one handle on the floor: ``start`` before anything moves, ``beside``
    around the loop (only the floor's ticks in that span count), ``reference`` after it,
    ``close`` on every exit path. A floor that cannot start is reported, not fatal."""

    def __init__(
        self,
        *,
        period_us: int,
        policy: str,
        priority: int,
        spin_ns: int,
        enabled: bool,
        cpu: int | None = None,
    ) -> None:
        self.period_us = period_us
        self.enabled = enabled
        self._floor = ReferenceFloor(
            period_us=period_us,
            policy=policy,
            priority=above(policy, priority),
            spin_ns=spin_ns,
            cpu=cpu,
        )
        self.spin_ns = spin_ns
        self._running = False
        self._window_ns: tuple[int, int] | None = None

    def start(
        self,
        warn: Callable[[str], None] = lambda text: None,
        *,
        stop: threading.Event | None = None,
    ) -> None:
        """Start the floor; ``stop`` set meanwhile ends the wait (no floor: the run is
        stopping, and the caller's own check says why)."""
        if not self.enabled:
            return
        try:
            self._floor.start(stop=stop)
            self._running = True
        except FloorStopped:
            pass
        except FloorError as exc:
            warn(f"{exc}: no reference floor in this run")

    @property
    def offset_ns(self) -> int | None:
        """How far the floor's deadlines will be after the loop's; None: no floor runs."""
        return offset_ns(self.period_us * 1000, self.spin_ns) if self._running else None

    @contextmanager
    def beside(self, loop_t0_ns: int | None = None) -> Iterator[None]:
        """Around the loop, whose first deadline is ``loop_t0_ns`` (the floor keeps clear)."""
        if self._running and loop_t0_ns is not None:
            self._floor.phase(loop_t0_ns)
        start = time.monotonic_ns()  # the floor's clock: CLOCK_MONOTONIC, shared by processes
        try:
            yield
        finally:
            self._window_ns = (start, time.monotonic_ns())

    def reference(self) -> FloorReference | None:
        """Stop the floor; the lateness statistics of its ticks inside the loop's span."""
        if not self._running:
            return None
        self._running = False
        try:
            samples = self._floor.stop()
        finally:
            self._floor.close()
        if samples is None or self._window_ns is None:
            return None
        import numpy as np  # not at module level: the floor process itself imports this module

        from hil_bench.checks.timing import lateness_summary

        late = np.array(samples.window_us(*self._window_ns))
        return FloorReference(
            "concurrent",
            samples.policy,
            samples.priority,
            int(late.size),
            lateness_summary(late, self.period_us),
        )

    def close(self) -> None:
        self._running = False
        self._floor.close()


def _reap(proc: subprocess.Popen[bytes]) -> None:
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


if __name__ == "__main__":
    raise SystemExit(floor_main())

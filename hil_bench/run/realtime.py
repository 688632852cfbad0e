"""The OS side of real time: SCHED_FIFO, mlockall, CPU affinity, the GC, for one loop.

On this 2-core VM cyclictest's p99 drops from 1.8–3.0 ms at normal priority to
69–79 µs under ``SCHED_FIFO`` (measured here), so the loop asks the kernel for
it, and for locked memory, a CPU of its own and no garbage-collector pauses.
Where the OS refuses (no CAP_SYS_NICE, no RLIMIT_MEMLOCK: e.g. inside a user
namespace), ``try`` says so once and goes on and ``require`` stops with the
reason. Everything is undone when the loop ends, on every path: a SCHED_FIFO
thread left spinning would starve a 2-core machine. As a second guard, the
soft ``RLIMIT_RTTIME`` makes the kernel send SIGXCPU when the loop burns that
much CPU without blocking once; the handler demotes the thread to normal
priority and the run goes on (and says so).

CPUs: the loop on ``loop_cpu``; a child emulator process on another CPU (it runs
apart, so it needs a CPU of its own); an in-process emulator's DSP thread on the
loop's CPU, one priority below the loop. That thread and the loop share one
interpreter lock, so a second CPU gives them no parallelism, while on it every
hand-over between them (the command, the answer, the lock) was a cross-CPU wake-up
(the README's real-time figures compare the two). One priority below, not at the
loop's: at equal FIFO priority on one CPU a DSP thread that stopped blocking would
keep the loop off the CPU for good, and with it the SIGXCPU handler (it runs in the
main thread) and the motors' DISABLE; below it, the loop preempts the thread and takes
the lock back within the interpreter's switch interval. At priority 1 there is no
priority below, and the thread goes to the other CPU.

The OS calls are behind ``OsApi`` so tests drive the policy with a fake.
Only the calling thread is changed (Linux scheduling and affinity are per
thread): the traffic log's and the recording's writer processes keep normal
priority, and no thread of the loop's process but an in-process DSP's may hold its
GIL (``hil_bench.bus.spool``). Keep this module light: the reference floor process imports it.
"""

from __future__ import annotations

import ctypes
import gc
import os
import resource
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from functools import partial
from typing import TYPE_CHECKING, Any, Literal, Protocol

from hil_bench.core.rtinfo import RealtimeInfo, RtRequest
from hil_bench.run.tick import TickGrid
from hil_bench.run.tick import measure as measure_grid

if TYPE_CHECKING:
    from hil_bench.scenario.schema import RealtimeSettings

RtPolicy = Literal["fifo", "rr"]

_POLICIES: dict[str, int] = {
    "fifo": getattr(os, "SCHED_FIFO", 1),
    "rr": getattr(os, "SCHED_RR", 2),
}
# Threads and processes started while the loop runs must not inherit SCHED_FIFO: a
# writer started late stays at normal priority.
_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0x40000000)
_MCL_CURRENT, _MCL_FUTURE = 1, 2
_RLIMIT_RTTIME = getattr(resource, "RLIMIT_RTTIME", 15)


class RealtimeError(Exception):
    """``--rt=require`` and the OS refused part of the policy; the message says what and why."""


@dataclass(frozen=True)
class RtSettings:
    """What is asked for (``host.realtime`` with ``--rt`` layered on top)."""

    request: RtRequest = "off"
    policy: RtPolicy = "fifo"
    priority: int = 80
    loop_cpu: int | None = None  # None: the last CPU the process may use
    emulator_cpu: int | None = None  # None: another CPU than the loop's, if there is one
    mlock: bool = True
    rttime_limit_ms: float = 200.0
    tick_clearance: bool = True  # the loop's deadlines placed clear of the kernel's tick

    @classmethod
    def of(cls, config: RealtimeSettings, request: RtRequest) -> RtSettings:
        """A scenario's ``host.realtime`` with the request that applies (``--rt`` over
        the scenario's own, or "off" where the mode allows none)."""
        return cls(
            request=request,
            policy=config.policy,
            priority=config.priority,
            loop_cpu=config.loop_cpu,
            emulator_cpu=config.emulator_cpu,
            mlock=config.mlock,
            rttime_limit_ms=config.rttime_limit_ms,
            tick_clearance=config.tick_clearance,
        )


class OsApi(Protocol):
    """The few OS calls the policy needs; ``LinuxOs`` is the real one, tests pass a fake."""

    def get_scheduler(self, tid: int = 0) -> tuple[int, int]:
        """(policy, priority) of thread ``tid`` (0: the calling thread)."""
        ...

    def set_scheduler(self, policy: int, priority: int, tid: int = 0) -> None: ...

    def get_affinity(self, tid: int = 0) -> set[int]: ...

    def set_affinity(self, cpus: set[int], tid: int = 0) -> None: ...

    def mlockall(self) -> None: ...

    def munlockall(self) -> None: ...

    def get_rttime(self, pid: int = 0) -> tuple[int, int]:
        """RLIMIT_RTTIME of process ``pid`` (0: this one)."""
        ...

    def set_rttime(self, limits: tuple[int, int], pid: int = 0) -> None: ...

    def on_sigxcpu(self, handler: Callable[[], None]) -> Callable[[], None] | None:
        """Install ``handler`` for SIGXCPU; return an undo, or None where it cannot be."""
        ...

    def tick_grid(self) -> TickGrid | str:
        """The kernel tick's grid, or why there is none (``hil_bench.run.tick``)."""
        ...


class LinuxOs:
    """The real calls: ``os.sched_*`` (per thread on Linux), libc mlockall, setrlimit."""

    def __init__(self) -> None:
        self._libc: Any = None

    def _c(self) -> Any:
        if self._libc is None:
            self._libc = ctypes.CDLL(None, use_errno=True)
        return self._libc

    def get_scheduler(self, tid: int = 0) -> tuple[int, int]:
        return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority

    def set_scheduler(self, policy: int, priority: int, tid: int = 0) -> None:
        os.sched_setscheduler(tid, policy, os.sched_param(priority))

    def get_affinity(self, tid: int = 0) -> set[int]:
        return set(os.sched_getaffinity(tid))

    def set_affinity(self, cpus: set[int], tid: int = 0) -> None:
        os.sched_setaffinity(tid, cpus)

    def mlockall(self) -> None:
        if self._c().mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err))

    def munlockall(self) -> None:
        self._c().munlockall()

    def get_rttime(self, pid: int = 0) -> tuple[int, int]:
        return resource.prlimit(pid, _RLIMIT_RTTIME)

    def set_rttime(self, limits: tuple[int, int], pid: int = 0) -> None:
        resource.prlimit(pid, _RLIMIT_RTTIME, limits)

    def on_sigxcpu(self, handler: Callable[[], None]) -> Callable[[], None] | None:
        if threading.current_thread() is not threading.main_thread():
            return None  # Python runs signal handlers in the main thread only
        old = signal.signal(signal.SIGXCPU, lambda signum, frame: handler())

        def restore() -> None:
            signal.signal(signal.SIGXCPU, old)

        return restore

    def tick_grid(self) -> TickGrid | str:
        return measure_grid()


#: What the OS granted; it goes into the report as ``host.realtime``.
Granted = RealtimeInfo


def plan_cpus(settings: RtSettings, allowed: set[int]) -> tuple[int | None, int | None]:
    """(loop CPU, child-emulator CPU) among ``allowed``: by default the last and another one."""
    cpus = sorted(allowed)
    loop = settings.loop_cpu if settings.loop_cpu is not None else cpus[-1]
    if loop not in allowed:
        return None, None
    if settings.emulator_cpu is not None:
        emu = settings.emulator_cpu if settings.emulator_cpu in allowed else None
    else:
        others = [c for c in cpus if c != loop]
        emu = others[-1] if others else None
    return loop, emu


def loop_cpu(settings: RtSettings, osapi: OsApi | None = None) -> int | None:
    """The CPU the loop is pinned to (None: real time off, or not allowed here): the
    reference floor measures there."""
    if settings.request == "off":
        return None
    return plan_cpus(settings, (osapi or LinuxOs()).get_affinity())[0]


def emulator_cpu(settings: RtSettings, osapi: OsApi | None = None) -> int | None:
    """The CPU a child emulator is pinned to (None: real time off, or no second CPU)."""
    if settings.request == "off":
        return None
    return plan_cpus(settings, (osapi or LinuxOs()).get_affinity())[1]


def child_sched(settings: RtSettings) -> tuple[int, int] | None:
    """(policy, priority) for a child emulator, the loop's own; None: real time off."""
    if settings.request == "off":
        return None
    return _POLICIES[settings.policy], settings.priority


@dataclass
class _Applying:
    """One ``realtime_loop`` at work: what it asks, what it was granted, how to undo it."""

    settings: RtSettings
    api: OsApi
    granted: Granted
    undo: list[Callable[[], None]] = field(default_factory=list)  # all of it, at the end
    demote: list[Callable[[], None]] = field(default_factory=list)  # the policy, on SIGXCPU
    warn: Callable[[str], None] = lambda text: None
    child_cpu: int | None = None  # a child emulator process's CPU (``plan_cpus``)


#: The ``realtime_loop``s at work, by ``id`` of what they yielded (``adopt`` finds its own).
_ACTIVE: dict[int, _Applying] = {}


@contextmanager
def realtime_loop(
    settings: RtSettings,
    *,
    osapi: OsApi | None = None,
    warn: Callable[[str], None] = lambda text: None,
    companions: Sequence[int] = (),
) -> Iterator[Granted]:
    """Apply the policy to the calling thread for the ``with`` body, and undo all of it after.

    ``companions`` are thread ids that get the policy on the loop's CPU, one priority
    below the loop: an in-process emulator's DSP thread, which the loop waits for (at
    normal priority a loaded machine starves it, and the loop sees only stale answers).
    Why that CPU and that priority: the module docstring.
    ``warn`` gets one line naming everything the OS refused (``try``);
    ``require`` raises ``RealtimeError`` instead, with nothing left applied.
    """
    granted = Granted(settings.request)
    if settings.request == "off":
        yield granted
        return
    a = _Applying(settings, osapi or LinuxOs(), granted, warn=warn)
    _ACTIVE[id(granted)] = a
    try:
        _apply(a)
        if companions:  # set where the thread was pinned (None: it was not)
            granted.emulator_cpu = None
        if granted.policy is not None:
            _companions(a, companions)
        if granted.refused:
            text = "real time: " + "; ".join(granted.refused)
            if settings.request == "require":
                raise RealtimeError(text)
            warn(text + " (going on without it)")
        yield granted
    finally:
        _ACTIVE.pop(id(granted), None)
        for step in reversed(a.undo):  # each one, even if another fails (a thread that ended)
            with suppress(OSError):
                step()


def _apply(a: _Applying) -> None:
    settings, api, granted, undo, demote = a.settings, a.api, a.granted, a.undo, a.demote
    allowed = api.get_affinity()
    loop_cpu, emu_cpu = plan_cpus(settings, allowed)
    granted.emulator_cpu = a.child_cpu = emu_cpu
    if loop_cpu is None:
        granted.refused.append(f"CPU {settings.loop_cpu} is not allowed here ({sorted(allowed)})")
    else:
        try:
            api.set_affinity({loop_cpu})
            undo.append(lambda: api.set_affinity(allowed))
            granted.loop_cpus = [loop_cpu]
        except OSError as exc:
            granted.refused.append(f"CPU affinity refused ({exc.strerror or exc})")
    if settings.mlock:
        try:
            api.mlockall()
            undo.append(api.munlockall)
            granted.mlock = True
        except OSError as exc:
            granted.refused.append(
                f"mlockall refused ({exc.strerror or exc}; needs CAP_IPC_LOCK or RLIMIT_MEMLOCK)"
            )
    gc.collect()
    gc.freeze()  # what exists now is never scanned again
    was_enabled = gc.isenabled()
    gc.disable()
    undo.append(lambda: _gc_restore(was_enabled))
    granted.gc_frozen = True
    old_policy, old_priority = api.get_scheduler()
    try:
        api.set_scheduler(_POLICIES[settings.policy] | _RESET_ON_FORK, settings.priority)
    except OSError as exc:
        granted.refused.append(
            f"SCHED_{settings.policy.upper()} {settings.priority} refused "
            f"({exc.strerror or exc}; needs CAP_SYS_NICE or RLIMIT_RTPRIO)"
        )
        return
    restore = partial(api.set_scheduler, old_policy, old_priority)
    undo.append(restore)
    demote.append(restore)
    granted.policy = f"SCHED_{settings.policy.upper()}"
    granted.priority = settings.priority
    _guard_rttime(a)


def _guard_rttime(a: _Applying) -> None:
    """Soft RLIMIT_RTTIME + a SIGXCPU handler that demotes the loop and its companion
    threads (``demote`` is filled on): no unbounded spin under SCHED_FIFO."""
    settings, api, granted, undo, demote = a.settings, a.api, a.granted, a.undo, a.demote

    def on_sigxcpu() -> None:
        granted.demoted = True
        for step in demote:
            with suppress(OSError):
                step()

    restore_handler = api.on_sigxcpu(on_sigxcpu)
    if restore_handler is None:
        return  # without a handler SIGXCPU would kill the run before it disables the motors
    undo.append(restore_handler)
    old = api.get_rttime()
    limit_us = int(settings.rttime_limit_ms * 1000)
    hard = old[1]
    if hard != resource.RLIM_INFINITY and hard >= 0:
        limit_us = min(limit_us, hard)
    try:
        api.set_rttime((limit_us, hard))
    except (OSError, ValueError) as exc:
        granted.refused.append(f"RLIMIT_RTTIME refused ({exc})")
        return
    undo.append(lambda: api.set_rttime(old))
    granted.rttime_limit_ms = limit_us / 1000


def adopt(granted: Granted, pids: Sequence[int]) -> None:
    """Give child *processes* the loop's policy once they are up (a ``--emulator process``
    child after its first answer: its interpreter's start-up must not run at SCHED_FIFO),
    inside the ``realtime_loop`` that yielded ``granted``; undone with it.

    RLIMIT_RTTIME is per process, and a child keeps the unlimited one it inherited: each
    gets the loop's soft limit first (SIGXCPU then ends a child that spins, and the host
    stops safely on a dead emulator), or no policy at all."""
    a = _ACTIVE.get(id(granted))
    if a is None or granted.policy is None or not pids:
        return
    before = len(granted.refused)
    _companions(a, pids, processes=True)
    if len(granted.refused) > before:
        a.warn("real time: " + "; ".join(granted.refused[before:]) + " (going on without it)")


def _companion_place(a: _Applying, *, processes: bool) -> tuple[int | None, int]:
    """(CPU, priority) of a companion: a child process on its own CPU at the loop's
    priority; an in-process DSP thread on the loop's CPU one below (module docstring)."""
    prio = a.settings.priority
    if processes:
        return a.child_cpu, prio
    if prio <= 1:  # nothing below: at the loop's priority, but never on the loop's CPU
        return a.child_cpu, prio
    return next(iter(a.granted.loop_cpus or []), None), prio - 1


def _companions(a: _Applying, tids: Sequence[int], *, processes: bool = False) -> None:
    settings, api, granted, undo, demote = a.settings, a.api, a.granted, a.undo, a.demote
    limit_us = int(settings.rttime_limit_ms * 1000)
    for tid in tids:
        try:
            if processes:
                old_limits = api.get_rttime(tid)
                hard = old_limits[1]
                soft = (
                    limit_us if hard == resource.RLIM_INFINITY or hard < 0 else min(limit_us, hard)
                )
                api.set_rttime((soft, hard), tid)
                undo.append(partial(api.set_rttime, old_limits, tid))
            old_cpus = api.get_affinity(tid)
            cpu, priority = _companion_place(a, processes=processes)
            if cpu is not None:
                api.set_affinity({cpu}, tid)
                undo.append(partial(api.set_affinity, old_cpus, tid))
            if not processes:  # the report names the CPU the emulator ran on
                granted.emulator_cpu = cpu
            old_policy, old_priority = api.get_scheduler(tid)
            api.set_scheduler(_POLICIES[settings.policy] | _RESET_ON_FORK, priority, tid)
            restore = partial(api.set_scheduler, old_policy, old_priority, tid)
            undo.append(restore)
            demote.append(restore)
            granted.companions += 1
        except (OSError, ValueError) as exc:  # e.g. the thread has ended
            what = "process" if processes else "thread"
            granted.refused.append(f"{what} {tid}: {getattr(exc, 'strerror', None) or exc}")


def measure_tick(settings: RtSettings, osapi: OsApi | None = None) -> TickGrid | str:
    """The kernel tick's grid (``OsApi.tick_grid``), measured under the loop's policy for
    its few tick periods and at normal priority again after: at normal priority the
    writers' and the emulator's start-up beside it preempted the spin, and 10 of 12 steps
    came in a gap (3 runs of 12, measured). Where the policy is refused, at normal
    priority. This runs before ``realtime_loop`` sets RLIMIT_RTTIME."""
    api = osapi or LinuxOs()
    try:
        old = api.get_scheduler()
        api.set_scheduler(_POLICIES[settings.policy] | _RESET_ON_FORK, settings.priority)
    except OSError:
        return api.tick_grid()
    try:
        return api.tick_grid()
    finally:
        with suppress(OSError):
            api.set_scheduler(*old)


def _gc_restore(was_enabled: bool) -> None:
    gc.unfreeze()
    if was_enabled:
        gc.enable()


__all__ = [
    "Granted",
    "LinuxOs",
    "OsApi",
    "RealtimeError",
    "RtRequest",
    "RtSettings",
    "adopt",
    "child_sched",
    "emulator_cpu",
    "loop_cpu",
    "measure_tick",
    "plan_cpus",
    "realtime_loop",
]

"""The one injected clock.

Nothing else in the bench or the emulator reads wall time: the runner and the
DSP loop take a ``Clock``. Lock-step and real time differ only in which clock
they are given (as Drake's ``target_realtime_rate`` switches pacing). Real-time
pacing sleeps to absolute monotonic-nanosecond deadlines, so an overrun is
counted and never accumulates as drift.
"""

from __future__ import annotations

import ctypes
import errno
import time
from collections.abc import Callable
from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int:
        """Monotonic time in nanoseconds."""
        ...

    def sleep_until(self, deadline_ns: int) -> None:
        """Return at (or, late, after) the absolute ``deadline_ns``."""
        ...


class MonotonicClock:
    """Wall-clock pacing on ``time.monotonic_ns``: sleep to absolute deadlines.

    ``spin_ns`` is the last stretch busy-waited instead of slept, trading CPU
    for wake-up accuracy; 0 disables it. The sleep itself is absolute too
    (``clock_nanosleep(TIMER_ABSTIME)``): a relative ``time.sleep`` of the time left
    sleeps that long from when it is called, so a preemption between reading the
    clock and sleeping is slept again after it (the reference floor's spin preempts
    the real-time loop just there, and the loop then woke late).
    """

    def __init__(self, *, spin_ns: int = 200_000) -> None:
        self.spin_ns = spin_ns

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        wake_ns = deadline_ns - self.spin_ns
        while time.monotonic_ns() < wake_ns:  # again after a signal (EINTR)
            _sleep_until_ns(wake_ns)
        while time.monotonic_ns() < deadline_ns:
            pass


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


_CLOCK_MONOTONIC = getattr(time, "CLOCK_MONOTONIC", 1)  # the clock of time.monotonic_ns
_TIMER_ABSTIME = 1


def _libc_sleep() -> Callable[[int], None]:
    """An absolute sleep on CLOCK_MONOTONIC: libc's ``clock_nanosleep`` (ctypes lets the
    GIL go during the call), or a relative ``time.sleep`` where there is none."""
    try:
        call = ctypes.CDLL(None, use_errno=True).clock_nanosleep
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return lambda deadline_ns: time.sleep(max(deadline_ns - time.monotonic_ns(), 0) / 1e9)
    call.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
    call.restype = ctypes.c_int
    return absolute_sleep(call)


def absolute_sleep(call: Callable[[int, int, _Timespec, None], int]) -> Callable[[int], None]:
    """A sleep to an absolute CLOCK_MONOTONIC time through ``call`` (``clock_nanosleep``'s
    signature and return: 0, or the error number). Refused (EINVAL, or ENOSYS under a
    seccomp filter), it sleeps relatively instead: a failing call that returned at once
    would turn ``sleep_until``'s loop into a hot spin under SCHED_FIFO."""

    def sleep(deadline_ns: int) -> None:
        ts = _Timespec(*divmod(deadline_ns, 1_000_000_000))
        rc = call(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ts, None)
        if rc not in (0, errno.EINTR):
            time.sleep(max(deadline_ns - time.monotonic_ns(), 0) / 1e9)

    return sleep


_sleep_until_ns = _libc_sleep()


class SimClock:
    """Simulated time for lock-step runs and tests: sleeping jumps to the deadline."""

    def __init__(self, start_ns: int = 0) -> None:
        self._now_ns = start_ns

    def now_ns(self) -> int:
        return self._now_ns

    def sleep_until(self, deadline_ns: int) -> None:
        if deadline_ns > self._now_ns:
            self._now_ns = deadline_ns

    def advance(self, delta_ns: int) -> None:
        self._now_ns += delta_ns

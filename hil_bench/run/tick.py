"""The kernel's scheduler tick, and a real-time loop's phase clear of it.

The tick's handler runs for tens of microseconds on the CPU it fires on. When it
straddles a deadline, the loop woken for that deadline (or the floor) is late by
the rest of it, however long its spin. On this VM (CONFIG_HZ=250, a nested
guest) 73-96 % of the deadlines 0-30 µs after the tick's start were 5-50 µs late
(median 12-30 µs), against 0.7 % at every other phase of the tick (40000 cycles of
``python benchmarks/bench_tick.py``, which sweeps a deadline over the tick's period).
The tick's period is fixed (the resolution of ``CLOCK_MONOTONIC_COARSE``) and so
is its phase: every CPU ticks on one grid, unless the kernel boots with
``skew_tick=1``. So a 1 kHz loop whose deadlines fall at that phase has every
fourth cycle late for the whole run, one a little away has none, and a floor
600 µs away sees the other phase: the loop's p99 against the floor's was a matter
of where ENABLE happened to land (0.36 in one round, 5.6 in another, the same code).

A real-time run therefore measures the tick at its start, before the floor runs and
under the loop's policy for that spin only (``measure``, through
``hil_bench.run.realtime.measure_tick``: the coarse clock steps when a tick updates
the time, and a spin sees when), and puts the loop's first deadline at the phase (``clear_shift``,
``first_deadline``) where the tick falls as far as it can from the loop's deadlines and
the cycle's work after them, and from the floor's deadlines; never more than
``FIRST_LEAD_NS`` later than a period after ENABLE, since the DSP's watchdog runs from
ENABLE. The report gives where the tick ended
up (``host.realtime.tick_*``); ``host.realtime.tick_clearance: false`` turns it off.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

_COARSE = getattr(time, "CLOCK_MONOTONIC_COARSE", 6)

#: Samples of the tick. The spin sees the coarse clock step at once when another CPU
#: updates the time, and after a gap, the tick's own handler, when this CPU does: the
#: sample is the last poll before the step, the tick's start either way. A longer gap
#: (a higher-priority spin, a stall of the host) hides when it came: that sample is
#: dropped. Up to ``TRIES`` steps are watched for ``SAMPLES`` kept ones.
SAMPLES = 6
TRIES = 12
HANDLER_NS = 100_000  # a longer gap before a step is not the tick's handler
#: The kept samples' phases: the earliest that half of them follow within this is the
#: tick's (a CPU leaving idle can step the clock at another moment, rarely).
STEADY_NS = 80_000
#: Candidate shifts per period (5 µs apart at 1 kHz).
STEPS = 200
#: The first deadline is at least this far ahead when it is placed: a sleep, then the spin.
FIRST_LEAD_NS = 300_000
#: More distinct tick phases than this within a period (a tick period that is not a
#: multiple of the loop's, e.g. CONFIG_HZ=300) leave no phase to keep clear.
MAX_PHASES = 8
#: Where the tick is harmful, relative to the loop's deadline: deadlines up to 40-50 µs
#: after its start were late (the handler straddles them), and the cycle's own work
#: follows the deadline (a real-time cycle's loop_us p50 was 84-167 µs here,
#: ``benchmarks/bench_realtime.py``). The floor does little after its deadline.
LOOP_WINDOW_NS = (-60_000, 200_000)
FLOOR_WINDOW_NS = (-60_000, 80_000)


@dataclass(frozen=True)
class TickGrid:
    """The kernel tick: ``start_ns`` + k * ``period_ns`` are the CLOCK_MONOTONIC times at
    which a tick begins (every CPU ticks on this one grid, unless ``skew_tick=1``)."""

    period_ns: int
    start_ns: int
    spread_ns: int  # of the kept samples that follow it within STEADY_NS


def tick_period_ns() -> int | None:
    """The tick's period: the coarse clock's resolution (a jiffy), where there is one."""
    try:
        res = time.clock_getres(_COARSE)
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return None
    return round(res * 1e9) if 0 < res < 1.0 else None


def measure(
    now_ns: Callable[[], int] = time.monotonic_ns,
    coarse_ns: Callable[[], int] = lambda: time.clock_gettime_ns(_COARSE),
    *,
    period_ns: int | None = None,
    cmdline: str | None = None,
    samples: int = SAMPLES,
    tries: int = TRIES,
) -> TickGrid | str:
    """The tick's grid, seen by spinning on the coarse clock for ``samples`` of its steps
    (about that many tick periods); or why there is none, in words for the report."""
    period = period_ns if period_ns is not None else tick_period_ns()
    if period is None or not 50_000 <= period <= 100_000_000:
        return "no scheduler tick period (CLOCK_MONOTONIC_COARSE has no jiffy resolution)"
    line = cmdline if cmdline is not None else _cmdline()
    if "skew_tick=1" in line.split():
        return "the kernel skews each CPU's tick (skew_tick=1): no one phase to keep clear of"
    starts: list[int] = []
    for _ in range(tries):
        before = coarse_ns()
        polled = now_ns()
        give_up = polled + 3 * period
        while True:
            t = now_ns()
            if coarse_ns() != before:
                if t - polled <= HANDLER_NS:
                    starts.append(polled)
                break
            if t > give_up:
                return "the coarse clock did not step within 3 tick periods (a tickless CPU)"
            polled = t
        if len(starts) >= samples:
            break
    if len(starts) < (samples + 1) // 2:
        dropped = tries - len(starts)
        return f"the tick could not be seen: {dropped} of {tries} steps came in a preemption"
    return _grid(starts, period)


def _grid(starts: list[int], period: int) -> TickGrid | str:
    """The earliest of ``starts`` (mod ``period``) that half of them follow within
    ``STEADY_NS``; the circle has no first sample, so each one is tried: the one with
    the most followers, and of those the one with the fewest samples just before it."""

    def after(a: int) -> list[int]:
        return [(b - a) % period for b in starts]

    def rank(a: int) -> tuple[int, int]:
        near = sum(x <= STEADY_NS for x in after(a))
        lead_in = sum(x >= period - STEADY_NS for x in after(a))
        return near, -lead_in

    a = max(starts, key=rank)  # the first of equals: samples come in time order
    if rank(a)[0] < (len(starts) + 1) // 2:
        return "the tick's phase was unsteady (its steps scattered: a stalling machine)"
    return TickGrid(period, a, max(x for x in after(a) if x <= STEADY_NS))


def _cmdline() -> str:
    try:
        return Path("/proc/cmdline").read_text()
    except OSError:
        return ""


def keep_clear_ns(period_ns: int, floor_offset_ns: int | None) -> list[tuple[int, int]]:
    """The spans (relative to the loop's deadline, mod the period) where the tick should not
    fall: the loop's, and the floor's when one runs ``floor_offset_ns`` after the loop."""
    spans = [LOOP_WINDOW_NS]
    if floor_offset_ns is not None:
        spans.append((floor_offset_ns + FLOOR_WINDOW_NS[0], floor_offset_ns + FLOOR_WINDOW_NS[1]))
    return spans


@dataclass(frozen=True)
class Placement:
    """Where the loop's first deadline moves (``shift_ns``, less than a period) and where
    the tick then falls after each deadline (``after_deadline_ns``, one per tick phase);
    ``clearance_ns``: the nearest of them to a span to keep clear."""

    shift_ns: int
    after_deadline_ns: tuple[int, ...]
    clearance_ns: int


def clear_shift(
    t0_ns: int, period_ns: int, grid: TickGrid, spans: Sequence[tuple[int, int]]
) -> Placement | str:
    """The smallest shift of ``t0_ns`` (the loop's first deadline) that puts the tick
    farthest from ``spans``; or why no phase is clear (too many tick phases a period)."""
    phases = period_ns // math.gcd(period_ns, grid.period_ns)
    if phases > MAX_PHASES:
        return (
            f"a tick every {grid.period_ns / 1000:g} µs falls at {phases} phases of the "
            f"{period_ns / 1000:g} µs cycle: none is clear of it"
        )
    if any(hi - lo >= period_ns for lo, hi in spans):
        return f"the spans to keep clear cover the whole {period_ns / 1000:g} µs cycle"
    ticks = [(grid.start_ns + j * grid.period_ns - t0_ns) % period_ns for j in range(phases)]
    step = max(period_ns // STEPS, 1)
    best: Placement | None = None
    for shift in range(0, period_ns, step):
        after = tuple(sorted((x - shift) % period_ns for x in ticks))
        clearance = min(_distance(x, span, period_ns) for x in after for span in spans)
        if best is None or clearance > best.clearance_ns:
            best = Placement(shift, after, clearance)
    assert best is not None
    return best


def first_deadline(base_ns: int, shift_ns: int, period_ns: int, now_ns: int) -> int:
    """The earliest time at the placed phase (``base_ns`` + ``shift_ns``, mod the period)
    at least ``FIRST_LEAD_NS`` after ``now_ns``. ``base_ns`` is a period after ENABLE, so
    the result is never later than it by more than ``FIRST_LEAD_NS`` and the time since
    ENABLE, however long the period (the DSP's watchdog runs from ENABLE)."""
    earliest = now_ns + FIRST_LEAD_NS
    return earliest + (base_ns + shift_ns - earliest) % period_ns


def place(
    base_ns: int, period_ns: int, grid: TickGrid, floor_offset_ns: int | None, now_ns: int
) -> tuple[int, Placement | str]:
    """The loop's first deadline, clear of the tick and of the floor's deadlines
    ``floor_offset_ns`` after the loop's (None: no floor), and how it was placed; or
    ``base_ns`` (a period after ENABLE) and why nothing was placed."""
    placed = clear_shift(base_ns, period_ns, grid, keep_clear_ns(period_ns, floor_offset_ns))
    if isinstance(placed, str):
        return base_ns, placed
    return first_deadline(base_ns, placed.shift_ns, period_ns, now_ns), placed


def _distance(x: int, span: tuple[int, int], period_ns: int) -> int:
    """How far ``x`` is from ``span`` on a circle of ``period_ns`` (0 inside it)."""
    lo, hi = span[0] % period_ns, span[1] % period_ns
    inside = lo <= x <= hi if lo <= hi else (x >= lo or x <= hi)
    return 0 if inside else min((lo - x) % period_ns, (x - hi) % period_ns)


__all__ = [
    "Placement",
    "TickGrid",
    "clear_shift",
    "first_deadline",
    "keep_clear_ns",
    "measure",
    "place",
    "tick_period_ns",
]

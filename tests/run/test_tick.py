"""The kernel tick's grid (measured on fake clocks) and the loop's phase clear of it."""

from __future__ import annotations

import pytest

from hil_bench.run.tick import (
    FIRST_LEAD_NS,
    FLOOR_WINDOW_NS,
    LOOP_WINDOW_NS,
    Placement,
    TickGrid,
    _grid,
    clear_shift,
    first_deadline,
    keep_clear_ns,
    measure,
)

PERIOD_NS = 4_000_000  # CONFIG_HZ=250
CYCLE_NS = 1_000_000


class FakeTick:
    """A monotonic clock that moves ``read_ns`` a read, and a coarse clock that steps at
    ``phase_ns`` + k * period; the k-th tick takes the CPU for ``gap_ns[k]`` first (this
    CPU's own handler: the spin sees the step only after it), and ``extra`` are stray steps
    (a CPU leaving idle)."""

    def __init__(
        self,
        phase_ns: int,
        *,
        gap_ns: list[int] | None = None,
        extra: tuple[int, ...] = (),
        steps: bool = True,
        read_ns: int = 500,
    ) -> None:
        self.t = 10 * PERIOD_NS + 1_234
        self.phase_ns, self.gap_ns, self.extra = phase_ns, gap_ns or [0], extra
        self.steps, self.read_ns = steps, read_ns

    def _ticks_before(self, t: int) -> int:
        return (t - self.phase_ns) // PERIOD_NS

    def now_ns(self) -> int:
        k = self._ticks_before(self.t)
        self.t += self.read_ns
        if self._ticks_before(self.t) > k:  # a tick came: its handler first
            self.t += self.gap_ns[(k + 1) % len(self.gap_ns)]
        return self.t

    def coarse_ns(self) -> int:
        if not self.steps:
            return 0
        seen = self.phase_ns + self._ticks_before(self.t) * PERIOD_NS
        return max([seen, *(x for x in self.extra if x <= self.t)])


def _measure(fake: FakeTick, **kw: object) -> TickGrid | str:
    return measure(fake.now_ns, fake.coarse_ns, period_ns=PERIOD_NS, cmdline="quiet", **kw)  # type: ignore[arg-type]


def _near(a: int, b: int, tol: int) -> bool:
    return min((a - b) % PERIOD_NS, (b - a) % PERIOD_NS) <= tol


def test_the_grid_is_when_the_coarse_clock_steps():
    fake = FakeTick(phase_ns=1_700_000)
    grid = _measure(fake)
    assert isinstance(grid, TickGrid) and grid.period_ns == PERIOD_NS
    assert _near(grid.start_ns, 1_700_000, 2 * fake.read_ns)
    assert grid.spread_ns <= 2 * fake.read_ns


def test_a_step_seen_after_this_cpus_handler_is_dated_to_the_handlers_start():
    """Steps seen 40 µs late, after this CPU's own handler, and one stray early step:
    every kept sample is the poll before the gap, so the grid is the ticks' start."""
    fake = FakeTick(phase_ns=2_000_000, gap_ns=[0, 40_000, 0, 40_000, 40_000, 40_000])
    fake.extra = (fake.t + 600_000,)  # a stray step 600 µs into the first sample's wait
    grid = _measure(fake)
    assert isinstance(grid, TickGrid)
    assert _near(grid.start_ns, 2_000_000, 2 * fake.read_ns)
    assert grid.spread_ns <= 2 * fake.read_ns  # the handler's length is not in it


def test_a_step_behind_a_long_preemption_is_dropped():
    """A 250 µs gap (the floor's spin, a stall of the host) hides when the tick came."""
    fake = FakeTick(phase_ns=300_000, gap_ns=[250_000, 0])
    grid = _measure(fake)
    assert isinstance(grid, TickGrid) and _near(grid.start_ns, 300_000, 2 * fake.read_ns)
    hidden = _measure(FakeTick(phase_ns=300_000, gap_ns=[250_000]))
    assert isinstance(hidden, str) and "could not be seen" in hidden


def test_a_cluster_across_the_periods_wrap_is_one_cluster():
    """Ticks at the very end of the period, samples on both sides of the wrap."""
    fake = FakeTick(phase_ns=PERIOD_NS - 1_000)
    grid = _measure(fake)
    assert isinstance(grid, TickGrid) and _near(grid.start_ns, PERIOD_NS - 1_000, 2_000)


def test_steps_scattered_over_the_period_are_unsteady_and_place_nothing():
    why = _grid([0, 900_000, 1_800_000, 2_700_000, 3_500_000, 450_000], PERIOD_NS)
    assert isinstance(why, str) and "unsteady" in why


def test_no_step_skewed_ticks_or_no_jiffy_say_why():
    why = _measure(FakeTick(phase_ns=0, steps=False, read_ns=50_000))
    assert isinstance(why, str) and "did not step" in why
    fake = FakeTick(phase_ns=0)
    skewed = measure(fake.now_ns, fake.coarse_ns, period_ns=PERIOD_NS, cmdline="a skew_tick=1")
    assert isinstance(skewed, str) and "skew_tick=1" in skewed
    none = measure(fake.now_ns, fake.coarse_ns, period_ns=1, cmdline="")
    assert isinstance(none, str) and "no scheduler tick" in none


def _clearance(after_ns: int, spans: list[tuple[int, int]]) -> int:
    """Distance from ``after_ns`` to the nearest span, by brute force on a 1 µs circle."""
    inside = {x % CYCLE_NS for lo, hi in spans for x in range(lo, hi + 1, 1000)}
    return min(abs(after_ns - x) for x in inside for x in (x - CYCLE_NS, x, x + CYCLE_NS))


@pytest.mark.parametrize("start_ns", [0, 123_456, 999_999, 37_000_000_017])
def test_the_tick_lands_in_the_middle_of_the_widest_free_span(start_ns: int):
    spans = keep_clear_ns(CYCLE_NS, 600_000)
    grid = TickGrid(PERIOD_NS, start_ns, 0)
    t0 = 5_000_000_000
    placed = clear_shift(t0, CYCLE_NS, grid, spans)
    assert isinstance(placed, Placement) and 0 <= placed.shift_ns < CYCLE_NS
    (after,) = placed.after_deadline_ns
    assert after == (start_ns - t0 - placed.shift_ns) % CYCLE_NS  # what the loop will see
    # the free spans: from the loop's span to the floor's (the wider) and on to the next cycle
    free_lo, free_hi = LOOP_WINDOW_NS[1], 600_000 + FLOOR_WINDOW_NS[0]
    assert abs(after - (free_lo + free_hi) // 2) <= CYCLE_NS // 200
    assert placed.clearance_ns == pytest.approx(_clearance(after, spans), abs=1000)


def test_two_tick_phases_a_cycle_both_keep_clear():
    """A tick every 2.5 ms steps at two phases of a 1 ms cycle, 500 µs apart."""
    spans = keep_clear_ns(CYCLE_NS, None)
    placed = clear_shift(0, CYCLE_NS, TickGrid(2_500_000, 70_000, 0), spans)
    assert isinstance(placed, Placement) and len(placed.after_deadline_ns) == 2
    a, b = placed.after_deadline_ns
    assert b - a == 500_000
    assert min(_clearance(x, spans) for x in (a, b)) >= placed.clearance_ns - 1000 > 0


def test_a_tick_at_too_many_phases_is_not_dodged():
    why = clear_shift(0, CYCLE_NS, TickGrid(3_333_333, 0, 0), keep_clear_ns(CYCLE_NS, None))
    assert isinstance(why, str) and "phases" in why


def test_spans_wider_than_the_cycle_leave_nothing_to_place():
    why = clear_shift(0, 250_000, TickGrid(PERIOD_NS, 0, 0), keep_clear_ns(250_000, None))
    assert isinstance(why, str) and "whole" in why


@pytest.mark.parametrize("period_ns", [1_000_000, 6_000_000, 20_000_000])
@pytest.mark.parametrize("shift_ns", [0, 1, 499_999, 999_999])
def test_the_placed_first_deadline_is_never_much_later_than_enables(period_ns, shift_ns):
    """The DSP's watchdog (10 ms by default) runs from ENABLE: the first deadline keeps the
    placed phase but comes at most FIRST_LEAD_NS after a period from ENABLE, whatever the
    period (a shift of up to a period on top of it tripped the watchdog at 6 ms)."""
    shift_ns = shift_ns * period_ns // 1_000_000
    enabled = 7_000_123_456
    for late_ns in (0, 50_000, 900_000):  # how long after ENABLE the placement runs
        now = enabled + late_ns
        t0 = first_deadline(enabled + period_ns, shift_ns, period_ns, now)
        assert (t0 - (enabled + period_ns + shift_ns)) % period_ns == 0  # the placed phase
        assert now + FIRST_LEAD_NS <= t0 < now + FIRST_LEAD_NS + period_ns

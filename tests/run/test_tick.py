"""The kernel tick's grid (measured on fake clocks) and the loop's phase clear of it."""

from __future__ import annotations

import pytest

from hil_bench.run.tick import (
    FLOOR_WINDOW_NS,
    LOOP_WINDOW_NS,
    Placement,
    TickGrid,
    clear_shift,
    keep_clear_ns,
    measure,
)

PERIOD_NS = 4_000_000  # CONFIG_HZ=250
CYCLE_NS = 1_000_000


class FakeTick:
    """A monotonic clock that moves ``read_ns`` a read and a coarse clock that steps at
    ``phase_ns`` + k * period (seen ``late_ns[k]`` late), plus at the times in ``extra``."""

    def __init__(
        self,
        phase_ns: int,
        *,
        late_ns: list[int] | None = None,
        extra: tuple[int, ...] = (),
        steps: bool = True,
        read_ns: int = 500,
    ) -> None:
        self.t = 10 * PERIOD_NS + 1_234
        self.phase_ns, self.late_ns, self.extra = phase_ns, late_ns or [], extra
        self.steps, self.read_ns = steps, read_ns

    def now_ns(self) -> int:
        self.t += self.read_ns
        return self.t

    def coarse_ns(self) -> int:
        if not self.steps:
            return 0
        k = (self.t - self.phase_ns) // PERIOD_NS
        seen = self.phase_ns + k * PERIOD_NS
        late = self.late_ns[k % len(self.late_ns)] if self.late_ns else 0
        if self.t < seen + late:  # this step is not seen yet: the one before is
            seen -= PERIOD_NS
        passed = [x for x in self.extra if x <= self.t]
        return max([seen, *passed])


def _measure(fake: FakeTick, **kw: object) -> TickGrid | str:
    return measure(fake.now_ns, fake.coarse_ns, period_ns=PERIOD_NS, cmdline="quiet", **kw)  # type: ignore[arg-type]


def test_the_grid_is_the_coarse_clocks_step_seen_by_a_spin():
    fake = FakeTick(phase_ns=1_700_000)
    grid = _measure(fake)
    assert isinstance(grid, TickGrid) and grid.period_ns == PERIOD_NS
    assert 0 <= (grid.end_ns - 1_700_000) % PERIOD_NS <= fake.read_ns * 2
    assert grid.spread_ns <= fake.read_ns * 2


def test_a_step_seen_late_by_some_samples_is_the_earliest_one_half_of_them_follow():
    """Steps seen 40 µs late (this CPU's own handler) and one stray early step (a CPU
    leaving idle): the grid is where the steady half of the samples begins."""
    fake = FakeTick(phase_ns=2_000_000, late_ns=[0, 40_000, 0, 40_000, 0, 40_000])
    fake.extra = (fake.t + 600_000,)  # a step 600 µs into the first sample's wait
    grid = _measure(fake)
    assert isinstance(grid, TickGrid)
    assert (grid.end_ns - 2_000_000) % PERIOD_NS <= 2 * fake.read_ns
    assert 40_000 - 2 * fake.read_ns <= grid.spread_ns <= 40_000 + 2 * fake.read_ns


def test_steps_scattered_over_the_period_are_unsteady_and_place_nothing():
    late = [0, 900_000, 1_800_000, 2_700_000, 3_500_000, 450_000]
    why = _measure(FakeTick(phase_ns=0, late_ns=late))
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


@pytest.mark.parametrize("end_ns", [0, 123_456, 999_999, 37_000_000_017])
def test_the_tick_lands_in_the_middle_of_the_widest_free_span(end_ns: int):
    spans = keep_clear_ns(CYCLE_NS, 600_000)
    grid = TickGrid(PERIOD_NS, end_ns, 0)
    t0 = 5_000_000_000
    placed = clear_shift(t0, CYCLE_NS, grid, spans)
    assert isinstance(placed, Placement) and 0 <= placed.shift_ns < CYCLE_NS
    (after,) = placed.after_deadline_ns
    assert after == (end_ns - t0 - placed.shift_ns) % CYCLE_NS  # what the loop will see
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

"""Real time: how long the loop waits for an answer, on the simulated clock."""

from __future__ import annotations

import pytest

from hil_bench.bus.codec import ActuatorCommand
from hil_bench.core.clock import MonotonicClock, SimClock
from hil_bench.run.loop import ControlLoop

PERIOD_NS = 1_000_000


class _SilentLink:
    """A link whose command is never answered; it records the wait's limit."""

    last_cmd_ns = 0

    def __init__(self) -> None:
        self.limits: list[int] = []

    def command(self, cmd: ActuatorCommand) -> int:
        return 1

    def poll(self) -> None:
        pass

    def answered(self, seq: int) -> bool:
        return False

    def await_answer(self, seq: int, limit_ns: int, now_ns: object) -> bool:
        self.limits.append(limit_ns)
        return False


class _ApartPeer:
    pumped = False

    def pump(self) -> None:
        pass


def _wait_limit(period_ns: int) -> tuple[int, int, ControlLoop]:
    """(deadline, the unanswered wait's limit, the loop) of one exchange at ``period_ns``."""
    clock, link = SimClock(), _SilentLink()
    loop = ControlLoop(
        plan=None, link=link, peer=_ApartPeer(), supervisor=None, recorder=None, inj=None,
        interrupt=None, clock=clock, wall_now=clock.now_ns, stopwatch=clock.now_ns,
        period_s=period_ns / 1e9, period_ns=period_ns, answer_timeout_ns=10**9,
        lockstep=False,
    )  # fmt: skip
    deadline_ns = 5 * period_ns
    loop._exchange(ActuatorCommand((0.0, 0.0), (0, 0)), deadline_ns)
    (limit,) = link.limits
    return deadline_ns, limit, loop


def test_an_unanswered_wait_ends_before_the_next_cycles_spin():
    """A wait that ended 50 µs before the next deadline ran into that cycle when it timed
    out, and the cycle woke late (seen with ftrace)."""
    deadline_ns, limit, loop = _wait_limit(PERIOD_NS)
    spin_ns = MonotonicClock().spin_ns  # the real-time clock's busy-wait before a deadline
    assert deadline_ns < limit <= deadline_ns + PERIOD_NS - spin_ns - 50_000
    assert loop.samples.rtt_us == []  # no answer: no round trip


@pytest.mark.parametrize("period_us", [250, 300, 400, 1000, 2000])
def test_the_wait_keeps_at_least_half_of_a_short_period(period_us: int) -> None:
    """A fixed 300 µs margin left nothing to wait at the schema's shortest periods (250 µs:
    every cycle ran on the previous answer)."""
    period_ns = period_us * 1000
    deadline_ns, limit, _ = _wait_limit(period_ns)
    assert deadline_ns + period_ns // 2 <= limit < deadline_ns + period_ns

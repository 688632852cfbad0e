"""Real time: how long the loop waits for an answer, on the simulated clock."""

from __future__ import annotations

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


def test_an_unanswered_wait_ends_before_the_next_cycles_spin():
    """A wait that ended 50 µs before the next deadline ran into that cycle when it timed
    out: the loop got going again 22-146 µs after the deadline (measured with ftrace)."""
    clock, link = SimClock(), _SilentLink()
    loop = ControlLoop(
        plan=None, link=link, peer=_ApartPeer(), supervisor=None, recorder=None, inj=None,
        interrupt=None, clock=clock, wall_now=clock.now_ns, stopwatch=clock.now_ns,
        period_s=PERIOD_NS / 1e9, period_ns=PERIOD_NS, answer_timeout_ns=10**9,
        lockstep=False,
    )  # fmt: skip
    deadline_ns = 5 * PERIOD_NS
    loop._exchange(ActuatorCommand((0.0, 0.0), (0, 0)), deadline_ns)
    (limit,) = link.limits
    spin_ns = MonotonicClock().spin_ns  # the real-time clock's busy-wait before a deadline
    assert deadline_ns < limit <= deadline_ns + PERIOD_NS - spin_ns - 50_000
    assert loop.samples.rtt_us == []  # no answer: no round trip

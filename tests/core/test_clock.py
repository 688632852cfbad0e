"""``MonotonicClock`` on a fake time source: what it sleeps to, not how long it takes."""

from __future__ import annotations

import pytest

from hil_bench.core import clock as clock_mod
from hil_bench.core.clock import MonotonicClock


class _PreemptedTime:
    """``time.monotonic_ns`` and the sleeps on a fake timeline whose thread is preempted
    for ``preempt_ns`` right after its first clock read (as the reference floor's spin
    preempted the real-time loop there), then advances 1 µs per read (a spin)."""

    def __init__(self, preempt_ns: int) -> None:
        self.now = 0
        self.preempt_ns = preempt_ns
        self.reads = 0

    def monotonic_ns(self) -> int:
        t = self.now
        self.reads += 1
        self.now += self.preempt_ns if self.reads == 1 else 1_000
        return t

    def sleep(self, seconds: float) -> None:  # relative, as time.sleep
        self.now += int(seconds * 1e9)

    def sleep_until_ns(self, deadline_ns: int) -> None:  # absolute, as clock_nanosleep
        self.now = max(self.now, deadline_ns)


@pytest.mark.parametrize("spin_ns", [0, 200_000])
def test_a_preemption_after_reading_the_clock_is_not_slept_again(
    monkeypatch: pytest.MonkeyPatch, spin_ns: int
) -> None:
    fake = _PreemptedTime(preempt_ns=500_000)
    monkeypatch.setattr(clock_mod.time, "monotonic_ns", fake.monotonic_ns)
    monkeypatch.setattr(clock_mod.time, "sleep", fake.sleep)
    monkeypatch.setattr(clock_mod, "_sleep_until_ns", fake.sleep_until_ns, raising=False)
    deadline_ns = 1_000_000
    MonotonicClock(spin_ns=spin_ns).sleep_until(deadline_ns)
    # a relative sleep of the time left at the first read wakes 500 µs late here
    assert deadline_ns <= fake.now <= deadline_ns + 5_000


def test_the_real_absolute_sleep_returns_at_or_after_its_deadline() -> None:
    c = MonotonicClock(spin_ns=0)
    deadline_ns = c.now_ns() + 2_000_000
    c.sleep_until(deadline_ns)
    assert c.now_ns() >= deadline_ns  # a lower bound only: how late it is is the VM's


@pytest.mark.parametrize("rc", [22, 38])  # EINVAL, ENOSYS
def test_a_refused_absolute_sleep_sleeps_relatively_instead_of_spinning(
    monkeypatch: pytest.MonkeyPatch, rc: int
) -> None:
    """``clock_nanosleep`` returns its error; ignored, a refusal returned at once and
    ``sleep_until`` spun on it under SCHED_FIFO."""
    fake = _PreemptedTime(preempt_ns=0)
    monkeypatch.setattr(clock_mod.time, "monotonic_ns", fake.monotonic_ns)
    monkeypatch.setattr(clock_mod.time, "sleep", fake.sleep)
    calls: list[int] = []

    def refusing(clock_id: int, flags: int, ts: object, rem: None) -> int:
        calls.append(flags)
        return rc

    monkeypatch.setattr(clock_mod, "_sleep_until_ns", clock_mod.absolute_sleep(refusing))
    deadline_ns = 50_000_000
    MonotonicClock(spin_ns=0).sleep_until(deadline_ns)
    assert fake.now >= deadline_ns
    assert len(calls) == 1  # slept once, relatively, not spun on the refusing call

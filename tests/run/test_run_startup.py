"""Start-up under load: the first command follows ENABLED within one period (issue 10, item 5).

The DSP's watchdog runs from ENABLE on. Whatever the host prepares (references,
the controller's first state, the loop) must be done before ENABLE, and the
first cycle is due one period after ENABLED was seen, never skipped.
"""

from __future__ import annotations

from pathlib import Path

from hil_bench.control import hybrid
from hil_bench.core.clock import SimClock
from hil_bench.run.pacer import Pacer
from hil_bench.run.runner import RunOptions, StopKind, run_scenario
from hil_bench.scenario.schema import load_scenario

SC = Path(__file__).resolve().parents[2] / "scenarios"
SLOW_NS = 50_000_000  # 50 ms of "preparation", five times the DSP's 10 ms watchdog


def test_slow_preparation_happens_before_enable_not_between_enable_and_the_first_command(
    monkeypatch,
):
    """A loaded machine, as an injected clock: making the controller's first state takes
    50 ms of the run's (and the lock-step DSP's) time."""
    clock = SimClock()
    original = hybrid.initial_state

    def slow_initial_state(params, measurement):  # type: ignore[no-untyped-def]
        clock.advance(SLOW_NS)
        return original(params, measurement)

    monkeypatch.setattr(hybrid, "initial_state", slow_initial_state)
    sc = load_scenario(SC / "glass_plate_contact.yaml")
    r = run_scenario(
        sc,
        RunOptions(recording=False, handle_sigint=False, canlog=None, clock=clock, duration_s=0.3),
    )
    rep = r.report
    assert r.stop.kind is StopKind.END, rep.abort_reason
    assert rep.faults == []  # no watchdog trip
    # the DSP's own measure: the longest gap between ENABLE / commands it saw
    assert rep.timing.dsp_max_cmd_interval_us <= sc.period_us


def test_the_first_cycle_is_due_one_period_after_enabled_and_never_skipped():
    clock = SimClock(start_ns=1_000_000_000)
    enabled_ns = clock.now_ns()
    pacer = Pacer(clock, 1_000_000, enabled_ns + 1_000_000, realtime=True)
    clock.advance(30_000_000)  # the machine stalled 30 ms right after ENABLED
    deadline, woke = pacer.wait(0)
    assert deadline == enabled_ns + 1_000_000
    assert not pacer.skip(0, 100, woke - deadline)  # the first command goes out at once
    deadline, woke = pacer.wait(1)
    assert pacer.skip(1, 100, woke - deadline)  # later cycles that late are skipped
    assert not pacer.skip(99, 100, woke - deadline)  # the last one is not
    assert pacer.skipped == 1


def test_lockstep_pacing_never_skips():
    clock = SimClock()
    pacer = Pacer(clock, 1_000_000, 1_000_000, realtime=False)
    clock.advance(50_000_000)
    deadline, woke = pacer.wait(5)
    assert not pacer.skip(5, 100, woke - deadline)

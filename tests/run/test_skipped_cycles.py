"""The controller's time step after cycles the loop did not run (issue 10: load).

In real time a cycle woken more than a period late is skipped, and a host stall sends
no command for many cycles. The controller then steps once over several periods; with
a one-period dt the angle moved meanwhile became a velocity spike (a 30 ms pause at
20 deg/s: ≈280 deg/s through the filter) and the D term a saturated command, on a real
hand as on the emulator. The loop passes the time since the controller's last step.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from hil_bench.control import hybrid
from hil_bench.run.pacer import Pacer
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

SC = Path(__file__).resolve().parents[2] / "scenarios"
LATE_AT = 100  # the cycle whose wake-up comes late
LATE_S = 0.03  # the machine's pause: 30 periods


@pytest.mark.realtime
def test_after_skipped_cycles_the_controller_steps_over_the_time_that_passed(monkeypatch):
    steps: list[tuple[float, float]] = []  # (t_s of the cycle, dt_s the controller got)
    wait, step = Pacer.wait, hybrid.step

    def late_wait(self: Pacer, k: int) -> tuple[int, int]:
        deadline, woke = wait(self, k)
        if k == LATE_AT:  # the OS wakes the loop late, as a loaded machine does
            time.sleep(LATE_S)
            woke = self.clock.now_ns()
        return deadline, woke

    def recorded_step(state, meas, ref, dt_s, params):  # type: ignore[no-untyped-def]
        steps.append((ref.t_s, dt_s))
        return step(state, meas, ref, dt_s, params)

    monkeypatch.setattr(Pacer, "wait", late_wait)
    monkeypatch.setattr(hybrid, "step", recorded_step)
    sc = load_scenario(
        SC / "glass_plate_contact.yaml",
        ["mode=realtime", "dsp.watchdog_ms=100", "host.max_missing_cycles=200"],
    )
    run_scenario(sc, RunOptions(recording=False, handle_sigint=False, duration_s=0.4))
    t = np.array([s[0] for s in steps])
    dt = np.array([s[1] for s in steps])
    gaps = np.diff(t)
    assert gaps.max() >= 10e-3, "the late wake-up skipped no cycle"
    # each step's dt is the schedule time since the previous step, skipped cycles included
    np.testing.assert_allclose(dt[1:], gaps, rtol=1e-9, atol=1e-12)

"""Settling and the switch's jump on a trace with cycles the loop did not run.

In real time a cycle woken more than a period late is skipped: its row has the time and
the lateness, and NaN for every measurement. Counted as a sample outside the band, one
skipped cycle near the end of a run made the settling time the whole torque phase
(``scenarios/realtime_contact.yaml``: 1.1-1.7 s for a torque settled in 0.15 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from hil_bench.checks.switch import switch_metrics
from hil_bench.control import ControlEvent
from hil_bench.output.sections import SwitchSummary
from hil_bench.output.trace import COL, TraceBuffer

TARGET_NMM = 300.0
SWITCH_AT = 100  # the cycle of the switch
N = 1000


def trace(*, skipped: list[int], excursion_at: int | None = None) -> TraceBuffer:
    """1 kHz rows: the torque rises into the band 50 cycles after the switch and stays."""
    buf = TraceBuffer(N)
    buf.rows = N
    k = np.arange(N)
    buf.data[:, COL["t_s"]] = k / 1000.0
    torque = np.where(k < SWITCH_AT + 50, TARGET_NMM * 0.5, TARGET_NMM)
    if excursion_at is not None:
        torque[excursion_at] = TARGET_NMM * 1.3
    buf.data[:, COL["text2_nmm"]] = torque
    buf.data[:, COL["ujoint2_nmm"]] = np.where(k < SWITCH_AT, 100.0, 104.0)
    for s in skipped:  # what ``skipped_row`` leaves: the time, no sample
        buf.data[s, COL["text2_nmm"]] = np.nan
        buf.data[s, COL["ujoint2_nmm"]] = np.nan
    return buf


def metrics(buf: TraceBuffer) -> SwitchSummary:
    switch = ControlEvent("switch", SWITCH_AT / 1000.0, "flexion", "position", "torque", 30.0)
    return switch_metrics(
        buf, [(SWITCH_AT, switch)], target_nmm=TARGET_NMM, band_pct=10, torque_dof="flexion"
    )


def test_a_skipped_cycle_is_not_a_sample_outside_the_band() -> None:
    clean = metrics(trace(skipped=[]))
    assert clean.settling_time_s == pytest.approx(0.05)
    assert metrics(trace(skipped=[900, 990])).settling_time_s == clean.settling_time_s


def test_a_real_excursion_after_a_skipped_cycle_still_counts() -> None:
    m = metrics(trace(skipped=[850], excursion_at=900))
    assert m.settling_time_s == pytest.approx(0.801)  # to the cycle after the excursion
    assert m.overshoot_pct is not None and abs(m.overshoot_pct - 30.0) < 1e-9


def test_a_torque_phase_that_ends_outside_the_band_has_not_settled() -> None:
    assert metrics(trace(skipped=[998], excursion_at=999)).settling_time_s is None
    # the last sample, not the last row: a skipped last row does not make it settled
    assert metrics(trace(skipped=[999], excursion_at=998)).settling_time_s is None


def test_settling_ends_at_the_first_sample_inside_the_band_not_at_a_skipped_row() -> None:
    # the torque enters the band at cycle 150; with 150-152 skipped, 153 is the first sample
    assert metrics(trace(skipped=[150, 151, 152])).settling_time_s == pytest.approx(0.053)


def test_the_jump_is_from_the_last_command_sent_before_the_switch() -> None:
    """A skipped cycle sends nothing and the DSP holds the last command: the actuator
    still steps from it to the switch cycle's command."""
    assert metrics(trace(skipped=[])).max_jump_nmm == 4.0
    assert metrics(trace(skipped=[SWITCH_AT - 1])).max_jump_nmm == 4.0
    assert metrics(trace(skipped=[SWITCH_AT - 2, SWITCH_AT - 1])).max_jump_nmm == 4.0
    assert metrics(trace(skipped=[SWITCH_AT + 1])).max_jump_nmm == 4.0

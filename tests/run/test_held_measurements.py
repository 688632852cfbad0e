"""The velocity estimate after a burst of missing DSP answers (issue 10: stale data).

While answers are missing the host holds the last measurement. The controller used to
difference the held angle as if it were new (the estimate decayed to zero) and then
the fresh one over one period: the whole held interval's motion in 1 ms. 20 lost
encoder frames at 20 deg/s made a 381 deg/s estimate and a saturated command. The
estimate now differentiates over the time between the samples.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil_bench.output.trace import COL
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "glass_plate_contact.yaml"
LOST = 20  # encoder frames lost in a row, in free space (the plate is at 26 deg, 1.3 s)


def test_after_lost_answers_the_command_has_no_velocity_spike():
    sc = load_scenario(
        PAPER,
        [
            "faults=[{kind: bus_drop, at_s: 0.5, duration_s: 0.1, direction: to_host, "
            f"messages: [ENCODERS], count: {LOST}}}]",
            f"host.max_missing_cycles={LOST + 10}",
            "duration_s=0.7",
            "expect={}",
        ],
    )
    res = run_scenario(sc, RunOptions(recording=False, handle_sigint=False))
    d = res.trace.data[: res.trace.rows]
    held = np.flatnonzero(d[:, COL["fresh"]] == 0)
    assert len(held) >= LOST, "the burst held no measurement"
    first, last = held[0], held[-1]
    after = d[last + 1 : last + 51, :]  # the 50 ms after the burst
    assert after[:, COL["fresh"]].all(), "answers did not come back after the burst"
    # the finger follows the ramp in free space: it never moves backwards or at twice
    # the reference speed
    speed = float(np.abs(d[first - 10 : last + 51, COL["ref_vel2_deg_s"]]).max())
    assert speed > 0.0
    vel = d[first : last + 51, COL["vel2_deg_s"]]
    assert vel.min() >= 0.0 and vel.max() <= 2.0 * speed, (vel.min(), vel.max())
    # after the burst the position error only shrinks (the finger is ahead of the held
    # angle), so the command can exceed the hold's largest by at most the D term's share
    # of a velocity error of the reference speed
    kd = sc.controller.gains.kd_nmm_s_per_deg
    u_hold = float(np.abs(d[first : last + 1, COL["ujoint2_nmm"]]).max())
    u_after = float(np.abs(after[:, COL["ujoint2_nmm"]]).max())
    assert u_after <= u_hold + kd * speed, (u_after, u_hold)
    sat = sc.controller.actuators.saturation_nmm
    assert np.abs(after[:, [COL["cmd1_nmm"], COL["cmd2_nmm"]]]).max() < sat

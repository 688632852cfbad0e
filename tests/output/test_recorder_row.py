"""A cycle's trace row: every value lands in the column of its name."""

from __future__ import annotations

import math

from hil_bench.control import Measurement
from hil_bench.control.hybrid import ControlOutput, Mode
from hil_bench.output.trace import COL, COLUMNS, Recorder


def test_cycle_row_writes_each_value_into_the_column_named_for_it():
    rec = Recorder(3)
    out = ControlOutput(
        actuator_nmm=(91.0, 92.0),
        joint_nmm=(15.0, 16.0),
        modes=(Mode.TORQUE, Mode.POSITION),
        torque_desired_nmm=(13.0, 14.0),
        torque_external_nmm=(11.0, 12.0),
        velocity_deg_s=(7.0, 8.0),
        saturated=(False, False),
    )
    rec.cycle_row(
        1,
        0.5,
        (1.0, 2.0),
        (3.0, 4.0),
        Measurement((5.0, 6.0), (9.0, 10.0), 1),
        out,
        (17.0, 18.0),
        lateness_us=21.0,
        ctrl_us=22.0,
        loop_us=23.0,
        fresh=True,
        dsp_state=2.0,
    )
    want = {
        "t_s": 0.5, "ref_pos1_deg": 1.0, "ref_pos2_deg": 2.0, "ref_vel1_deg_s": 3.0,
        "ref_vel2_deg_s": 4.0, "pos1_deg": 5.0, "pos2_deg": 6.0, "vel1_deg_s": 7.0,
        "vel2_deg_s": 8.0, "tmeas1_nmm": 9.0, "tmeas2_nmm": 10.0, "text1_nmm": 11.0,
        "text2_nmm": 12.0, "td1_nmm": 13.0, "td2_nmm": 14.0, "ujoint1_nmm": 15.0,
        "ujoint2_nmm": 16.0, "cmd1_nmm": 17.0, "cmd2_nmm": 18.0,
        "mode1": float(Mode.TORQUE), "mode2": float(Mode.POSITION), "lateness_us": 21.0,
        "ctrl_us": 22.0, "loop_us": 23.0, "fresh": 1.0, "dsp_state": 2.0,
    }  # fmt: skip
    assert sorted(want) == sorted(COLUMNS)
    row = rec.buf.data[1]
    assert {name: float(row[COL[name]]) for name in COLUMNS} == want
    assert rec.buf.rows == 2 and all(math.isnan(x) for x in rec.buf.data[0])

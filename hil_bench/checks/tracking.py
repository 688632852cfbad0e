"""The paper's tracking metrics.

Windows (written down, as the paper does not say):
- joint 1 (abduction) position error ``θ1,d − θ1``: every cycle of the run;
- joint 2 (flexion) torque error ``T_target − T_ext`` (the task target, not the
  interpolated ``T_d``, so that controllers with and without interpolation are
  judged against the same thing): from the first switch plus
  ``host.torque_window_after_switch_s`` to the end of the torque phase (contact
  loss or the end of the run);
- joint 1 torque variation, max − min of the abduction torque sensor: over
  the contact phase, from the first switch to its end;
- joint 1 position error over a *fixed contact window* as well
  (``joint1_position_*_contact_deg``): ``CONTACT_WINDOW_S`` long, starting
  ``window_after_switch_s`` after the first switch. The whole-run figures mix
  free space and contact in proportions set by the run length; the fixed window
  does not, so a loop whose error grows in contact shows up as a window figure
  that depends on where the window sits (tests/experiments/test_compare.py checks it does not).
"MAE" is the paper's *maximum* absolute error.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from hil_bench.checks import CheckResult, at_most
from hil_bench.output.trace import TraceBuffer
from hil_bench.scenario.schema import TrackingExpect

Array = npt.NDArray[np.float64]

#: Length of the fixed contact window for the joint 1 position error (s): the paper's run
#: has ≈1.7 s of contact, so 1 s fits after the 0.3 s settling allowance.
CONTACT_WINDOW_S = 1.0


def _rmse(e: Array) -> float | None:
    e = e[~np.isnan(e)]
    return float(math.sqrt(float(np.mean(e * e)))) if e.size else None


def _mae(e: Array) -> float | None:
    e = e[~np.isnan(e)]
    return float(np.max(np.abs(e))) if e.size else None


def tracking_metrics(
    buf: TraceBuffer,
    *,
    target_nmm: float,
    switch_cycle: int | None,
    end_cycle: int | None,
    window_after_switch_s: float,
    period_s: float,
    contact_window_s: float = CONTACT_WINDOW_S,
    desired_column: str | None = None,
) -> dict[str, float | None]:
    pos_err = buf.column("ref_pos1_deg") - buf.column("pos1_deg")
    out: dict[str, float | None] = {
        "joint1_position_rmse_deg": _rmse(pos_err),
        "joint1_position_mae_deg": _mae(pos_err),
        "joint2_torque_rmse_nmm": None,
        "joint2_torque_mae_nmm": None,
        "joint1_torque_variation_nmm": None,
        "joint1_position_rmse_contact_deg": None,
        "joint1_position_mae_contact_deg": None,
    }
    if switch_cycle is None:
        return out
    end = buf.rows if end_cycle is None else min(end_cycle, buf.rows)
    start = switch_cycle + round(window_after_switch_s / period_s)
    win_end = start + round(contact_window_s / period_s)
    if win_end <= end:  # only a complete window counts
        out["joint1_position_rmse_contact_deg"] = _rmse(pos_err[start:win_end])
        out["joint1_position_mae_contact_deg"] = _mae(pos_err[start:win_end])
    if start < end:
        # a desired-torque profile (``controller.contact.then``): the error is against
        # what was desired at each cycle, not against the constant target
        want = target_nmm if desired_column is None else buf.column(desired_column)[start:end]
        terr = want - buf.column("text2_nmm")[start:end]
        out["joint2_torque_rmse_nmm"] = _rmse(terr)
        out["joint2_torque_mae_nmm"] = _mae(terr)
    t1 = buf.column("tmeas1_nmm")[switch_cycle:end]
    t1 = t1[~np.isnan(t1)]
    if t1.size:
        out["joint1_torque_variation_nmm"] = float(np.max(t1) - np.min(t1))
    return out


def tracking_checks(
    metrics: dict[str, float | None], expect: TrackingExpect | None
) -> list[CheckResult]:
    if expect is None:
        return []
    out = []
    for key, limit in expect.model_dump().items():
        c = at_most(f"tracking.{key}", metrics.get(key), limit)
        if c is not None:
            out.append(c)
    return out

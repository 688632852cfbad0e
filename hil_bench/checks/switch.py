"""Contact-switch behaviour: count, time, bumpless jump, overshoot, settling, loss.

- The command jump is ``max |u_joint(k) − u_joint(k−1)|`` on the switching DoF
  over the switch cycle and the one after it (joint space, N·mm), ``k−1`` being the
  last cycle that sent a command.
- Overshoot is ``(max T_ext − target) / |target|`` in % over the torque phase.
- Settling time is from the switch to the first cycle after which ``T_ext``
  stays inside ``target ± band`` until the torque phase ends. A cycle the loop
  skipped (woken more than a period late) or a stalled one has no sample (NaN):
  it is not a sample outside the band. Counted as one, a single skipped cycle
  near the end of a real-time run made its settling time the whole torque phase.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from hil_bench.checks import CheckResult, at_most
from hil_bench.control import ControlEvent
from hil_bench.output.sections import ContactLoss, SwitchEvent, SwitchSummary
from hil_bench.output.trace import TraceBuffer
from hil_bench.scenario.schema import SwitchExpect


def switch_metrics(
    buf: TraceBuffer,
    events: list[tuple[int, ControlEvent]],
    *,
    target_nmm: float,
    band_pct: float,
    torque_dof: str,
    profiled: bool = False,
) -> SwitchSummary:
    """``profiled``: the desired torque follows a profile after its ramp, so overshoot and
    settling, defined against a constant target, are not measured (None)."""
    switches = [(k, e) for k, e in events if e.kind == "switch" and e.to_mode == "torque"]
    losses = [(k, e) for k, e in events if e.kind == "contact_loss"]
    summary = SwitchSummary(
        count=len(switches),
        events=[
            SwitchEvent(round(e.t_s, 6), e.dof, e.from_mode, e.to_mode, round(e.torque_nmm, 3))
            for _, e in events
            if e.kind == "switch"
        ],
        max_jump_nmm=None,
        overshoot_pct=None,
        settling_time_s=None,
        contact_lost=bool(losses),
        contact_loss_events=[
            ContactLoss(round(e.t_s, 6), e.dof, round(e.torque_nmm, 3)) for _, e in losses
        ],
    )
    jump_nmm: float | None = None  # each measure None unless there was something to measure
    overshoot_pct: float | None = None
    settling_time_s: float | None = None
    first = next(
        ((k, e) for k, e in switches if e.dof == torque_dof), switches[0] if switches else None
    )
    if first is None:
        return summary
    k0, _ = first
    col = "ujoint2_nmm" if torque_dof == "flexion" else "ujoint1_nmm"
    u = buf.column(col)
    # the commands the DSP applied in turn: the last one sent before the switch cycle (a
    # skipped cycle sends nothing, and the DSP holds the last command), the switch
    # cycle's and the next one's
    before = u[:k0][~np.isnan(u[:k0])][-1:]
    after = u[k0 : min(k0 + 2, buf.rows)]
    applied = np.concatenate([before, after[~np.isnan(after)]])
    if applied.size >= 2:
        jump_nmm = float(np.max(np.abs(np.diff(applied))))
    end = next((k for k, e in losses if k > k0), buf.rows)
    text = buf.column("text2_nmm" if torque_dof == "flexion" else "text1_nmm")[k0:end]
    sampled = np.nonzero(~np.isnan(text))[0]
    if sampled.size and target_nmm != 0 and not profiled:
        overshoot_pct = max(
            0.0,
            float(
                (np.nanmax(text * np.sign(target_nmm)) - abs(target_nmm)) / abs(target_nmm) * 100.0
            ),
        )
        band = abs(target_nmm) * band_pct / 100.0
        outside = np.nonzero(np.abs(text - target_nmm) > band)[0]  # NaN: no sample
        t = buf.column("t_s")
        if outside.size == 0:
            settling_time_s = 0.0
        elif outside[-1] < sampled[-1]:  # a sample inside the band came after the last out
            inside = sampled[np.searchsorted(sampled, outside[-1], side="right")]
            settling_time_s = float(t[k0 + inside] - t[k0])
    return dataclasses.replace(
        summary,
        max_jump_nmm=jump_nmm,
        overshoot_pct=overshoot_pct,
        settling_time_s=settling_time_s,
    )


def switch_checks(
    m: SwitchSummary, expect: SwitchExpect | None, *, judged: bool = True
) -> list[CheckResult]:
    out: list[CheckResult] = []
    lost_expected = expect.contact_lost if expect is not None else False
    out.append(
        CheckResult(
            "switch.contact_lost",
            m.contact_lost,
            lost_expected,
            m.contact_lost == lost_expected,
        )
    )
    if expect is None:
        return out
    if expect.count is not None:
        out.append(CheckResult("switch.count", m.count, expect.count, m.count == expect.count))
    if expect.time_s is not None:
        t = m.events[0].t_s if m.events else None
        a, b = expect.time_s
        out.append(CheckResult("switch.time_s", t, [a, b], t is not None and a <= t <= b))
    for c in (
        at_most("switch.max_jump_nmm", m.max_jump_nmm, expect.max_jump_nmm),
        at_most("switch.overshoot_pct", m.overshoot_pct, expect.max_overshoot_pct),
        at_most("switch.settling_time_s", m.settling_time_s, expect.settle_time_s),
    ):
        if c is not None:
            out.append(c)
    return out

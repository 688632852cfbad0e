"""Closed loop, lock-step and in-process: the paper's experiment against the emulated plant.

Free-space approach at 20 deg/s from 0° (flexion reference 0 → 40°, abduction
held at 0), the glass plate at 26° on the first plant (``FIRST_PLANT``:
rigid, white σ 1 N·mm sensor noise; this module's figures were derived on it, the
hand-like default plant is covered by test_compliance, test_contact_window and the
shipped scenarios), a 1 ms period. The controller sees only what the DSP would send: encoder angles
(mapped to joint space) and the joint torque sensor readings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache

import pytest

from firmware_emulator import plant, sensors
from firmware_emulator.params import FIRST_PLANT, PlantParams, load_plant_params, merged
from hil_bench import control
from hil_bench.control.conventional import conventional_params
from hil_bench.core.transmission import actuator_to_joint_angle

DT_S = 1e-3
DURATION_S = 2.5
SPEED_DEG_S = 20.0
END_DEG = 40.0
TARGET_NMM = 300.0
BAND_NMM = 0.05 * TARGET_NMM
SEED = 20261201


@dataclass
class Trace:
    t_s: list[float] = field(default_factory=list)
    joint_deg: list[tuple[float, float]] = field(default_factory=list)
    contact_nmm: list[float] = field(default_factory=list)  # the plant's true plate torque
    outputs: list[control.ControlOutput] = field(default_factory=list)
    events: list[control.ControlEvent] = field(default_factory=list)

    def switches(self) -> list[control.ControlEvent]:
        return [e for e in self.events if e.kind == "switch"]

    def switch_t_s(self) -> float:
        (sw,) = [e for e in self.switches() if e.dof == "flexion"]
        return sw.t_s

    def settling_s(self, values: list[float]) -> float:
        """Time from the switch until ``values`` enter the ±5 % band for good."""
        t_sw = self.switch_t_s()
        last_out = t_sw - DT_S
        for t, v in zip(self.t_s, values, strict=True):
            if t >= t_sw and abs(v - TARGET_NMM) > BAND_NMM:
                last_out = t
        return last_out + DT_S - t_sw

    def rmse_from(self, values: list[float], t0_s: float) -> float:
        err = [(v - TARGET_NMM) ** 2 for t, v in zip(self.t_s, values, strict=True) if t >= t0_s]
        return math.sqrt(sum(err) / len(err))

    def external_nmm(self) -> list[float]:
        return [o.torque_external_nmm[1] for o in self.outputs]

    def abduction_rmse_deg(self) -> float:
        return math.sqrt(sum(q[0] ** 2 for q in self.joint_deg) / len(self.joint_deg))


def reference(t_s: float) -> control.Reference:
    flex = min(END_DEG, SPEED_DEG_S * t_s)
    return control.Reference(t_s, (0.0, flex), (0.0, SPEED_DEG_S if flex < END_DEG else 0.0))


def run(
    cp: control.ControllerParams,
    pp: PlantParams | None = None,
    seed: int = SEED,
    duration_s: float = DURATION_S,
) -> Trace:
    pp = pp or load_plant_params(FIRST_PLANT)
    ps = plant.initial_state(pp, (0.0, 0.0))
    noise = sensors.NoiseSource(seed)
    sigma = pp.sensors.torque_noise_sigma_nmm
    trace = Trace()
    cs = None
    chain = sensors.ChainState()
    for k in range(round(duration_s / DT_S)):
        t_s = k * DT_S
        sample, chain = sensors.read(ps, noise.next_pair(sigma), pp.sensors, chain, DT_S)
        m = control.Measurement(
            actuator_to_joint_angle(sample.actuator_deg), sample.joint_torque_nmm
        )
        if cs is None:
            cs = control.initial_state(cp, m)
        cs, out, events = control.step(cs, m, reference(t_s), DT_S, cp)
        trace.t_s.append(t_s)
        trace.joint_deg.append(ps.joint_deg)
        trace.contact_nmm.append(ps.contact_nmm)
        trace.outputs.append(out)
        trace.events.extend(events)
        ps = plant.step(ps, out.actuator_nmm, True, DT_S, pp)
    return trace


@cache
def hybrid_trace() -> Trace:
    return run(control.ControllerParams())


@cache
def conventional_trace() -> Trace:
    return run(conventional_params())


def summary(name: str, tr: Trace) -> str:
    t_sw = tr.switch_t_s()
    est, true = tr.external_nmm(), tr.contact_nmm
    # The paper's RMSE_T2 compares with T_2,d(i): the ramp for Controller 2, the step for 1.
    td_err = [
        (o.torque_desired_nmm[1] - c) ** 2
        for t, o, c in zip(tr.t_s, tr.outputs, true, strict=True)
        if t >= t_sw
    ]
    abd_max = max(abs(q[0]) for q in tr.joint_deg)
    return (
        f"{name}: switch {t_sw:.3f} s, settling est/true "
        f"{tr.settling_s(est) * 1e3:.0f}/{tr.settling_s(true) * 1e3:.0f} ms, "
        f"torque RMSE after switch+0.3 s est/true {tr.rmse_from(est, t_sw + 0.3):.2f}/"
        f"{tr.rmse_from(true, t_sw + 0.3):.2f} N·mm, from the switch vs 300 "
        f"{tr.rmse_from(true, t_sw):.1f} N·mm, vs T_d {math.sqrt(sum(td_err) / len(td_err)):.1f}"
        f" N·mm, abduction RMSE {tr.abduction_rmse_deg():.4f}° (max {abd_max:.4f}°)"
    )


def test_hybrid_switches_once_near_the_papers_contact_time() -> None:
    tr = hybrid_trace()
    (sw,) = tr.switches()
    assert sw.dof == "flexion"
    assert sw.t_s == pytest.approx(1.3, abs=0.05)  # 26° at 20 deg/s
    assert sw.torque_nmm >= 30.0
    assert [e.kind for e in tr.events] == ["switch"]  # no contact loss, no saturation
    assert all(o.modes[0] is control.Mode.POSITION for o in tr.outputs)


def test_hybrid_reaches_the_target_within_0p3_s_and_stays() -> None:
    tr = hybrid_trace()
    print(summary("hybrid", tr))
    # The controller's external-torque estimate and the plant's true plate torque both
    # enter ±5 % of 300 N·mm within 0.3 s of the switch and stay there to the end.
    assert tr.settling_s(tr.external_nmm()) <= 0.3
    assert tr.settling_s(tr.contact_nmm) <= 0.3
    t_sw = tr.switch_t_s()
    tail = [c for t, c in zip(tr.t_s, tr.contact_nmm, strict=True) if t >= t_sw + 0.3]
    assert len(tail) > 500
    assert all(abs(c - TARGET_NMM) <= BAND_NMM for c in tail)
    assert tr.rmse_from(tr.contact_nmm, t_sw + 0.3) < 5.0


def test_hybrid_abduction_position_error_stays_small() -> None:
    tr = hybrid_trace()
    # The paper reports 0.03° RMSE / 0.04° MAE for Controller 2.
    assert tr.abduction_rmse_deg() < 0.05
    assert max(abs(q[0]) for q in tr.joint_deg) < 0.1


def test_conventional_controller_runs_the_same_experiment() -> None:
    """Controller 1 is reported, not graded: only sanity is asserted."""
    tr = conventional_trace()
    print(summary("conventional", tr))
    print(summary("hybrid", hybrid_trace()))
    assert [e.dof for e in tr.switches()] == ["abduction", "flexion"]
    assert tr.switch_t_s() == pytest.approx(1.3, abs=0.05)
    assert all(o.modes == (control.Mode.TORQUE, control.Mode.TORQUE) for o in tr.outputs[-100:])
    assert all(math.isfinite(c) for c in tr.contact_nmm)
    assert not [e for e in tr.events if e.kind == "contact_loss"]


def test_lock_step_run_is_repeatable() -> None:
    again = run(control.ControllerParams())
    first = hybrid_trace()
    assert again.events == first.events
    assert again.joint_deg == first.joint_deg
    assert again.outputs[-1] == first.outputs[-1]


def test_bouncing_contact_is_detected_and_does_not_wind_into_the_stop() -> None:
    # docs/design.md §4: with little plate damping the seed's gains bounce off the plate.
    pp = load_plant_params(merged(FIRST_PLANT, {"plate": {"damping_nmm_s_per_deg": 2.0}}))
    tr = run(control.ControllerParams(), pp, duration_s=3.0)
    losses = [e for e in tr.events if e.kind == "contact_loss"]
    assert [e.dof for e in losses] == ["flexion"]
    t_loss = losses[0].t_s
    after = [q for t, q in zip(tr.t_s, tr.joint_deg, strict=True) if t >= t_loss]
    assert all(o.modes == (control.Mode.POSITION, control.Mode.POSITION) for o in tr.outputs[-500:])
    # Holding where contact was lost, not wound into the 90° stop or back onto the plate.
    assert max(q[1] for q in after[200:]) < 26.0
    assert max(q[1] for q in after[200:]) - min(q[1] for q in after[200:]) < 0.5

"""The whole controller step with made-up states, times and torques.

Measurements are synthetic: the flexion sensor reading is built as the wanted
external torque plus the controller's own ĝ(θ), so each test states the
external torque directly.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import random

import pytest
from budgets import examples
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_bench.control import (
    ControlEvent,
    ControllerParams,
    ControllerState,
    ControlOutput,
    Measurement,
    Mode,
    Phase,
    Reference,
    initial_state,
    load_controller_params,
    step,
    velocity,
)
from hil_bench.control.conventional import conventional_params
from hil_bench.control.position import gravity_flexion, shape_s_per_deg
from hil_bench.core.transmission import actuator_to_joint_torque, joint_to_actuator_torque

DT = 1e-3
T0 = 12.345  # an arbitrary start time: events must carry reference time, not a cycle count
HYBRID = ControllerParams()
CONVENTIONAL = conventional_params()


def g_hat(params: ControllerParams, theta2_deg: float) -> float:
    gm = params.gravity_model
    return gravity_flexion(theta2_deg, gm.amplitude_nmm, gm.orientation_deg)


def meas(
    params: ControllerParams, theta: tuple[float, float], text: tuple[float, float]
) -> Measurement:
    """A measurement whose *external* torque is ``text`` (sensor = external + ĝ)."""
    return Measurement(theta, (text[0], text[1] + g_hat(params, theta[1])))


def ref(t_s: float, pos: tuple[float, float] = (0.0, 26.0)) -> Reference:
    return Reference(t_s, pos, (0.0, 0.0))


def run(
    params: ControllerParams,
    flexion_text: list[float],
    theta: tuple[float, float] = (0.0, 26.0),
    abduction_text: float = 0.0,
    state: ControllerState | None = None,
    t_start: float = T0,
) -> tuple[ControllerState, list[ControlOutput], list[ControlEvent], list[ControllerState]]:
    """Feed a sequence of flexion external torques at a fixed pose."""
    if state is None:
        state = initial_state(params, meas(params, theta, (0.0, 0.0)))
    outputs: list[ControlOutput] = []
    events: list[ControlEvent] = []
    states: list[ControllerState] = []
    for k, text in enumerate(flexion_text):
        state, out, ev = step(
            state,
            meas(params, theta, (abduction_text, text)),
            ref(t_start + k * DT, theta),
            DT,
            params,
        )
        outputs.append(out)
        events.extend(ev)
        states.append(state)
    return state, outputs, events, states


def kinds(events: list[ControlEvent], kind: str) -> list[ControlEvent]:
    return [e for e in events if e.kind == kind]


# --- switching -----------------------------------------------------------------------------


def test_switch_event_carries_time_dof_direction_and_torque() -> None:
    torques = [0.0] * 10 + [29.0, 31.5] + [300.0] * 10
    state, outputs, events, _ = run(HYBRID, torques)
    (sw,) = kinds(events, "switch")
    assert sw.t_s == pytest.approx(T0 + 11 * DT)
    assert (sw.dof, sw.from_mode, sw.to_mode) == ("flexion", "position", "torque")
    assert sw.torque_nmm == pytest.approx(31.5)
    assert outputs[10].modes == (Mode.POSITION, Mode.POSITION)
    assert outputs[11].modes == (Mode.POSITION, Mode.TORQUE)  # abduction stays (selection S)
    assert state.phase is Phase.CONTACT


def test_gravity_alone_does_not_trigger_the_switch() -> None:
    # At 0° the sensor reads ĝ = 40 N·mm > threshold, but the external torque is zero.
    _, outputs, events, _ = run(HYBRID, [0.0] * 50, theta=(0.0, 0.0))
    assert outputs[0].torque_external_nmm[1] == pytest.approx(0.0, abs=1e-12)
    assert not events


@examples(60)
def test_noise_around_the_threshold_switches_exactly_once(max_examples: int) -> None:
    @settings(max_examples=max_examples, deadline=None)
    @given(st.integers(0, 2**32 - 1))
    def check(seed: int) -> None:
        # A slow rise 15 → 45 N·mm, then sitting on the 30 N·mm threshold, all with noise in
        # [−10, +10] N·mm (a fifth of the samples exactly at ±10, the worst case).
        rng = random.Random(seed)
        base = [15.0 + 30.0 * k / 100 for k in range(100)] + [30.0] * 500
        noise = [
            rng.choice((-10.0, 10.0)) if rng.random() < 0.2 else rng.uniform(-10.0, 10.0)
            for _ in base
        ]
        torques = [b + n for b, n in zip(base, noise, strict=True)]
        _, outputs, events, _ = run(HYBRID, torques)
        assert len(kinds(events, "switch")) == 1
        assert not kinds(events, "contact_loss")
        assert outputs[-1].modes[1] is Mode.TORQUE

    check()


def test_whole_joint_switches_both_dofs_on_flexion_contact() -> None:
    _, outputs, events, _ = run(CONVENTIONAL, [0.0, 40.0, 300.0], abduction_text=3.0)
    switches = kinds(events, "switch")
    assert [e.dof for e in switches] == ["abduction", "flexion"]
    assert switches[0].torque_nmm == pytest.approx(3.0)
    assert outputs[1].modes == (Mode.TORQUE, Mode.TORQUE)
    # Abduction is regulated to zero external torque, flexion to the target (a step).
    assert outputs[1].torque_desired_nmm == (0.0, 300.0)


def test_abduction_as_torque_dof_and_negative_target() -> None:
    p = load_controller_params({"contact": {"torque_dof": "abduction", "target_nmm": -200}})
    state = initial_state(p, meas(p, (0.0, 26.0), (0.0, 0.0)))
    # Positive abduction torque is not a contact for a negative target.
    state, out, ev = step(state, meas(p, (0.0, 26.0), (50.0, 0.0)), ref(0.0), DT, p)
    assert not ev
    state, out, ev = step(state, meas(p, (0.0, 26.0), (-35.0, 0.0)), ref(DT), DT, p)
    assert [e.dof for e in ev] == ["abduction"]
    assert out.modes == (Mode.TORQUE, Mode.POSITION)


# --- contact loss --------------------------------------------------------------------------


def _in_contact(params: ControllerParams) -> ControllerState:
    state, _, _, _ = run(params, [0.0, 40.0] + [300.0] * 30)
    assert state.phase is Phase.CONTACT
    return state


def test_contact_loss_after_the_configured_cycles() -> None:
    p = load_controller_params({"contact": {"release_cycles": 7, "release_threshold_nmm": 10}})
    state = _in_contact(p)
    theta = (0.1, 26.3)
    _, outputs, events, _ = run(p, [5.0] * 6, theta=theta, state=state, t_start=50.0)
    assert not events
    assert outputs[-1].modes[1] is Mode.TORQUE
    _, outputs, events, _ = run(p, [5.0] * 7, theta=theta, state=state, t_start=50.0)
    (loss,) = events
    assert loss.kind == "contact_loss"
    assert loss.t_s == pytest.approx(50.0 + 6 * DT)
    assert (loss.dof, loss.from_mode, loss.to_mode) == ("flexion", "torque", "position")
    assert loss.torque_nmm == pytest.approx(5.0)
    assert outputs[-1].modes == (Mode.POSITION, Mode.POSITION)


def test_a_single_noisy_sample_is_not_a_contact_loss() -> None:
    p = HYBRID
    state = _in_contact(p)
    n = p.contact.release_cycles
    torques = [300.0, 0.0, 300.0] + [2.0] * (n - 1) + [15.0] + [2.0] * (n - 1) + [300.0] * 5
    state, outputs, events, _ = run(p, torques, state=state)
    assert not events
    assert all(o.modes[1] is Mode.TORQUE for o in outputs)


def test_after_contact_loss_hold_the_position_and_stay_latched() -> None:
    p = HYBRID
    state = _in_contact(p)
    held = (0.2, 26.4)
    state, _, events, _ = run(p, [0.0] * p.contact.release_cycles, theta=held, state=state)
    assert [e.kind for e in events] == ["contact_loss"]
    assert state.phase is Phase.RELEASED
    # The reference keeps ramping to 40° but flexion holds 26.4°: the position law with
    # zero position error at rest gives exactly ĝ(26.4°) on flexion.
    # (After the velocity estimate of the jump to `held` has decayed.)
    for k in range(200):
        state, out, ev = step(
            state,
            meas(p, held, (0.0, 0.0)),
            Reference(99.0 + k * DT, (0.0, 40.0 + 0.02 * k), (0.0, 20.0)),
            DT,
            p,
        )
        assert not ev
    assert out.joint_nmm[1] == pytest.approx(g_hat(p, 26.4), abs=1e-9)
    # A new torque above the threshold does not re-arm the switch (latched).
    state, outputs, events, _ = run(p, [300.0] * 20, theta=held, state=state)
    assert not events
    assert all(o.modes == (Mode.POSITION, Mode.POSITION) for o in outputs)


def test_whole_joint_contact_loss_releases_both_dofs() -> None:
    p = CONVENTIONAL
    state = _in_contact(p)
    _, outputs, events, _ = run(p, [0.0] * p.contact.release_cycles, state=state)
    assert [(e.kind, e.dof) for e in events] == [
        ("contact_loss", "abduction"),
        ("contact_loss", "flexion"),
    ]
    assert outputs[-1].modes == (Mode.POSITION, Mode.POSITION)


# --- bumpless hand-over --------------------------------------------------------------------

angles1 = st.floats(-20.0, 20.0)
angles2 = st.floats(0.0, 90.0)
speeds = st.floats(-200.0, 200.0)


@examples(300)
def test_switching_is_bumpless_for_any_state(max_examples: int) -> None:
    @settings(max_examples=max_examples, deadline=None)
    @given(
        theta=st.tuples(angles1, angles2),
        prev_offset=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
        vel=st.tuples(speeds, speeds),
        ref_pos=st.tuples(angles1, angles2),
        ref_vel=st.tuples(speeds, speeds),
        text=st.tuples(st.floats(-500.0, 500.0), st.floats(30.001, 999.0)),
        interp=st.booleans(),
        selection=st.booleans(),
        friction=st.booleans(),
        per_actuator=st.booleans(),
    )
    def check(
        theta, prev_offset, vel, ref_pos, ref_vel, text, interp, selection, friction, per_actuator
    ) -> None:
        ingredients = {
            "torque_interpolation": interp,
            "selection": selection,
            "friction_compensation": friction,
            "per_actuator_mapping": per_actuator,
            "handover": True,
        }
        p = load_controller_params({"ingredients": ingredients})
        # Identical but for a threshold this torque never reaches: the position-only command.
        p_pos = load_controller_params(
            {"ingredients": ingredients, "contact": {"threshold_nmm": 1000.0}}
        )
        m = meas(p, theta, text)
        state = dataclasses.replace(
            initial_state(p, m),
            prev_joint_deg=(theta[0] - prev_offset[0], theta[1] - prev_offset[1]),
            velocity_deg_s=vel,
        )
        r = Reference(T0, ref_pos, ref_vel)
        _, out, events = step(state, m, r, DT, p)
        _, out_pos, events_pos = step(state, m, r, DT, p_pos)
        assert [e.dof for e in kinds(list(events), "switch")] == (
            ["flexion"] if selection else ["abduction", "flexion"]
        )
        assert not kinds(list(events_pos), "switch")
        for j in range(2):
            jump = abs(out.joint_nmm[j] - out_pos.joint_nmm[j])
            if out.modes[j] is Mode.TORQUE:
                integral_step = p.gains.kfi_per_sample * (
                    out.torque_desired_nmm[j] - out.torque_external_nmm[j]
                )
                assert jump <= abs(integral_step) + 1e-9 * (1.0 + abs(out_pos.joint_nmm[j]))
                if interp:  # T_d starts at the torque measured at the switch: no step at all
                    assert jump <= 1e-9 * (1.0 + abs(out_pos.joint_nmm[j]))
            elif per_actuator and friction:
                # The staying DoF keeps its law, but its per-actuator SNRF stops seeing the
                # switched DoF's velocity error (tanh is 1-Lipschitz and bounded by 1).
                act = p.actuators
                u_ms_sum = abs(act.actuator1_us_pos_nmm) + abs(act.actuator2_us_pos_nmm) + 1.0
                de_switched = ref_vel[1 - j] - out.velocity_deg_s[1 - j]
                a = shape_s_per_deg(p.gains.snrf_shape_s_per_rad)
                assert jump <= u_ms_sum * min(2.0, a * abs(de_switched)) + 1e-9
                if ref_vel[j] == out.velocity_deg_s[j]:  # the realistic case: staying DoF at rest
                    assert jump <= abs(act.actuator2_us_pos_nmm - act.actuator1_us_pos_nmm) + 1e-9
            else:
                assert out.joint_nmm[j] == out_pos.joint_nmm[j]

    check()


def test_without_handover_the_switch_drops_the_position_output() -> None:
    p = load_controller_params({"ingredients": {"handover": False}})
    state = initial_state(p, meas(p, (0.0, 25.8), (0.0, 0.0)))
    m = meas(p, (0.0, 25.8), (0.0, 31.0))
    r = Reference(T0, (0.0, 26.0), (0.0, 20.0))
    _, out, _ = step(state, m, r, DT, p)
    _, out_pos, _ = step(
        state, m, r, DT, load_controller_params({"contact": {"threshold_nmm": 999}})
    )
    # u_thr = 0 and T_d = T at the switch: the command is exactly zero, a jump of u_c.
    assert out.joint_nmm[1] == 0.0
    assert abs(out_pos.joint_nmm[1]) > 30.0


# --- torque law ----------------------------------------------------------------------------


def test_interpolated_target_ramps_from_the_switch_torque() -> None:
    _, outputs, _, _ = run(HYBRID, [0.0, 40.0] + [300.0] * 100)
    td = [o.torque_desired_nmm[1] for o in outputs]
    assert td[0] == 0.0  # position mode reports 0
    assert td[1] == pytest.approx(40.0)
    ramp_cycles = round(HYBRID.contact.ramp_s / DT)
    assert td[1 + ramp_cycles // 2] == pytest.approx(40.0 + 260.0 / 2)
    assert all(t == pytest.approx(300.0) for t in td[1 + ramp_cycles :])
    assert all(b >= a for a, b in itertools.pairwise(td[1:]))


def test_step_target_without_interpolation_is_what_controller1_does() -> None:
    only_step = load_controller_params({"ingredients": {"torque_interpolation": False}})
    torques = [0.0, 40.0] + [100.0] * 30
    _, out_step, _, _ = run(only_step, torques)
    _, out_c1, _, _ = run(CONVENTIONAL, torques)
    assert [o.torque_desired_nmm[1] for o in out_step] == [o.torque_desired_nmm[1] for o in out_c1]
    assert out_c1[1].torque_desired_nmm[1] == 300.0
    # Controller 1's first torque command is one integral step from zero (no u_thr).
    assert out_c1[1].joint_nmm[1] == pytest.approx(0.1 * (300.0 - 40.0))


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-2000.0, 2000.0), min_size=1, max_size=300),
    st.booleans(),
    st.floats(10.0, 700.0),
)
def test_integrator_never_exceeds_its_clamp(
    torques: list[float], selection: bool, clamp: float
) -> None:
    p = load_controller_params(
        {
            "integrator_clamp_nmm": clamp,
            "ingredients": {"torque_interpolation": True, "selection": selection},
            "contact": {"release_cycles": 100000},
        }
    )
    state = _in_contact(p)
    _, _, _, states = run(p, torques, state=state, abduction_text=-50.0)
    for s in states:
        assert abs(s.integral_nmm[0]) <= clamp
        assert abs(s.integral_nmm[1]) <= clamp


def test_integrator_clamp_reached_when_contact_is_unreachable() -> None:
    p = load_controller_params({"contact": {"release_cycles": 100000}})
    state = _in_contact(p)
    state, _, _, _ = run(p, [35.0] * 5000, state=state)
    assert state.integral_nmm[1] == p.integrator_clamp_nmm


def test_no_integration_into_a_saturated_actuator() -> None:
    p = load_controller_params(
        {"actuators": {"saturation_nmm": 60.0}, "contact": {"release_cycles": 100000}}
    )
    # Contact is made, but the torque never follows the command: the integral would wind up.
    _, outputs, _, states = run(p, [0.0, 40.0] + [35.0] * 300)
    assert any(o.saturated[1] for o in outputs)
    first = next(k for k, o in enumerate(outputs) if o.saturated[1])
    held = states[first].integral_nmm[1]
    assert all(s.integral_nmm[1] == held for s in states[first + 1 :])
    assert held < p.integrator_clamp_nmm


# --- mapping, gains, saturation ------------------------------------------------------------


@given(st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)))
def test_inverse_transpose_mapping_is_the_identity(u: tuple[float, float]) -> None:
    back = actuator_to_joint_torque(joint_to_actuator_torque(u))
    assert back[0] == pytest.approx(u[0], abs=1e-9)
    assert back[1] == pytest.approx(u[1], abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    theta=st.tuples(angles1, angles2),
    ref_pos=st.tuples(angles1, angles2),
    vel=st.tuples(speeds, speeds),
    per_actuator=st.booleans(),
)
def test_step_commands_map_back_to_its_joint_command(
    theta: tuple[float, float],
    ref_pos: tuple[float, float],
    vel: tuple[float, float],
    per_actuator: bool,
) -> None:
    p = load_controller_params(
        {
            "actuators": {
                "actuator1_torque_gain": 1.0,
                "actuator2_torque_gain": 1.0,
                "saturation_nmm": 5000.0,
            },
            "gains": {"kp_nmm_per_deg": 10.0},
            "ingredients": {"per_actuator_mapping": per_actuator},
        }
    )
    m = meas(p, theta, (0.0, 0.0))
    state = dataclasses.replace(initial_state(p, m), velocity_deg_s=vel)
    _, out, _ = step(state, m, Reference(0.0, ref_pos, (0.0, 0.0)), DT, p)
    assert out.saturated == (False, False)
    back = actuator_to_joint_torque(out.actuator_nmm)
    assert back[0] == pytest.approx(out.joint_nmm[0], abs=1e-9)
    assert back[1] == pytest.approx(out.joint_nmm[1], abs=1e-9)


def _one_step(p: ControllerParams, ref_pos: tuple[float, float]) -> ControlOutput:
    m = meas(p, (0.0, 26.0), (0.0, 0.0))
    _, out, _ = step(initial_state(p, m), m, ref(0.0, ref_pos), DT, p)
    return out


def test_torque_gain_calibration_per_actuator_or_averaged() -> None:
    on = _one_step(HYBRID, (0.5, 26.3))
    a1, a2 = joint_to_actuator_torque(on.joint_nmm)
    assert on.actuator_nmm[0] == pytest.approx(a1 / 1.0)
    assert on.actuator_nmm[1] == pytest.approx(a2 / 0.96)
    off = _one_step(
        load_controller_params({"ingredients": {"per_actuator_mapping": False}}), (0.5, 26.3)
    )
    a1, a2 = joint_to_actuator_torque(off.joint_nmm)
    assert off.actuator_nmm[0] == pytest.approx(a1 / 0.98)
    assert off.actuator_nmm[1] == pytest.approx(a2 / 0.98)


def test_position_law_numbers_with_joint_and_actuator_snrf() -> None:
    a = shape_s_per_deg(10.0)
    de2 = 10.0  # flexion velocity error only
    theta, ref_pos = (0.0, 20.0), (0.0, 20.5)
    g = g_hat(HYBRID, 20.5)
    pd2 = 150.0 * 0.5 + 5.0 * de2

    def out_for(p: ControllerParams) -> ControlOutput:
        m = meas(p, theta, (0.0, 0.0))
        _, o, _ = step(initial_state(p, m), m, Reference(0.0, ref_pos, (0.0, de2)), DT, p)
        return o

    # Averaged (joint space, ±25 N·mm): only flexion gets SNRF.
    o = out_for(load_controller_params({"ingredients": {"per_actuator_mapping": False}}))
    assert o.joint_nmm[0] == pytest.approx(0.0, abs=1e-12)
    assert o.joint_nmm[1] == pytest.approx(pd2 + g + 25.5 * math.tanh(a * de2))
    # Per actuator: ω_e = A θ̇_e = (−10, +10) deg/s; 12.5 and 15 N·mm, mapped back by A^T.
    o = out_for(HYBRID)
    f1 = -12.5 * math.tanh(a * de2)
    f2 = 15.0 * math.tanh(a * de2)
    assert o.joint_nmm[0] == pytest.approx(f1 + f2)
    assert o.joint_nmm[1] == pytest.approx(pd2 + g - f1 + f2)
    # No friction compensation (Controller 1): PD + ĝ(θ_d) only.
    o = out_for(CONVENTIONAL)
    assert o.joint_nmm == pytest.approx((0.0, pd2 + g))


def test_saturation_is_an_event_on_the_edge_and_counted() -> None:
    p = HYBRID
    m = meas(p, (0.0, 26.0), (0.0, 0.0))
    state = initial_state(p, m)
    far, near = (0.0, 36.0), (0.0, 26.0)  # 10° error: 1500 N·mm on flexion
    seq = [far, far, far, near, near, far]
    all_events: list[ControlEvent] = []
    for k, target in enumerate(seq):
        state, out, ev = step(state, m, ref(T0 + k * DT, target), DT, p)
        all_events.extend(ev)
        if target == far:
            assert out.saturated == (True, True)
            assert out.actuator_nmm == (-750.0, 750.0)
    sat = kinds(all_events, "saturation")
    assert [(e.dof, e.t_s) for e in sat] == [
        ("actuator1", T0),
        ("actuator2", T0),
        ("actuator1", T0 + 5 * DT),
        ("actuator2", T0 + 5 * DT),
    ]
    assert sat[0].torque_nmm < -750.0
    assert state.saturation_count == (2, 2)


# --- torque source, purity -----------------------------------------------------------------


def test_command_torque_source_uses_the_last_delivered_command() -> None:
    p = load_controller_params({"contact": {"torque_source": "sensor"}})
    q = load_controller_params({"contact": {"torque_source": "command"}})
    theta = (0.0, 26.0)
    state = initial_state(q, meas(q, theta, (0.0, 0.0)))
    state, out0, _ = step(state, meas(q, theta, (0.0, 500.0)), ref(0.0, (0.0, 26.2)), DT, q)
    # First cycle: nothing commanded yet, so T = 0 − ĝ(θ); the 500 N·mm sensor reading is unused.
    assert out0.torque_external_nmm[1] == pytest.approx(-g_hat(q, 26.0))
    _, out1, _ = step(state, meas(q, theta, (0.0, 500.0)), ref(DT, (0.0, 26.2)), DT, q)
    act = q.actuators
    delivered = actuator_to_joint_torque(
        (
            out0.actuator_nmm[0] * act.actuator1_torque_gain,
            out0.actuator_nmm[1] * act.actuator2_torque_gain,
        )
    )
    assert out1.torque_external_nmm[1] == pytest.approx(delivered[1] - g_hat(q, 26.0))
    assert out1.torque_external_nmm[0] == pytest.approx(delivered[0])
    assert p.contact.torque_source == "sensor"


def test_step_is_pure_and_deterministic() -> None:
    p = HYBRID
    m = meas(p, (0.1, 26.0), (2.0, 50.0))
    state = initial_state(p, meas(p, (0.0, 25.9), (0.0, 0.0)))
    r = Reference(3.0, (0.0, 26.5), (0.0, 20.0))
    first = step(state, m, r, DT, p)
    second = step(state, m, r, DT, p)
    assert first == second
    assert state == initial_state(p, meas(p, (0.0, 25.9), (0.0, 0.0)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.cycle = 3  # type: ignore[misc]


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan])
def test_non_positive_period_is_rejected(dt: float) -> None:
    m = meas(HYBRID, (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(ValueError, match="dt_s"):
        step(initial_state(HYBRID, m), m, ref(0.0), dt, HYBRID)


def test_velocity_filter_follows_a_change_of_period() -> None:
    p = HYBRID
    m0 = meas(p, (0.0, 10.0), (0.0, 0.0))
    state = initial_state(p, m0)
    _, out_1ms, _ = step(state, meas(p, (0.0, 10.02), (0.0, 0.0)), ref(0.0), 1e-3, p)
    _, out_2ms, _ = step(state, meas(p, (0.0, 10.02), (0.0, 0.0)), ref(0.0), 2e-3, p)
    cut = p.velocity_filter.cutoff_hz
    assert out_1ms.velocity_deg_s[1] == pytest.approx(20.0 * velocity.filter_alpha(cut, 1e-3))
    assert out_2ms.velocity_deg_s[1] == pytest.approx(10.0 * velocity.filter_alpha(cut, 2e-3))


def test_step_reads_its_derived_parameters_from_the_state_not_a_module_cache():
    """No hidden input: the flattened params travel in the state, and other params win."""
    from hil_bench.control import hybrid

    meas = Measurement((0.0, 10.0), (0.0, 0.0))
    ref = Reference(T0, (1.0, 12.0), (0.0, 0.0))
    soft = HYBRID.model_copy(
        update={"gains": HYBRID.gains.model_copy(update={"kp_nmm_per_deg": 1.0})}
    )
    state = initial_state(HYBRID, meas)
    assert state.derived.params is HYBRID
    _, out_made_with, _ = step(state, meas, ref, DT, HYBRID)
    _, out_other, _ = step(state, meas, ref, DT, soft)  # a state made for HYBRID, other params
    _, out_fresh, _ = step(initial_state(soft, meas), meas, ref, DT, soft)
    assert out_other == out_fresh
    assert out_other.joint_nmm != out_made_with.joint_nmm
    module_state = [
        name
        for name, value in vars(hybrid).items()
        if isinstance(value, dict | list | set) and not name.startswith("__")
    ]
    assert module_state == [], module_state


def test_a_held_sample_keeps_the_velocity_and_the_next_one_spans_the_interval():
    """The host holds the last sample while DSP answers are missing (same ``sample``
    number). A joint moving at a constant 20 deg/s must never be estimated faster than
    that: differencing the held angle as new (0 deg/s) and then the next sample over one
    period (40 deg/s) did."""
    p = load_controller_params({})
    ref = Reference(T0, (0.0, 10.0), (0.0, 0.0))
    at = [Measurement((0.0, 10.0 + 0.02 * i), (0.0, 0.0), i) for i in range(4)]
    state = initial_state(p, at[0])
    state, _, _ = step(state, at[0], ref, DT, p)
    state, new, _ = step(state, at[1], ref, DT, p)
    state, held, _ = step(state, at[1], ref, DT, p)  # no answer: the host holds sample 1
    assert held.velocity_deg_s == new.velocity_deg_s
    _, after, _ = step(state, at[3], ref, DT, p)  # sample 3, two periods after sample 1
    assert new.velocity_deg_s[1] < after.velocity_deg_s[1] <= 20.0

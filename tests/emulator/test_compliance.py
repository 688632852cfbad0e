"""The hand-like plant of issue 11: compliance, the new friction and contact effects, the
torque chain and the DSP delay; each effect switched off gives the first plant back."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from typing import Any

import numpy as np
import pytest

from firmware_emulator import plant, sensors
from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.params import FIRST_PLANT, PlantParams, load_plant_params, merged
from firmware_emulator.plant import PlantState, initial_state, step
from hil_bench.bus import codec
from hil_bench.core.transmission import joint_to_actuator_torque

DT = 0.001

#: SHA-256 of ``_legacy_trajectory`` computed with the plant, sensors and defaults of commit
#: a1bda45 (before issue 11): the first plant, which FIRST_PLANT must reproduce bit for bit.
FIRST_PLANT_TRAJECTORY_SHA256 = "2b863840fff4af48255faea1858ad6e3b6b5b91bbb8f94aaf7d87007a43237e0"


def _legacy_trajectory(params: PlantParams) -> str:
    """3 s of a scripted command that reaches the abduction stop and the plate, hashed."""
    st = initial_state(params, (0.0, 0.0))
    noise = sensors.NoiseSource(7)
    h = hashlib.sha256()
    for k in range(3000):
        t = k * 1e-3
        c = (
            60.0 * math.sin(2 * math.pi * 1.5 * t) + 20.0,
            180.0 * min(1.0, t) + 10.0 * math.sin(40 * t),
        )
        st = step(st, c, k > 5, 1e-3, params)
        s = sensors.sample(
            st, noise.next_pair(params.sensors.torque_noise_sigma_nmm), params.sensors
        )
        h.update(
            repr(
                (
                    st.joint_deg,
                    st.link_torque_nmm,
                    st.contact_nmm,
                    st.tangential_nmm,
                    s.actuator_deg,
                    s.joint_torque_nmm,
                )
            ).encode()
        )
    return h.hexdigest()


def test_first_plant_is_reproduced_bit_for_bit() -> None:
    assert _legacy_trajectory(load_plant_params(FIRST_PLANT)) == FIRST_PLANT_TRAJECTORY_SHA256


#: Each new effect as (overrides on top of FIRST_PLANT that switch it on): the first plant plus
#: that effect at today's default value.
_D = PlantParams()
EFFECTS: dict[str, dict[str, Any]] = {
    "compliance": {"transmission": {"enabled": True}},
    "load_friction": {
        "actuator1": {"load_friction_coeff": _D.actuator1.load_friction_coeff},
        "actuator2": {"load_friction_coeff": _D.actuator2.load_friction_coeff},
    },
    "pad_damping": {
        "plate": {"tangential_damping_nmm_s_per_deg": _D.plate.tangential_damping_nmm_s_per_deg}
    },
    "normal_coupling": {"plate": {"normal_to_abduction_coeff": _D.plate.normal_to_abduction_coeff}},
}


@pytest.mark.parametrize("effect", sorted(EFFECTS))
def test_each_plant_effect_is_live_and_switches_off(effect: str) -> None:
    on = load_plant_params(merged(FIRST_PLANT, EFFECTS[effect]))
    assert _legacy_trajectory(on) != FIRST_PLANT_TRAJECTORY_SHA256


def _rigid_twin(p: PlantParams) -> PlantParams:
    """The same plant, rigid, integrated with the compliant model's sub-step."""
    n = max(p.substeps, math.ceil(DT / plant.max_substep_s(p)))
    rigid = {"enabled": False}
    return p.model_copy(
        update={"transmission": p.transmission.model_copy(update=rigid), "substeps": n}
    )


def test_a_stiff_transmission_approaches_the_rigid_plant() -> None:
    """Without dry friction the compliant model converges to the rigid one as it stiffens."""
    none = {"static_friction_nmm": 0.0, "coulomb_friction_nmm": 0.0, "load_friction_coeff": 0.0}
    base = {
        "plate": {"enabled": False},
        "gravity": {"amplitude_nmm": 0.0},
        "actuator1": none,
        "actuator2": none,
    }
    errors = []
    for k in (800.0, 8000.0, 80000.0):
        p = load_plant_params(
            merged(
                base,
                {
                    "transmission": {
                        "abduction_stiffness_nmm_per_deg": k,
                        "flexion_stiffness_nmm_per_deg": k,
                        "damping_nmm_s_per_deg": 0.05 * math.sqrt(k),
                    }
                },
            )
        )
        rigid = _rigid_twin(p)
        a = initial_state(p, (0.0, 45.0))
        b = initial_state(rigid, (0.0, 45.0))
        worst = 0.0
        for i in range(400):  # stays clear of the stops: the stops differ (link vs whole body)
            t = i * DT
            cmd = joint_to_actuator_torque((20.0 * math.sin(8.0 * t), 30.0 * math.sin(13.0 * t)))
            a = step(a, cmd, True, DT, p)
            b = step(b, cmd, True, DT, rigid)
            worst = max(worst, abs(a.joint_deg[1] - b.joint_deg[1]))
        errors.append(worst)
    assert errors[2] < errors[1] < errors[0]
    assert errors[2] < 0.02


def _compliant_energy(s: PlantState, p: PlantParams) -> float:
    """Kinetic (rotors at the actuators, link) + transmission spring energy; nothing else on."""
    jr = (p.actuator1.rotor_inertia_nmm_s2_per_deg, p.actuator2.rotor_inertia_nmm_s2_per_deg)
    jl = (
        p.joint.abduction_link_inertia_nmm_s2_per_deg,
        p.joint.flexion_link_inertia_nmm_s2_per_deg,
    )
    w, v = s.actuator_vel_deg_s, s.joint_vel_deg_s
    e = 0.5 * (jr[0] * w[0] ** 2 + jr[1] * w[1] ** 2 + jl[0] * v[0] ** 2 + jl[1] * v[1] ** 2)
    a1, a2 = s.actuator_deg
    motor = (0.5 * (a1 + a2), 0.5 * (a2 - a1))  # A^-1 theta_actuator
    k = (
        p.transmission.abduction_stiffness_nmm_per_deg,
        p.transmission.flexion_stiffness_nmm_per_deg,
    )
    for km, pm, q in zip(k, motor, s.joint_deg, strict=True):
        e += 0.5 * km * (pm - q) ** 2
    return e


def test_compliant_energy_never_grows_without_input() -> None:
    p = load_plant_params(
        {
            "plate": {"enabled": False},
            "gravity": {"amplitude_nmm": 0.0},
            "transmission": {"damping_nmm_s_per_deg": 0.0},
            "actuator1": {"static_friction_nmm": 0.0, "coulomb_friction_nmm": 0.0},
            "actuator2": {"static_friction_nmm": 0.0, "coulomb_friction_nmm": 0.0},
        }
    )
    s = dataclasses.replace(
        initial_state(p, (0.0, 45.0)),
        joint_vel_deg_s=(40.0, -30.0),
        actuator_vel_deg_s=(-100.0, 50.0),
    )
    prev = _compliant_energy(s, p)
    assert prev > 10.0
    for _ in range(500):
        s = step(s, (0.0, 0.0), False, DT, p)
        e = _compliant_energy(s, p)
        assert e <= prev * (1.0 + 1e-9)
        prev = e


def test_encoders_see_the_motor_side_and_torque_sensors_the_link_side() -> None:
    """Pressing on the plate: the motor side is ahead of the link by tau_link / K (the spring)."""
    p = PlantParams()
    s = initial_state(p, (0.0, 20.0))
    for _ in range(1500):
        s = step(s, joint_to_actuator_torque((0.0, 350.0)), True, DT, p)
    assert s.in_contact and s.contact_nmm > 150.0
    a1, a2 = s.actuator_deg
    motor_flexion = 0.5 * (a2 - a1)
    deflection = motor_flexion - s.joint_deg[1]
    k = p.transmission.flexion_stiffness_nmm_per_deg
    assert deflection > 0.2  # hundreds of N·mm through 800 N·mm/deg: visibly compliant
    assert s.link_torque_nmm[1] == pytest.approx(k * deflection, rel=0.01, abs=0.5)
    # ...and the sensors follow: encoders read the motor side, not the link.
    out = sensors.sample(s, (0.0, 0.0), p.sensors)
    assert out.actuator_deg[1] == pytest.approx(a2, abs=p.sensors.encoder_resolution_deg)
    assert abs(out.actuator_deg[1] - (s.joint_deg[0] + s.joint_deg[1])) > 0.2


def _abduction_give(coeff: float) -> float:
    """How far 30 N·mm of abduction moves the finger while it presses 400 N·mm on the plate."""
    c = {"load_friction_coeff": coeff}
    p = load_plant_params(
        merged(FIRST_PLANT, {"actuator1": c, "actuator2": c, "gravity": {"amplitude_nmm": 0}})
    )
    s = initial_state(p, (0.0, 25.5))
    for _ in range(800):
        s = step(s, joint_to_actuator_torque((0.0, 400.0)), True, DT, p)
    assert s.joint_vel_deg_s == (0.0, 0.0)  # at rest, both actuators stuck
    q1 = s.joint_deg[0]
    for _ in range(300):
        s = step(s, joint_to_actuator_torque((30.0, 400.0)), True, DT, p)
    return abs(s.joint_deg[0] - q1)


def test_load_dependent_friction_holds_more_under_load() -> None:
    """Gear friction grows with the transmitted torque: pressing, the finger gives less."""
    assert _abduction_give(0.2) < 0.5 * _abduction_give(0.0)


def test_normal_force_loads_abduction() -> None:
    p = load_plant_params(merged(FIRST_PLANT, EFFECTS["normal_coupling"]))
    s = initial_state(p, (0.0, 20.0))
    for _ in range(1000):
        s = step(s, joint_to_actuator_torque((0.0, 300.0)), True, DT, p)
    coeff = p.plate.normal_to_abduction_coeff
    # held by friction and the pad, the abduction sensor reads the coupled torque
    assert s.contact_nmm > 150.0
    assert s.link_torque_nmm[0] == pytest.approx(coeff * s.contact_nmm + s.tangential_nmm, abs=0.5)


def test_pad_damping_damps_a_tangential_oscillation() -> None:
    def ringing(damping: float) -> float:
        p = load_plant_params(
            merged(
                FIRST_PLANT,
                {
                    "plate": {"tangential_damping_nmm_s_per_deg": damping},
                    "actuator1": {"static_friction_nmm": 0.0, "coulomb_friction_nmm": 0.0},
                    "actuator2": {"static_friction_nmm": 0.0, "coulomb_friction_nmm": 0.0},
                },
            )
        )
        s = initial_state(p, (0.0, 27.0))
        s = dataclasses.replace(s, joint_vel_deg_s=(5.0, 0.0))
        tail = []
        for i in range(300):
            s = step(s, joint_to_actuator_torque((0.0, 600.0)), True, DT, p)
            if i >= 200:
                tail.append(s.joint_vel_deg_s[0])
        return float(np.std(tail))

    assert ringing(5.0) < 0.5 * ringing(0.0)


# --- the torque chain ---------------------------------------------------------------------


def _state(link_nmm: tuple[float, float], t_s: float = 0.0) -> PlantState:
    p = load_plant_params(FIRST_PLANT)
    return dataclasses.replace(initial_state(p, (0.0, 10.0)), link_torque_nmm=link_nmm, t_s=t_s)


def test_low_pass_colours_the_noise_by_the_first_order_factor() -> None:
    sp = PlantParams().sensors.model_copy(update={"torque_lsb_nmm": 0.01})
    noise = sensors.NoiseSource(11)
    chain = sensors.ChainState()
    out = []
    s = _state((0.0, 0.0))
    for _ in range(40000):
        sample, chain = sensors.read(s, noise.next_pair(sp.torque_noise_sigma_nmm), sp, chain, DT)
        out.append(sample.joint_torque_nmm[1] - sp.torque_offset2_nmm)
    want = sensors.output_noise_sigma_nmm(sp, DT)
    assert want < 0.5 * sp.torque_noise_sigma_nmm
    assert float(np.std(out)) == pytest.approx(want, rel=0.05)


def test_low_pass_step_response_is_first_order() -> None:
    sp = PlantParams().sensors.model_copy(
        update={"torque_offset1_nmm": 0.0, "torque_offset2_nmm": 0.0, "torque_lsb_nmm": 1e-6}
    )
    chain = sensors.ChainState()
    _, chain = sensors.read(_state((0.0, 0.0)), (0.0, 0.0), sp, chain, DT)
    alpha = sensors.lowpass_alpha(sp.torque_cutoff_hz, DT)
    for k in range(1, 20):
        sample, chain = sensors.read(_state((0.0, 100.0)), (0.0, 0.0), sp, chain, DT)
        assert sample.joint_torque_nmm[1] == pytest.approx(100.0 * (1 - (1 - alpha) ** k), abs=1e-5)


def test_offset_drifts_linearly_and_crosstalk_reads_flexion_on_abduction() -> None:
    sp = load_plant_params(FIRST_PLANT).sensors.model_copy(
        update={"torque_drift2_nmm_per_s": 2.0, "torque_crosstalk": 0.03}
    )
    a, _ = sensors.read(_state((0.0, 200.0), t_s=0.0), (0.0, 0.0), sp, sensors.ChainState(), DT)
    b, _ = sensors.read(_state((0.0, 200.0), t_s=5.0), (0.0, 0.0), sp, sensors.ChainState(), DT)
    assert b.joint_torque_nmm[1] - a.joint_torque_nmm[1] == pytest.approx(10.0, abs=0.25)
    assert a.joint_torque_nmm[0] - sp.torque_offset1_nmm == pytest.approx(6.0, abs=0.25)


def test_chain_with_everything_off_is_the_plain_sample() -> None:
    sp = load_plant_params(FIRST_PLANT).sensors
    s = _state((12.3, -45.6))
    chain = sensors.ChainState()
    got, chain2 = sensors.read(s, (0.7, -1.1), sp, chain, DT)
    assert got == sensors.sample(s, (0.7, -1.1), sp)
    assert chain2 is chain


# --- the DSP delay --------------------------------------------------------------------------


def _answers(delay: int) -> list[tuple[float, float]]:
    params = PlantParams().model_copy(
        update={"sensors": PlantParams().sensors.model_copy(update={"delay_cycles": delay})}
    )
    dsp = Dsp(params, DspConfig(boot_ms=0), seed=5, mode="lockstep", initial_joint_deg=(0.0, 20.0))
    host, rx = codec.Sender("HOST"), codec.Receiver("HOST", max_counter_gap=3)
    out = dsp.on_time(0) + dsp.on_frame(host.encode(codec.DspControl(codec.DspRequest.ENABLE)), 0)
    now = 0
    for k in range(50):
        now += 1_000_000
        out += dsp.on_frame(host.encode(codec.ActuatorCommand((-80.0 - k, 80.0 + k))), now)
    torques = []
    for msg in out:
        frame = rx.receive(msg).frame
        if isinstance(frame, codec.JointTorques):
            torques.append(frame.torque_nmm)
    return torques


def test_the_dsp_answers_with_the_sample_of_delay_cycles_ago() -> None:
    now, late = _answers(0), _answers(2)
    assert len(now) == len(late) == 50
    assert late[2:] == now[:-2]
    assert late[0] == late[1] == now[0]  # until the pipeline has filled
    assert now[2:] != now[:-2]  # the readings do change, so the shift is visible


def test_plant_step_stays_pure_with_every_effect_on() -> None:
    p = PlantParams()
    s0 = initial_state(p, (1.0, 25.0))
    a = b = s0
    for _ in range(300):
        a = plant.step(a, (-150.0, 170.0), True, DT, p)
        b = plant.step(b, (-150.0, 170.0), True, DT, p)
    assert a == b
    assert s0 == initial_state(p, (1.0, 25.0))


def test_in_real_time_the_delay_is_a_time_so_a_host_pause_is_not_replayed_in_one_period() -> None:
    """Regression: counted in answers, the delay made the first answers after a 30 ms
    pause of the host carry the state from before it, then the pause's whole motion in
    one period (a velocity spike for the host; under load the DSP tripped on
    over-torque). The answer carries the sample nearest delay_cycles periods old."""
    params = PlantParams().model_copy(
        update={"sensors": PlantParams().sensors.model_copy(update={"delay_cycles": 2})}
    )
    dsp = Dsp(
        params,
        DspConfig(boot_ms=0, watchdog_ms=100),
        seed=5,
        mode="realtime",
        initial_joint_deg=(0.0, 20.0),
    )
    host, rx = codec.Sender("HOST"), codec.Receiver("HOST", max_counter_gap=20)
    dsp.on_time(0)
    dsp.on_frame(host.encode(codec.DspControl(codec.DspRequest.ENABLE)), 0)
    answers: list[tuple[int, float]] = []  # (time of the answer ns, flexion from the encoders)

    def command(now: int) -> None:
        dsp.on_time(now)
        for msg in dsp.on_frame(host.encode(codec.ActuatorCommand((-120.0, 120.0))), now):
            frame = rx.receive(msg).frame
            if isinstance(frame, codec.Encoders):
                a1, a2 = frame.actuator_deg
                answers.append((now, (a2 - a1) / 2.0))  # flexion = (θ2 − θ1) / 2

    period = 1_000_000
    now = 0
    for _ in range(20):
        now += period
        command(now)
    for _ in range(30):  # the host pauses 30 ms; the DSP's own clock keeps running
        now += period
        dsp.on_time(now)
    for _ in range(5):
        now += period
        command(now)
    flex = [q for _, q in answers]
    before, after = flex[19], flex[20:]
    steps = np.diff(after)
    assert abs(after[0] - before) > 10 * abs(flex[19] - flex[18])  # the pause's motion, at once
    assert np.all(np.abs(steps) < 3 * abs(flex[19] - flex[18]) + 1e-3)  # then smooth

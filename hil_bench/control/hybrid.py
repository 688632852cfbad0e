"""The hybrid position/torque controller (the paper's Controller 2) as one pure step.

``step(state, measurement, reference, dt_s, params) -> (state, output, events)``
reads no clock, bus or global: time comes from ``reference.t_s`` and ``dt_s``.
With the ingredients switched off (``kind: conventional``) the same step is
Controller 1, see ``conventional``.

One cycle:

1. **Velocity** from the joint angles (``velocity``: backward difference +
   first-order low-pass) over the time between the samples it differentiates: a
   held sample (``Measurement.sample`` unchanged: the DSP's answers are missing)
   keeps the estimate, and the next new one spans the whole interval.
2. **External torque** ``T = T_measured − ĝ(θ)`` on both DoFs (ĝ on flexion only;
   ``T_measured`` from the sensors, or from the last command if
   ``contact.torque_source = "command"``).
3. **Switching** (``switching``): free → contact when the selected DoF's
   external torque crosses the threshold (once per contact); contact →
   released after ``release_cycles`` below the release threshold (latched).
4. **Position law** per DoF (``position``) and **torque law** on the DoFs in
   torque mode (``torque``), composed in joint space as ``u = S u_c + (I − S) u_f``.
5. **Actuator mapping** through ``transmission.joint_to_actuator_torque``
   (``A^-T``): each motor gets its own command, not an average. Each command is
   divided by the actuator's calibrated torque gain and clipped to
   ±``saturation_nmm``; entering saturation is an event.

The ``per_actuator_mapping`` ingredient is **our interpretation**: the paper
says Controller 1 uses "averaged actuator signals" and that differences in
motor characteristics and friction make that inaccurate, but it does not define
the averaged mapping. We read it as follows.

- **On** (Controller 2): friction compensation is done where friction is, per
  actuator. The actuator velocity errors are ``ω_e = A · θ̇_e`` (with the
  torque-controlled DoFs' velocity errors taken as zero: there is no velocity
  reference in torque control), each actuator gets ``u_ms,a · tanh(a ω_e,a)``
  with its own identified static friction (``ActuatorModel``; the two
  actuators differ on purpose), and the joint-space equivalent ``A^T`` of that
  compensation joins ``u_c`` before the selection ``S``. Each actuator command
  is divided by that actuator's own calibrated torque gain (actuator 2 delivers
  ≈4 % less than commanded).
- **Off** ("averaged actuator signals", Controller 1): SNRF is computed in joint
  space with the paper's joint-level ``u_s± = ±25 N·mm`` (≈ both actuators'
  static friction reflected, 12 + 14.5 N·mm), and both commands are divided by
  the same mean gain, as if the two motors were identical.

Hand-over is exactly bumpless on the DoFs that switch (their command jumps by
at most the first integral step, zero with ``T_d`` interpolation). A DoF that
stays in position control keeps its law, but with per-actuator SNRF its
friction term stops seeing the switched DoF's velocity error, so it can change
by up to ``Σ u_ms,a · min(2, a |θ̇_e|)`` of the switched DoF; with the staying
DoF at rest (the paper's abduction) that is at most the actuators' friction
difference, 2.5 N·mm.

The parameters are flattened once into plain floats (``Derived``), made by
``initial_state`` and carried in the state: the step reads no module-global
cache, so two controllers with equal (or re-created) parameters never share
hidden state. A step given other ``params`` than its state was made with
derives them afresh (slow, but still a pure function).

``ControlOutput.joint_nmm`` is the joint-space command ``u`` (before gain
calibration and saturation); ``actuator_nmm`` is what goes on the bus.
``torque_desired_nmm`` is ``T_d`` on DoFs in torque mode and 0.0 on DoFs in
position mode (``modes`` says which).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

from hil_bench.control import position, switching, torque, velocity
from hil_bench.control.params import ControllerParams, TorqueChirp, TorqueSine, TorqueStep
from hil_bench.control.switching import Phase
from hil_bench.control.torque import FlatSegment
from hil_bench.core.frozen import quick_init
from hil_bench.core.transmission import (
    Pair,
    actuator_to_joint_torque,
    joint_to_actuator_angle,
    joint_to_actuator_torque,
)

DOF_NAMES: tuple[str, str] = ("abduction", "flexion")
ACTUATOR_NAMES: tuple[str, str] = ("actuator1", "actuator2")


class Mode(IntEnum):
    """Control mode of one DoF (one diagonal entry of the selection matrix S)."""

    POSITION = 0
    TORQUE = 1


_MODE_NAME: tuple[str, str] = ("position", "torque")

# Enum members as module constants: on Python 3.11 each ``Enum.MEMBER`` lookup goes
# through the enum class's descriptor, and every step made four.
_POSITION = Mode.POSITION
_FREE, _CONTACT = Phase.FREE, Phase.CONTACT


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class Measurement:
    """What the controller gets each cycle: joint angles and joint torque sensor readings.

    ``sample`` numbers the samples: the same number as at the last step means that no
    new one came (the host holds the last), so the angles have no new motion in them.
    None: a new sample at every step.
    """

    joint_deg: Pair
    joint_torque_nmm: Pair
    sample: int | None = None


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class Reference:
    """The reference at this cycle; ``t_s`` is the only time the controller sees."""

    t_s: float
    position_deg: Pair
    velocity_deg_s: Pair


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class ControlOutput:
    """One cycle's output. Pairs are (abduction, flexion) or (actuator1, actuator2)."""

    actuator_nmm: Pair
    joint_nmm: Pair
    modes: tuple[Mode, Mode]
    torque_desired_nmm: Pair
    torque_external_nmm: Pair
    velocity_deg_s: Pair
    saturated: tuple[bool, bool]


@dataclass(frozen=True, slots=True)
class ControlEvent:
    """A discrete happening, timed by ``reference.t_s``.

    ``kind`` is "switch" (position → torque), "contact_loss" (torque → position,
    holding; this is the mode change itself, no separate "switch" is emitted)
    or "saturation" (an actuator command entered its limit; ``dof`` is then
    "actuator1"/"actuator2" and ``torque_nmm`` the unclipped command).
    """

    kind: str
    t_s: float
    dof: str
    from_mode: str
    to_mode: str
    torque_nmm: float
    detail: str = ""


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class ControllerState:
    """Everything the controller carries from one cycle to the next."""

    phase: Phase
    modes: tuple[Mode, Mode]
    prev_joint_deg: Pair
    velocity_deg_s: Pair
    integral_nmm: Pair  # K_fi · Σ (T_d − T), already in N·mm
    u_thr_nmm: Pair
    td_start_nmm: Pair
    switch_t_s: float
    release_count: int
    held: tuple[bool, bool]
    hold_deg: Pair
    saturation_sign: tuple[int, int]
    saturation_count: tuple[int, int]
    applied_joint_nmm: Pair  # estimate of the joint torque delivered last cycle
    cycle: int
    derived: Derived = field(compare=False, repr=False)  # ``params`` flattened (hot path)
    filter_dt_alpha: Pair = (-1.0, 1.0)  # (span_s, alpha) of the velocity filter
    prev_sample: int | None = None  # ``Measurement.sample`` of ``prev_joint_deg``
    held_s: float = 0.0  # time from the step that took that sample to the last step


class Derived:
    """``ControllerParams`` flattened to plain floats, once per run (hot-path lookups)."""

    __slots__ = (
        "act_ums1_neg",
        "act_ums1_pos",
        "act_ums2_neg",
        "act_ums2_pos",
        "clamp",
        "cutoff_hz",
        "direction",
        "g_amp",
        "g_orient",
        "gain1",
        "gain2",
        "handover",
        "interp",
        "kd",
        "kfi",
        "kp",
        "params",
        "profile1",
        "profile2",
        "ramp",
        "release_cycles",
        "release_thr",
        "sat",
        "shape",
        "snrf_mode",
        "target1",
        "target2",
        "tdof",
        "threshold",
        "torque1",
        "torque2",
        "ums_neg",
        "ums_pos",
        "use_sensor",
        "w1",
        "w2",
    )

    def __init__(self, p: ControllerParams) -> None:
        g, k, ing, act = p.gains, p.contact, p.ingredients, p.actuators
        self.params = p
        self.kp = g.kp_nmm_per_deg
        self.kd = g.kd_nmm_s_per_deg
        self.kfi = g.kfi_per_sample
        self.shape = position.shape_s_per_deg(g.snrf_shape_s_per_rad)
        self.ums_pos = abs(g.us_pos_nmm) + g.epsilon_nmm
        self.ums_neg = abs(g.us_neg_nmm) + g.epsilon_nmm
        eps = g.epsilon_nmm
        self.act_ums1_pos = abs(act.actuator1_us_pos_nmm) + eps
        self.act_ums1_neg = abs(act.actuator1_us_neg_nmm) + eps
        self.act_ums2_pos = abs(act.actuator2_us_pos_nmm) + eps
        self.act_ums2_neg = abs(act.actuator2_us_neg_nmm) + eps
        # 0: no SNRF, 1: joint space (averaged), 2: per actuator.
        if not ing.friction_compensation:
            self.snrf_mode = 0
        elif ing.per_actuator_mapping:
            self.snrf_mode = 2
        else:
            self.snrf_mode = 1
        if ing.per_actuator_mapping:
            self.gain1, self.gain2 = act.actuator1_torque_gain, act.actuator2_torque_gain
        else:
            mean = 0.5 * (act.actuator1_torque_gain + act.actuator2_torque_gain)
            self.gain1 = self.gain2 = mean
        self.sat = act.saturation_nmm
        self.clamp = p.integrator_clamp_nmm
        self.tdof = 0 if k.torque_dof == "abduction" else 1
        self.direction = 1.0 if k.target_nmm >= 0.0 else -1.0
        self.threshold = k.threshold_nmm
        self.release_thr = k.release_threshold_nmm
        self.release_cycles = k.release_cycles
        self.ramp = k.ramp_s
        self.use_sensor = k.torque_source == "sensor"
        self.target1 = k.target_nmm if self.tdof == 0 else 0.0
        self.target2 = k.target_nmm if self.tdof == 1 else 0.0
        flat = _flat_profile(k.then)
        self.profile1 = flat if self.tdof == 0 else ()
        self.profile2 = flat if self.tdof == 1 else ()
        # Which DoFs go to torque control on contact: S, or the whole joint.
        self.torque1 = (not ing.selection) or self.tdof == 0
        self.torque2 = (not ing.selection) or self.tdof == 1
        self.interp = ing.torque_interpolation
        self.handover = ing.handover
        self.g_amp = p.gravity_model.amplitude_nmm
        self.g_orient = p.gravity_model.orientation_deg
        self.cutoff_hz = p.velocity_filter.cutoff_hz
        # Columns of A^-T: how one N·mm on a DoF moves each actuator's command.
        self.w1 = joint_to_actuator_torque((1.0, 0.0))
        self.w2 = joint_to_actuator_torque((0.0, 1.0))


def _flat_profile(segments: list[TorqueStep | TorqueSine | TorqueChirp]) -> tuple[FlatSegment, ...]:
    """``contact.then`` as back-to-back (start, end, offset, amplitude, f0, sweep) tuples."""
    out: list[FlatSegment] = []
    start_s = 0.0
    for seg in segments:
        end_s = start_s + seg.duration_s
        if isinstance(seg, TorqueSine):
            shape = (seg.sine_amplitude_nmm, seg.sine_frequency_hz, 0.0)
        elif isinstance(seg, TorqueChirp):
            sweep = (seg.chirp_to_hz - seg.chirp_from_hz) / seg.duration_s
            shape = (seg.chirp_amplitude_nmm, seg.chirp_from_hz, sweep)
        else:
            shape = (0.0, 0.0, 0.0)
        out.append((start_s, end_s, seg.offset_nmm, *shape))
        start_s = end_s
    return tuple(out)


def _gravity(c: Derived, theta2_deg: float) -> float:
    return c.g_amp * math.cos((theta2_deg + c.g_orient) * (math.pi / 180.0))


def _position_law(
    c: Derived,
    e1: float,
    e2: float,
    de1: float,
    de2: float,
    gff2: float,
    pos1: bool,
    pos2: bool,
) -> Pair:
    """u_c on both DoFs; SNRF sees only the velocity errors of position-mode DoFs."""
    u1 = c.kp * e1 + c.kd * de1
    u2 = c.kp * e2 + c.kd * de2 + gff2
    mode = c.snrf_mode
    if mode == 1:
        if pos1:
            u1 += position.snrf(de1, c.ums_pos, c.ums_neg, 0.0, c.shape)
        if pos2:
            u2 += position.snrf(de2, c.ums_pos, c.ums_neg, 0.0, c.shape)
    elif mode == 2:
        w1, w2 = joint_to_actuator_angle((de1 if pos1 else 0.0, de2 if pos2 else 0.0))
        f1 = (c.act_ums1_pos if w1 >= 0.0 else c.act_ums1_neg) * math.tanh(c.shape * w1)
        f2 = (c.act_ums2_pos if w2 >= 0.0 else c.act_ums2_neg) * math.tanh(c.shape * w2)
        j1, j2 = actuator_to_joint_torque((f1, f2))
        u1 += j1
        u2 += j2
    return (u1, u2)


def initial_state(params: ControllerParams, measurement: Measurement) -> ControllerState:
    """State before the first step: free space, at rest, position control on both DoFs."""
    return ControllerState(
        phase=Phase.FREE,
        modes=(Mode.POSITION, Mode.POSITION),
        prev_joint_deg=measurement.joint_deg,
        velocity_deg_s=(0.0, 0.0),
        integral_nmm=(0.0, 0.0),
        u_thr_nmm=(0.0, 0.0),
        td_start_nmm=(0.0, 0.0),
        switch_t_s=0.0,
        release_count=0,
        held=(False, False),
        hold_deg=measurement.joint_deg,
        saturation_sign=(0, 0),
        saturation_count=(0, 0),
        applied_joint_nmm=(0.0, 0.0),
        cycle=0,
        derived=Derived(params),
    )


def step(
    state: ControllerState,
    measurement: Measurement,
    reference: Reference,
    dt_s: float,
    params: ControllerParams,
) -> tuple[ControllerState, ControlOutput, tuple[ControlEvent, ...]]:
    """One control cycle (see the module docstring for the order of operations)."""
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be positive, got {dt_s!r}")
    c = state.derived
    if c.params is not params:
        c = Derived(params)
    t_s = reference.t_s
    events: list[ControlEvent] = []

    # 1. Velocity estimate, over the time since the previous sample (0.0 + dt_s is exact).
    th1, th2 = measurement.joint_deg
    v1, v2 = state.velocity_deg_s
    alpha_pair = state.filter_dt_alpha
    sample = measurement.sample
    span_s = state.held_s + dt_s
    if sample is None or sample != state.prev_sample:
        if span_s != alpha_pair[0]:
            alpha_pair = (span_s, velocity.filter_alpha(c.cutoff_hz, span_s))
        p1, p2 = state.prev_joint_deg
        v1 = velocity.update(p1, th1, v1, span_s, alpha_pair[1])
        v2 = velocity.update(p2, th2, v2, span_s, alpha_pair[1])
        prev_joint, held_s = measurement.joint_deg, 0.0
    else:  # the same sample again: no new motion to differentiate
        prev_joint, held_s = state.prev_joint_deg, span_s

    # 2. External torque estimate T = T_measured − ĝ(θ).
    if c.use_sensor:
        tm1, tm2 = measurement.joint_torque_nmm
    else:
        tm1, tm2 = state.applied_joint_nmm
    text1 = tm1
    text2 = tm2 - _gravity(c, th2)

    # 3. Switching and contact loss.
    phase = state.phase
    mode1, mode2 = state.modes
    i1, i2 = state.integral_nmm
    thr1, thr2 = state.u_thr_nmm
    ts1, ts2 = state.td_start_nmm
    switch_t_s = state.switch_t_s
    count = state.release_count
    held1, held2 = state.held
    hold1, hold2 = state.hold_deg
    text_sel = text1 if c.tdof == 0 else text2

    if held1:
        rp1, rv1 = hold1, 0.0
    else:
        rp1 = reference.position_deg[0]
        rv1 = reference.velocity_deg_s[0]
    if held2:
        rp2, rv2 = hold2, 0.0
    else:
        rp2 = reference.position_deg[1]
        rv2 = reference.velocity_deg_s[1]

    if phase is _FREE:
        if switching.contact_made(text_sel, c.direction, c.threshold):
            # Position output of this very cycle, before the switch: u_thr (bumpless).
            u_pre1, u_pre2 = _position_law(
                c,
                rp1 - th1,
                rp2 - th2,
                rv1 - v1,
                rv2 - v2,
                _gravity(c, rp2),
                mode1 is Mode.POSITION,
                mode2 is Mode.POSITION,
            )
            phase = Phase.CONTACT
            switch_t_s = t_s
            count = 0
            detail = f"{DOF_NAMES[c.tdof]} external torque crossed {c.threshold:g} N·mm"
            if c.torque1 and mode1 is Mode.POSITION:
                mode1 = Mode.TORQUE
                thr1 = u_pre1 if c.handover else 0.0
                ts1, i1 = text1, 0.0
                events.append(
                    ControlEvent("switch", t_s, DOF_NAMES[0], "position", "torque", text1, detail)
                )
            if c.torque2 and mode2 is Mode.POSITION:
                mode2 = Mode.TORQUE
                thr2 = u_pre2 if c.handover else 0.0
                ts2, i2 = text2, 0.0
                events.append(
                    ControlEvent("switch", t_s, DOF_NAMES[1], "position", "torque", text2, detail)
                )
    elif phase is _CONTACT:
        count = switching.release_count(count, text_sel, c.direction, c.release_thr)
        if count >= c.release_cycles:
            phase = Phase.RELEASED
            detail = (
                f"{DOF_NAMES[c.tdof]} external torque below {c.release_thr:g} N·mm "
                f"for {count} cycles; holding position (latched)"
            )
            if mode1 is Mode.TORQUE:
                mode1, held1, hold1, i1 = Mode.POSITION, True, th1, 0.0
                rp1, rv1 = th1, 0.0
                events.append(
                    ControlEvent(
                        "contact_loss", t_s, DOF_NAMES[0], "torque", "position", text1, detail
                    )
                )
            if mode2 is Mode.TORQUE:
                mode2, held2, hold2, i2 = Mode.POSITION, True, th2, 0.0
                rp2, rv2 = th2, 0.0
                events.append(
                    ControlEvent(
                        "contact_loss", t_s, DOF_NAMES[1], "torque", "position", text2, detail
                    )
                )

    # 4. Position law on every DoF, torque law on the torque-mode DoFs, u = S u_c + (I−S) u_f.
    pos1 = mode1 is _POSITION
    pos2 = mode2 is _POSITION
    u1, u2 = _position_law(
        c, rp1 - th1, rp2 - th2, rv1 - v1, rv2 - v2, _gravity(c, rp2), pos1, pos2
    )
    td1 = td2 = 0.0
    sat1, sat2 = state.saturation_sign
    if not pos1:
        td1 = torque.desired_torque(t_s, switch_t_s, ts1, c.target1, c.ramp, c.interp)
        if c.profile1:
            td1 += torque.profile_offset(t_s - switch_t_s - c.ramp, c.profile1)
        di = c.kfi * (td1 - text1)
        if not torque.blocked_by_saturation(di, c.w1[0], c.w1[1], sat1, sat2):
            i1 = torque.integrate(i1, di, c.clamp)
        u1 = i1 + thr1
    if not pos2:
        td2 = torque.desired_torque(t_s, switch_t_s, ts2, c.target2, c.ramp, c.interp)
        if c.profile2:
            td2 += torque.profile_offset(t_s - switch_t_s - c.ramp, c.profile2)
        di = c.kfi * (td2 - text2)
        if not torque.blocked_by_saturation(di, c.w2[0], c.w2[1], sat1, sat2):
            i2 = torque.integrate(i2, di, c.clamp)
        u2 = i2 + thr2

    # 5. A^-T to actuator commands, torque-gain calibration, saturation.
    a1, a2 = joint_to_actuator_torque((u1, u2))
    cmd1 = a1 / c.gain1
    cmd2 = a2 / c.gain2
    lim = c.sat
    new1 = 1 if cmd1 > lim else (-1 if cmd1 < -lim else 0)
    new2 = 1 if cmd2 > lim else (-1 if cmd2 < -lim else 0)
    n1, n2 = state.saturation_count
    if new1 or new2:
        if new1 and new1 != sat1:
            n1 += 1
            events.append(_saturation_event(t_s, 0, cmd1, lim))
        if new2 and new2 != sat2:
            n2 += 1
            events.append(_saturation_event(t_s, 1, cmd2, lim))
        cmd1 = lim * new1 if new1 else cmd1
        cmd2 = lim * new2 if new2 else cmd2
    applied = actuator_to_joint_torque((cmd1 * c.gain1, cmd2 * c.gain2))

    modes = (mode1, mode2)
    vel = (v1, v2)
    new_state = ControllerState(
        phase,
        modes,
        prev_joint,
        vel,
        (i1, i2),
        (thr1, thr2),
        (ts1, ts2),
        switch_t_s,
        count,
        (held1, held2),
        (hold1, hold2),
        (new1, new2),
        (n1, n2),
        applied,
        state.cycle + 1,
        c,
        alpha_pair,
        sample,
        held_s,
    )
    output = ControlOutput(
        (cmd1, cmd2),
        (u1, u2),
        modes,
        (td1, td2),
        (text1, text2),
        vel,
        (new1 != 0, new2 != 0),
    )
    return new_state, output, tuple(events)


def _saturation_event(t_s: float, index: int, command_nmm: float, limit_nmm: float) -> ControlEvent:
    return ControlEvent(
        "saturation",
        t_s,
        ACTUATOR_NAMES[index],
        "normal",
        "saturated",
        command_nmm,
        f"{ACTUATOR_NAMES[index]} command {command_nmm:.1f} N·mm clipped to ±{limit_nmm:g} N·mm",
    )

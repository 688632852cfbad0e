"""The base joint's mechanics as a pure step function: actuators, differential, friction, contact.

State is joint space ``q = (theta1, theta2)`` (abduction, flexion) of the link; the
two actuators sit behind the differential of ``hil_bench.core.transmission``
(``theta_actuator = A q``, ``T_joint = A^T T_actuator``).

Two models share this module; ``params.transmission.enabled`` picks one.

**Compliant (the default, issue 11).** The motors and the link are two bodies joined by
a joint-space spring-damper per DoF, ``tau_s = K (p - q) + D (dp - dq)`` with
``p = A^-1 theta_actuator`` (``transmission.*_stiffness_nmm_per_deg``,
``damping_nmm_s_per_deg``). Each rotor ``i`` (inertia ``J_r``, actuator space) obeys
``J_r dw_i = m_i - c_v w_i - f_i - (A^-T tau_s)_i``; the link obeys
``J_link ddq = tau_s + x(q, dq)``. The encoders read ``theta_actuator`` (motor side) and
the torque sensors ``tau_s`` (link side), as on the hand, so delivered torque − sensor
torque − rotor inertia × acceleration isolates transmission friction. Effects, each off
at 0:

- load-dependent friction (gear efficiency): static and sliding levels both rise by
  ``load_friction_coeff · |(A^-T tau_s)_i|``;
- pad tangential damping: the stick spring becomes ``k_t (q1 - anchor) + d_t dq1``
  (while stuck; bounded by ``mu F_n`` like the spring);
- normal→abduction coupling: ``-normal_to_abduction_coeff · F_n`` on abduction;
- torque chain, DSP delay: see ``sensors.read`` and ``dsp``.

Rotors are integrated explicitly with per-actuator Karnopp friction (on the rotor side
``A M^-1 A^T`` is diagonal, so each actuator sticks or slides on its own; the coupling
runs through the spring); the link is linearly implicit in the transmission spring and
the contacts in touch (``v+ (1 + h D/J + h² K/J) = v + h/J (F + D v)``), so the stiff
stops bound its sub-step only for accuracy (``max_substep_s``).

**Rigid (``transmission.enabled: false``): the first plant**, motors and link one body,
described below; with ``FIRST_PLANT`` it is bit for bit the plant before issue 11. The
load-dependent friction (load = the environment torque reflected to the actuators), the
pad damping and the normal coupling apply to it too, each off at 0.

Model, per actuator ``i``: a first-order current loop (time constant
``current_lag_s``, exact exponential discretisation) towards
``torque_gain · clamp(command, ±saturation)``; dry friction (Stribeck:
``Fc + (Fs - Fc) exp(-(w/vs)²)``) plus viscous friction on the actuator
velocity ``w``; rotor inertia at the actuator output. Link side: link inertia,
gravity on flexion (holding torque ``amplitude · cos(theta2 + orientation)``),
hard stops at ``JOINT_RANGE_DEG`` and the plate, each a unilateral
spring-damper ``max(0, K·pen + D·pen_rate)``, and tangential plate friction: a
stick spring on abduction anchored where contact began, saturating at
``mu · F_n`` (the anchor slides along when saturated, an elasto-plastic
friction element), cleared when contact ends. Joint-space inertia is
``M = A^T diag(J_rotor) A + diag(J_link)``.

Integration: semi-implicit (symplectic) Euler with at least ``params.substeps``
fixed sub-steps per call. Environment torques are evaluated at the end of each
sub-step and used by the next, so the torques reported with a state belong to
that state. A sub-step is never longer than ``max_substep_s(params)``
(``omega·h <= 0.1`` for the stiffest element on the lightest mode and
``h·D/M <= 0.2``); a long ``dt`` (a late real-time tick) just takes more
sub-steps, so the stiff stops cannot go unstable. With the default stops
(50 000 N·mm/deg, 80 N·mm·s/deg) ``omega·h = 0.047`` at 20 sub-steps per 1 ms
and stays below 0.1 down to the minimum of 10. Energy: friction and the
dampers only remove energy; the one numerical artefact is semi-implicit
Euler's bounded O(omega·h) energy wobble inside an undamped spring contact.

Link torque sensors read what the transmission pushes on the link,
``J_link · alpha + gravity + plate normal + tangential - stop torques``
(positive towards +theta): pressing on the plate while held reads
``contact + gravity`` on flexion.

Coupled stiction (the subtle part). Dry friction acts on the actuators, but a
stuck actuator constrains a *combination* of the joints, and the friction it
must supply depends on what the other actuator does. Each sub-step is solved at
velocity level (Karnopp-like, as in time-stepping contact solvers): the
velocity without dry friction ``w*`` is computed, then the dry-friction torques
``f`` must satisfy ``w+ = w* - h W f`` with ``W = A M^-1 A^T`` (the actuator-space
inverse inertia) and, per actuator, either ``w+_i = 0`` with ``|f_i| <= Fs_i``
(stuck), or ``f_i = sign(w+_i) · F_stribeck_i(|w_i|)`` (sliding). With two
actuators this is solved by projected Gauss-Seidel: actuator ``i`` is stuck iff
the velocity it would reach this sub-step, given the other's friction, is
within ``h W_ii Fs_i`` of zero; otherwise it slides. With equal link inertias
(the default) ``W`` is diagonal and one sweep is exact; otherwise two sweeps,
warm-started from the previous sub-step's friction, are used. A stuck
actuator's velocity is exactly zero, so "stuck" means no drift at all; both the
holding friction of a stuck actuator and the decision to break away account
for the load the other actuator puts on it through the differential.

Performance: this runs every 1 ms with 10 (compliant) or 20 (first plant) sub-steps,
so the hot loop uses only local Python floats (no numpy, no attribute lookups);
parameters are read once per call (the compliant model's environment constants once
per parameter object, memoised by identity like the controller's).

Kernels: ``step`` runs ``firmware_emulator/_plantc.c`` when it was compiled at install
(``PLANT_KERNEL == "c"``), a transcription of ``_advance``/``_advance_compliant`` that gives
the same floats bit for bit (tests/emulator/test_plant_kernel.py); this module's Python is
the reference and the fallback (``"python"``). ``HIL_BENCH_PLANT_KERNEL=python`` forces the
reference, ``=c`` insists on the compiled one.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass
from typing import Protocol, cast

from firmware_emulator.params import ActuatorParams, PlantParams
from hil_bench.core.kernel_choice import KernelChoiceError, load_kernel
from hil_bench.core.transmission import JOINT_RANGE_DEG

Pair = tuple[float, float]

_DEG = math.pi / 180.0
#: Beyond this many Stribeck velocities exp(-(w/vs)²) < 1.2e-7: use the Coulomb level.
_CUT = 4.0


@dataclass(frozen=True, slots=True)
class PlantState:
    """Plant state after a step; the torques are those acting at that instant."""

    t_s: float
    joint_deg: Pair
    joint_vel_deg_s: Pair
    #: Current-loop output per actuator: delivered torque (after torque_gain, before friction).
    motor_torque_nmm: Pair
    #: Link-side joint torque sensors: link inertia + gravity + contact + tangential + stops.
    link_torque_nmm: Pair
    #: Plate normal torque on flexion, >= 0.
    contact_nmm: float
    #: Tangential plate torque on abduction resisting the motion (positive = plate pushes -theta1).
    tangential_nmm: float = 0.0
    #: Whether the finger penetrates the plate (tangential anchor is live).
    in_contact: bool = False
    #: Abduction angle the tangential stick spring is anchored at (meaningful when in contact).
    contact_anchor_deg: float = 0.0
    #: Dry-friction torque each actuator supplied in the last sub-step (opposes motion).
    friction_nmm: Pair = (0.0, 0.0)
    #: Whether each actuator was stuck (zero velocity held by static friction) in the last sub-step.
    actuator_stuck: tuple[bool, bool] = (True, True)
    #: Motor-side actuator angles (what the encoders see); ``A @ joint_deg`` when rigid.
    actuator_deg: Pair = (0.0, 0.0)
    #: Motor-side actuator velocities; ``A @ joint_vel_deg_s`` when rigid.
    actuator_vel_deg_s: Pair = (0.0, 0.0)


def joint_inertia(params: PlantParams) -> tuple[float, float, float]:
    """Joint-space inertia ``(M11, M12, M22)`` of ``A^T diag(J_rotor) A + diag(J_link)``."""
    jr1 = params.actuator1.rotor_inertia_nmm_s2_per_deg
    jr2 = params.actuator2.rotor_inertia_nmm_s2_per_deg
    jnt = params.joint
    return (
        jr1 + jr2 + jnt.abduction_link_inertia_nmm_s2_per_deg,
        jr2 - jr1,
        jr1 + jr2 + jnt.flexion_link_inertia_nmm_s2_per_deg,
    )


def max_substep_s(params: PlantParams) -> float:
    """Longest stable sub-step: ``omega·h <= 0.1`` and ``h·D/M <= 0.2`` on the lightest mode.

    Conservative: it assumes every spring (stop, plate, tangential) and damper
    acts at once on the smallest eigen-inertia of ``M``.
    """
    if params.transmission.enabled:
        return _compliant_substep_s(params)
    m11, m12, m22 = joint_inertia(params)
    return _stable_substep_s(m11, m12, m22, params)


def _compliant_substep_s(params: PlantParams) -> float:
    """Compliant model: the rotors are explicit (``omega·h <= 0.1`` and ``h·D/J <= 0.2`` on
    the transmission spring); the link is linearly implicit, so the stiff stops and the
    plate bound the sub-step only for accuracy (``omega·h <= 0.5`` on the link inertia)."""
    tr = params.transmission
    a1, a2 = params.actuator1, params.actuator2
    jr = min(a1.rotor_inertia_nmm_s2_per_deg, a2.rotor_inertia_nmm_s2_per_deg)
    # Each actuator sees A^-T diag(K) A^-1 on its own angle: 0.25·(K1 + K2).
    k_a = 0.25 * (tr.abduction_stiffness_nmm_per_deg + tr.flexion_stiffness_nmm_per_deg)
    h = 0.1 * math.sqrt(jr / k_a)
    if tr.damping_nmm_s_per_deg > 0.0:
        h = min(h, 0.2 * jr / (0.5 * tr.damping_nmm_s_per_deg))
    jnt = params.joint
    jl = min(jnt.abduction_link_inertia_nmm_s2_per_deg, jnt.flexion_link_inertia_nmm_s2_per_deg)
    k_link = params.stops.stiffness_nmm_per_deg + max(
        tr.abduction_stiffness_nmm_per_deg, tr.flexion_stiffness_nmm_per_deg
    )
    if params.plate.enabled:
        k_link += params.plate.stiffness_nmm_per_deg + params.plate.tangential_stiffness_nmm_per_deg
    return min(h, 0.5 * math.sqrt(jl / k_link))


def _stable_substep_s(m11: float, m12: float, m22: float, params: PlantParams) -> float:
    lam_min = 0.5 * (m11 + m22) - math.hypot(0.5 * (m11 - m22), m12)
    stops, plate = params.stops, params.plate
    k_max = stops.stiffness_nmm_per_deg
    d_max = stops.damping_nmm_s_per_deg
    if plate.enabled:
        k_max += plate.stiffness_nmm_per_deg + plate.tangential_stiffness_nmm_per_deg
        d_max += plate.damping_nmm_s_per_deg + plate.tangential_damping_nmm_s_per_deg
    h = 0.1 * math.sqrt(lam_min / k_max)
    if d_max > 0.0:
        h = min(h, 0.2 * lam_min / d_max)
    return h


def _drive(a: ActuatorParams, command_nmm: float, enabled: bool, h_s: float) -> Pair:
    """Current-loop input (gain × clamped command, 0 with the motor off) and its lag factor
    over one sub-step ``h_s``: both models drive the rotors the same way."""
    if enabled:
        sat = a.saturation_nmm
        c = sat if command_nmm > sat else (-sat if command_nmm < -sat else command_nmm)
        u = a.torque_gain * c
    else:
        u = 0.0
    tau = a.current_lag_s
    return u, (1.0 - math.exp(-h_s / tau) if tau > 0.0 else 1.0)


def _friction(a: ActuatorParams) -> tuple[float, float, float, float, float, float]:
    """``(Fs, Fc, Fs - Fc, viscous, 1 / Stribeck velocity, load coefficient)`` of one actuator,
    read once per call for the hot loop."""
    fs = a.static_friction_nmm
    fc = a.coulomb_friction_nmm
    return (
        fs,
        fc,
        fs - fc,
        a.viscous_nmm_per_deg_s,
        1.0 / a.stribeck_velocity_deg_s,
        a.load_friction_coeff,
    )


def initial_state(params: PlantParams, joint_deg: Pair, t_s: float = 0.0) -> PlantState:
    """The plant at rest at ``joint_deg`` with motors off; sensors read the static load there."""
    rest = PlantState(
        t_s=t_s,
        joint_deg=(float(joint_deg[0]), float(joint_deg[1])),
        joint_vel_deg_s=(0.0, 0.0),
        motor_torque_nmm=(0.0, 0.0),
        link_torque_nmm=(0.0, 0.0),
        contact_nmm=0.0,
    )
    if params.transmission.enabled:
        return _initial_compliant(rest, params)
    return _advance(rest, (0.0, 0.0), False, 0.0, params)


def step(
    state: PlantState,
    command_nmm: Pair,
    enabled: bool,
    dt_s: float,
    params: PlantParams,
) -> PlantState:
    """Advance by ``dt_s`` under actuator torque commands ``command_nmm`` (N·mm, output side).

    With ``enabled`` False the current loops get a zero input (motors off; the
    lag state decays).
    """
    if not dt_s > 0.0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    if _KERNEL is not None:
        kp = _kernel_params(params, _KERNEL.PARAM_NAMES)
        return _KERNEL.step(state, command_nmm, enabled, dt_s, kp, PlantState)
    return reference_step(state, command_nmm, enabled, dt_s, params)


def reference_step(
    state: PlantState,
    command_nmm: Pair,
    enabled: bool,
    dt_s: float,
    params: PlantParams,
) -> PlantState:
    """``step`` in Python (``dt_s > 0``): the reference the compiled kernel is tested against."""
    if params.transmission.enabled:
        return _advance_compliant(state, command_nmm, enabled, dt_s, params)
    return _advance(state, command_nmm, enabled, dt_s, params)


def _advance(
    state: PlantState,
    command_nmm: Pair,
    enabled: bool,
    dt_s: float,
    params: PlantParams,
) -> PlantState:
    """The step; ``dt_s == 0`` only evaluates the torques at ``state`` (for ``initial_state``)."""
    a1 = params.actuator1
    a2 = params.actuator2

    # --- per-call constants (hoisted out of the loop) ---------------------------
    m11, m12, m22 = joint_inertia(params)
    if dt_s > 0.0:
        n = params.substeps
        h_max = _stable_substep_s(m11, m12, m22, params)
        if dt_s > n * h_max:
            n = math.ceil(dt_s / h_max)
        h = dt_s / n
    else:
        n = 0
        h = 0.0
    u1, k_lag1 = _drive(a1, command_nmm[0], enabled, h)
    u2, k_lag2 = _drive(a2, command_nmm[1], enabled, h)
    fs1, fc1, ds1, cv1, ivs1, mul1 = _friction(a1)
    fs2, fc2, ds2, cv2, ivs2, mul2 = _friction(a2)

    det = m11 * m22 - m12 * m12
    p11 = m22 / det
    p12 = -m12 / det
    p22 = m11 / det
    hp11 = h * p11
    hp12 = h * p12
    hp22 = h * p22
    # Actuator-space inverse inertia W = A M^-1 A^T, times h.
    hw11 = h * (p11 - 2.0 * p12 + p22)
    hw12 = h * (p11 - p22)
    hw22 = h * (p11 + 2.0 * p12 + p22)
    lim1 = hw11 * fs1
    lim2 = hw22 * fs2
    inv_hw11 = 1.0 / hw11 if hw11 > 0.0 else 0.0
    inv_hw22 = 1.0 / hw22 if hw22 > 0.0 else 0.0
    sweeps = 2 if hw12 != 0.0 else 1  # projected Gauss-Seidel sweeps (module doc)
    jnt = params.joint
    jl1 = jnt.abduction_link_inertia_nmm_s2_per_deg
    jl2 = jnt.flexion_link_inertia_nmm_s2_per_deg
    env = _env_of(params)
    environment = _environment
    exp = math.exp

    # --- state into locals -------------------------------------------------------
    q1, q2 = state.joint_deg
    v1, v2 = state.joint_vel_deg_s
    m1, m2 = state.motor_torque_nmm
    f1, f2 = state.friction_nmm
    stuck1, stuck2 = state.actuator_stuck
    anchor = state.contact_anchor_deg
    in_contact = state.in_contact
    v1_prev = v1
    v2_prev = v2
    x1 = x2 = fn = ft = 0.0

    for i in range(n + 1):
        if i:
            # Current loops (exact first-order response over h).
            m1 += (u1 - m1) * k_lag1
            m2 += (u2 - m2) * k_lag2
            # Velocity without dry friction: motors - viscous (actuator side) + environment.
            w1 = v1 - v2
            w2 = v1 + v2
            d1 = m1 - cv1 * w1
            d2 = m2 - cv2 * w2
            t1 = d1 + d2 + x1
            t2 = d2 - d1 + x2
            v1_prev = v1
            v2_prev = v2
            vs1 = v1 + hp11 * t1 + hp12 * t2
            vs2 = v2 + hp12 * t1 + hp22 * t2
            ws1 = vs1 - vs2
            ws2 = vs1 + vs2
            # Dry friction: projected Gauss-Seidel over the two actuators (module doc). The
            # sliding level is Stribeck at the speed at the start of the sub-step.
            # Load-dependent friction (gear efficiency): both levels rise by coeff·|load|, the
            # load being the environment torque reflected to the actuator (A^-T, inlined).
            if mul1 or mul2:
                ta1 = 0.5 * (x2 - x1)
                ta2 = -0.5 * (x1 + x2)
                gl1 = mul1 * (ta1 if ta1 > 0.0 else -ta1)
                gl2 = mul2 * (ta2 if ta2 > 0.0 else -ta2)
                lim1 = hw11 * (fs1 + gl1)
                lim2 = hw22 * (fs2 + gl2)
                fcl1 = fc1 + gl1
                fcl2 = fc2 + gl2
            else:
                fcl1 = fc1
                fcl2 = fc2
            for _sweep in range(sweeps):  # 2 when W is not diagonal (unequal link inertias)
                z = ws1 - hw12 * f2
                if -lim1 <= z <= lim1:
                    f1 = z * inv_hw11
                    stuck1 = True
                else:
                    r = w1 * ivs1
                    lev = fcl1 + ds1 * exp(-r * r) if -_CUT < r < _CUT else fcl1
                    f1 = lev if z > 0.0 else -lev
                    stuck1 = False
                z = ws2 - hw12 * f1
                if -lim2 <= z <= lim2:
                    f2 = z * inv_hw22
                    stuck2 = True
                else:
                    r = w2 * ivs2
                    lev = fcl2 + ds2 * exp(-r * r) if -_CUT < r < _CUT else fcl2
                    f2 = lev if z > 0.0 else -lev
                    stuck2 = False
            w1 = 0.0 if stuck1 else ws1 - hw11 * f1 - hw12 * f2
            w2 = 0.0 if stuck2 else ws2 - hw12 * f1 - hw22 * f2
            v1 = 0.5 * (w1 + w2)
            v2 = 0.5 * (w2 - w1)
            q1 += h * v1
            q2 += h * v2

        # Environment torques on the link at the new state (used by the next sub-step).
        x1, x2, _k1, _k2, _e1, _e2, fn, ft, anchor, in_contact = environment(
            q1, q2, v1, v2, anchor, in_contact, env
        )

    # Link-side sensors: what the transmission must push on the link.
    if n:
        inv_h = 1.0 / h
        l1 = jl1 * (v1 - v1_prev) * inv_h - x1
        l2 = jl2 * (v2 - v2_prev) * inv_h - x2
    else:
        l1 = -x1
        l2 = -x2
    return PlantState(
        t_s=state.t_s + dt_s,
        joint_deg=(q1, q2),
        joint_vel_deg_s=(v1, v2),
        motor_torque_nmm=(m1, m2),
        link_torque_nmm=(l1, l2),
        contact_nmm=fn,
        tangential_nmm=ft,
        in_contact=in_contact,
        contact_anchor_deg=anchor if in_contact else 0.0,
        friction_nmm=(f1, f2),
        actuator_stuck=(stuck1, stuck2),
        actuator_deg=(q1 - q2, q1 + q2),
        actuator_vel_deg_s=(v1 - v2, v1 + v2),
    )


# -- the compliant transmission -------------------------------------------------------------


def _environment(
    q1: float,
    q2: float,
    v1: float,
    v2: float,
    anchor: float,
    in_contact: bool,
    env: _Env,
) -> tuple[float, float, float, float, float, float, float, float, float, bool]:
    """Environment torques on the link at ``(q, v)`` and their active stiffness and damping.

    Returns ``(x1, x2, k1, k2, d1, d2, fn, ft, anchor, in_contact)``; ``k``/``d`` are
    ``-dx/dq``/``-dx/dv`` of the springs and dampers in contact, which the linearly implicit
    link update uses.
    """
    x1 = 0.0
    x2 = -env.g_amp * math.cos(q2 * _DEG + env.g_phase) if env.g_amp else 0.0
    k1 = k2 = d1 = d2 = 0.0
    ks, dst = env.ks, env.dst
    if q1 < env.lo1:
        s = ks * (env.lo1 - q1) - dst * v1
        if s > 0.0:
            x1 += s
            k1 += ks
            d1 += dst
    elif q1 > env.hi1:
        s = ks * (q1 - env.hi1) + dst * v1
        if s > 0.0:
            x1 -= s
            k1 += ks
            d1 += dst
    if q2 < env.lo2:
        s = ks * (env.lo2 - q2) - dst * v2
        if s > 0.0:
            x2 += s
            k2 += ks
            d2 += dst
    elif q2 > env.hi2:
        s = ks * (q2 - env.hi2) + dst * v2
        if s > 0.0:
            x2 -= s
            k2 += ks
            d2 += dst
    fn = ft = 0.0
    if env.plate_on and q2 > env.qp:
        fn = env.ke * (q2 - env.qp) + env.de * v2
        if fn < 0.0:
            fn = 0.0
        else:
            k2 += env.ke
            d2 += env.de
        if not in_contact:
            in_contact = True
            anchor = q1
        kt = env.kt
        ft = kt * (q1 - anchor)
        lim = env.mu * fn
        if ft > lim:
            ft = lim
            anchor = q1 - lim / kt
        elif ft < -lim:
            ft = -lim
            anchor = q1 + lim / kt
        else:
            ft += env.dtan * v1
            if ft > lim:
                ft = lim
            elif ft < -lim:
                ft = -lim
            else:
                k1 += kt
                d1 += env.dtan
        x2 -= fn
        x1 -= ft + env.cn * fn
    else:
        in_contact = False
    return x1, x2, k1, k2, d1, d2, fn, ft, anchor, in_contact


class _Env:
    """The link's environment constants, read once per call."""

    __slots__ = (
        "cn",
        "de",
        "dst",
        "dtan",
        "g_amp",
        "g_phase",
        "hi1",
        "hi2",
        "ke",
        "ks",
        "kt",
        "lo1",
        "lo2",
        "mu",
        "plate_on",
        "qp",
    )

    def __init__(self, params: PlantParams) -> None:
        grav, stops, plate = params.gravity, params.stops, params.plate
        self.g_amp = grav.amplitude_nmm
        self.g_phase = grav.orientation_deg * _DEG
        (self.lo1, self.hi1), (self.lo2, self.hi2) = JOINT_RANGE_DEG
        self.ks = stops.stiffness_nmm_per_deg
        self.dst = stops.damping_nmm_s_per_deg
        self.plate_on = plate.enabled
        self.qp = plate.flexion_deg
        self.ke = plate.stiffness_nmm_per_deg
        self.de = plate.damping_nmm_s_per_deg
        self.mu = plate.tangential_friction_coeff
        self.kt = plate.tangential_stiffness_nmm_per_deg
        self.dtan = plate.tangential_damping_nmm_s_per_deg
        self.cn = plate.normal_to_abduction_coeff


_ENV_CACHE: dict[int, tuple[PlantParams, _Env]] = {}


def _env_of(params: PlantParams) -> _Env:
    """``_Env`` memoised by the identity of the (frozen) params: derived from them alone."""
    hit = _ENV_CACHE.get(id(params))
    if hit is None or hit[0] is not params:
        if len(_ENV_CACHE) > 64:
            _ENV_CACHE.clear()
        hit = (params, _Env(params))
        _ENV_CACHE[id(params)] = hit
    return hit[1]


def _initial_compliant(rest: PlantState, params: PlantParams) -> PlantState:
    """At rest with the link at ``rest.joint_deg`` and the springs deflected to carry its load."""
    tr = params.transmission
    q1, q2 = rest.joint_deg
    x1, x2, *_, fn, ft, anchor, in_contact = _environment(
        q1, q2, 0.0, 0.0, 0.0, False, _env_of(params)
    )
    # K (p - q) = -x: the motor side sits where the spring holds the link in equilibrium.
    p1 = q1 - x1 / tr.abduction_stiffness_nmm_per_deg
    p2 = q2 - x2 / tr.flexion_stiffness_nmm_per_deg
    return dataclasses.replace(
        rest,
        link_torque_nmm=(-x1, -x2),
        contact_nmm=fn,
        tangential_nmm=ft,
        in_contact=in_contact,
        contact_anchor_deg=anchor if in_contact else 0.0,
        actuator_deg=(p1 - p2, p1 + p2),
    )


def _advance_compliant(
    state: PlantState,
    command_nmm: Pair,
    enabled: bool,
    dt_s: float,
    params: PlantParams,
) -> PlantState:
    """One step of the compliant model (module doc, "Series compliance")."""
    a1 = params.actuator1
    a2 = params.actuator2
    tr = params.transmission
    env = _env_of(params)
    n = params.substeps
    h_max = _compliant_substep_s(params)
    if dt_s > n * h_max:
        n = math.ceil(dt_s / h_max)
    h = dt_s / n
    u1, k_lag1 = _drive(a1, command_nmm[0], enabled, h)
    u2, k_lag2 = _drive(a2, command_nmm[1], enabled, h)
    fs1, fc1, ds1, cv1, ivs1, mul1 = _friction(a1)
    fs2, fc2, ds2, cv2, ivs2, mul2 = _friction(a2)
    hj1 = h / a1.rotor_inertia_nmm_s2_per_deg
    hj2 = h / a2.rotor_inertia_nmm_s2_per_deg
    ihj1 = 1.0 / hj1
    ihj2 = 1.0 / hj2
    kk1 = tr.abduction_stiffness_nmm_per_deg
    kk2 = tr.flexion_stiffness_nmm_per_deg
    dd = tr.damping_nmm_s_per_deg
    jnt = params.joint
    hl1 = h / jnt.abduction_link_inertia_nmm_s2_per_deg
    hl2 = h / jnt.flexion_link_inertia_nmm_s2_per_deg
    exp = math.exp
    environment = _environment

    q1, q2 = state.joint_deg
    v1, v2 = state.joint_vel_deg_s
    r1, r2 = state.actuator_deg
    w1, w2 = state.actuator_vel_deg_s
    m1, m2 = state.motor_torque_nmm
    stuck1, stuck2 = state.actuator_stuck
    f1, f2 = state.friction_nmm
    anchor = state.contact_anchor_deg
    in_contact = state.in_contact
    x1, x2, k1, k2, e1, e2, fn, ft, anchor, in_contact = environment(
        q1, q2, v1, v2, anchor, in_contact, env
    )
    for _ in range(n):
        m1 += (u1 - m1) * k_lag1
        m2 += (u2 - m2) * k_lag2
        # Transmission torque on the link (joint space) and its reaction on each actuator.
        s1 = kk1 * (0.5 * (r1 + r2) - q1) + dd * (0.5 * (w1 + w2) - v1)
        s2 = kk2 * (0.5 * (r2 - r1) - q2) + dd * (0.5 * (w2 - w1) - v2)
        ta1 = 0.5 * (s1 - s2)
        ta2 = 0.5 * (s1 + s2)
        # Rotors: explicit, with per-actuator Karnopp friction (W is diagonal on this side).
        gl = mul1 * (ta1 if ta1 > 0.0 else -ta1)
        z = w1 + hj1 * (m1 - cv1 * w1 - ta1)
        lim = hj1 * (fs1 + gl)
        if -lim <= z <= lim:
            f1 = z * ihj1
            w1 = 0.0
            stuck1 = True
        else:
            r = w1 * ivs1
            lev = fc1 + gl + (ds1 * exp(-r * r) if -_CUT < r < _CUT else 0.0)
            f1 = lev if z > 0.0 else -lev
            w1 = z - hj1 * f1
            stuck1 = False
        gl = mul2 * (ta2 if ta2 > 0.0 else -ta2)
        z = w2 + hj2 * (m2 - cv2 * w2 - ta2)
        lim = hj2 * (fs2 + gl)
        if -lim <= z <= lim:
            f2 = z * ihj2
            w2 = 0.0
            stuck2 = True
        else:
            r = w2 * ivs2
            lev = fc2 + gl + (ds2 * exp(-r * r) if -_CUT < r < _CUT else 0.0)
            f2 = lev if z > 0.0 else -lev
            w2 = z - hj2 * f2
            stuck2 = False
        r1 += h * w1
        r2 += h * w2
        # Link: linearly implicit Euler in the transmission spring and the active contacts.
        dk = dd + e1
        s1 = kk1 * (0.5 * (r1 + r2) - q1) + dd * (0.5 * (w1 + w2) - v1)
        v1 = (v1 + hl1 * (s1 + x1 + dk * v1)) / (1.0 + hl1 * (dk + h * (kk1 + k1)))
        dk = dd + e2
        s2 = kk2 * (0.5 * (r2 - r1) - q2) + dd * (0.5 * (w2 - w1) - v2)
        v2 = (v2 + hl2 * (s2 + x2 + dk * v2)) / (1.0 + hl2 * (dk + h * (kk2 + k2)))
        q1 += h * v1
        q2 += h * v2
        x1, x2, k1, k2, e1, e2, fn, ft, anchor, in_contact = environment(
            q1, q2, v1, v2, anchor, in_contact, env
        )
    # Link-side sensors read the transmission torque on the link.
    s1 = kk1 * (0.5 * (r1 + r2) - q1) + dd * (0.5 * (w1 + w2) - v1)
    s2 = kk2 * (0.5 * (r2 - r1) - q2) + dd * (0.5 * (w2 - w1) - v2)
    return PlantState(
        t_s=state.t_s + dt_s,
        joint_deg=(q1, q2),
        joint_vel_deg_s=(v1, v2),
        motor_torque_nmm=(m1, m2),
        link_torque_nmm=(s1, s2),
        contact_nmm=fn,
        tangential_nmm=ft,
        in_contact=in_contact,
        contact_anchor_deg=anchor if in_contact else 0.0,
        friction_nmm=(f1, f2),
        actuator_stuck=(stuck1, stuck2),
        actuator_deg=(r1, r2),
        actuator_vel_deg_s=(w1, w2),
    )


# -- the compiled kernel (module doc, "Kernels") ------------------------------------------------


class _Kernel(Protocol):
    """What ``firmware_emulator/_plantc.c`` provides."""

    PARAM_NAMES: tuple[str, ...]
    STATE_FIELDS: tuple[str, ...]

    def step(
        self,
        state: PlantState,
        command_nmm: Pair,
        enabled: bool,
        dt_s: float,
        kernel_params: tuple[float, ...],
        state_type: type[PlantState],
        /,
    ) -> PlantState: ...


_KERNEL = cast("_Kernel | None", load_kernel())
_FIELDS = tuple(f.name for f in dataclasses.fields(PlantState))
if _KERNEL is not None and _KERNEL.STATE_FIELDS != _FIELDS:
    # The kernel fills PlantState's slots by name: a changed PlantState needs its C updated.
    raise KernelChoiceError(
        f"firmware_emulator/_plantc.c fills {_KERNEL.STATE_FIELDS}, PlantState has {_FIELDS}"
    )
#: Which step runs in this process: ``"c"`` (compiled) or ``"python"`` (the reference).
PLANT_KERNEL = "python" if _KERNEL is None else "c"
_KP_CACHE: dict[int, tuple[PlantParams, tuple[str, ...], tuple[float, ...]]] = {}


def _kernel_params(params: PlantParams, names: tuple[str, ...]) -> tuple[float, ...]:
    """The compiled step's parameters as one tuple of floats, memoised by identity like
    ``_env_of``: the joint ranges, ``max_substep_s`` (computed here, with Python's own
    ``math.hypot``), then the fields at the key paths ``names`` (the kernel's
    ``PARAM_NAMES``), in that order."""
    hit = _KP_CACHE.get(id(params))
    if hit is None or hit[0] is not params or hit[1] is not names:
        (lo1, hi1), (lo2, hi2) = JOINT_RANGE_DEG
        fields = (operator.attrgetter(name)(params) for name in names)
        values = (lo1, hi1, lo2, hi2, max_substep_s(params), *fields)
        if len(_KP_CACHE) > 64:
            _KP_CACHE.clear()
        hit = (params, names, tuple(float(v) for v in values))
        _KP_CACHE[id(params)] = hit
    return hit[2]

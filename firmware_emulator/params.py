"""Plant and sensor parameters of the emulated base joint, declared once.

Units throughout: degrees, N·mm, seconds (docs/design.md §3). Every default is the
docs/design.md §4 starting point or, where §4 is silent, a value whose derivation is
given in its ``doc``. The key names (in particular those of ``plate``) are a
user-facing contract: scenario files override them by name.

Inertia split (docs/design.md §4: each joint DoF sees ≈0.056 N·mm·s²/deg in total):
a rotor of ≈1 g·cm² = 1e-7 kg·m² = 1e-4 N·mm·s²/rad behind a ≈120:1 gear
reflects 1e-4 · 120² = 1.44 N·mm·s²/rad = 0.0251 N·mm·s²/deg to the actuator
output. Through the differential ``M = A^T diag(J_rotor) A + diag(J_link)``
and ``A^T A = 2 I``, so each joint sees both rotors: 2 · 0.0252 = 0.0504. The
remaining 0.0056 N·mm·s²/deg is the link (finger ≈90 g with its centre of mass
≈50 mm out gives m·r² ≈ 0.0039 N·mm·s²/deg, plus the link's own rotational
inertia).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError, field_validator, model_validator

from hil_bench.core.declared import Declared, param, section
from hil_bench.core.transmission import JOINT_RANGE_DEG
from hil_bench.core.yamlsource import YamlSourceError, load_file

_ABD_RANGE, _FLEX_RANGE = JOINT_RANGE_DEG


class PlantParamsError(Exception):
    """Bad plant parameters; the message has one line per problem, each naming its key path."""


class ActuatorParams(Declared):
    """One actuator (motor, current loop, gear) at its output; the defaults are actuator 1's."""

    static_friction_nmm: float = param(
        15.5,
        unit="N·mm",
        ge=0.0,
        le=200.0,
        doc="Breakaway (stiction) torque at the actuator output: Coulomb 9.5 + a stiction "
        "margin of 6 (harmonic drive + belt: 5-10 N·mm per actuator, estimate).",
    )
    coulomb_friction_nmm: float = param(
        9.5,
        unit="N·mm",
        ge=0.0,
        le=200.0,
        doc="Sliding (Coulomb) friction level, <= static; docs/design.md §4 actuator 1.",
    )
    viscous_nmm_per_deg_s: float = param(
        1.0,
        unit="N·mm/(deg/s)",
        ge=0.0,
        le=10.0,
        doc="Viscous friction on actuator velocity: the top of the 0.3-1 band of a small "
        "harmonic drive at the output (estimate); the first plant's 0.03 left the "
        "torque loops without damping.",
    )
    stribeck_velocity_deg_s: float = param(
        0.5,
        unit="deg/s",
        gt=0.0,
        le=100.0,
        doc="Stribeck velocity: friction falls from static to Coulomb over this speed "
        "(docs/design.md §4).",
    )
    load_friction_coeff: float = param(
        0.2,
        unit="1",
        ge=0.0,
        le=0.5,
        doc="Load-dependent friction: extra static and sliding friction = coeff · |transmitted "
        "torque| (gear efficiency 80-90 % → 0.05-0.2, estimate); 0 = off.",
    )
    torque_gain: float = param(
        1.0,
        unit="1",
        gt=0.0,
        le=2.0,
        doc="Delivered/commanded torque (torque-constant mismatch); actuator 1 is nominal.",
    )
    current_lag_s: float = param(
        0.0005,
        unit="s",
        ge=0.0,
        le=0.1,
        doc="First-order current-loop time constant (0 = ideal current loop); docs/design.md §4.",
    )
    saturation_nmm: float = param(
        750.0,
        unit="N·mm",
        gt=0.0,
        le=5000.0,
        doc="Command saturation of the current loop, symmetric; docs/design.md §4.",
    )
    rotor_inertia_nmm_s2_per_deg: float = param(
        0.0252,
        unit="N·mm·s²/deg",
        gt=0.0,
        le=10.0,
        doc="Rotor+gear inertia reflected to the actuator output: 1 g·cm² · 120² (module doc).",
    )

    @model_validator(mode="after")
    def _coulomb_below_static(self) -> ActuatorParams:
        if self.coulomb_friction_nmm > self.static_friction_nmm:
            raise ValueError(
                f"coulomb_friction_nmm ({self.coulomb_friction_nmm}) must not exceed "
                f"static_friction_nmm ({self.static_friction_nmm})"
            )
        return self


class Actuator2Params(ActuatorParams):
    """Actuator 2: same model, own defaults (the actuators differ on purpose, docs/design.md §4)."""

    static_friction_nmm: float = param(
        18.5,
        unit="N·mm",
        ge=0.0,
        le=200.0,
        doc="Breakaway (stiction) torque at the actuator output: Coulomb 12 + a stiction "
        "margin of 6.5 (5-10 N·mm, estimate); actuator 2 stays the stiffer one.",
    )
    coulomb_friction_nmm: float = param(
        12.0,
        unit="N·mm",
        ge=0.0,
        le=200.0,
        doc="Sliding (Coulomb) friction level, <= static: the first plant's 11.5 + 0.5, keeping "
        "2.5 N·mm above actuator 1 (the actuators differ on purpose).",
    )
    viscous_nmm_per_deg_s: float = param(
        1.04,
        unit="N·mm/(deg/s)",
        ge=0.0,
        le=10.0,
        doc="Viscous friction on actuator velocity: actuator 1's + 4 % (the actuators differ "
        "on purpose; a larger difference loads joint 1 in every flexion move).",
    )
    load_friction_coeff: float = param(
        0.13,
        unit="1",
        ge=0.0,
        le=0.5,
        doc="Load-dependent friction of actuator 2's drive train (gear efficiency 80-90 % → "
        "0.05-0.2, estimate): a more efficient gear than actuator 1's 0.2 (the actuators differ "
        "on purpose). With equal coefficients a flexion stick-slip moves both actuators at once "
        "and Controller 2's torque loop hunts by ≈±10 N·mm; with unequal ones they break away "
        "one at a time, in smaller steps. Sensitive: 0.16 gave Controller 2 the hunting back, "
        "0.10 took its joint 1 RMSE down to 0.53 of the paper's (5 seeds).",
    )
    torque_gain: float = param(
        0.96,
        unit="1",
        gt=0.0,
        le=2.0,
        doc="Delivered/commanded torque: actuator 2 delivers 4 % less (docs/design.md §4).",
    )


class JointParams(Declared):
    """Link-side (after the differential) properties of the two joints."""

    abduction_link_inertia_nmm_s2_per_deg: float = param(
        0.0056,
        unit="N·mm·s²/deg",
        gt=0.0,
        le=10.0,
        doc="Link inertia about the abduction axis: 0.056 total minus 2 rotors (module doc).",
    )
    flexion_link_inertia_nmm_s2_per_deg: float = param(
        0.0056,
        unit="N·mm·s²/deg",
        gt=0.0,
        le=10.0,
        doc="Link inertia about the flexion axis: 0.056 total minus 2 rotors (module doc).",
    )


class TransmissionParams(Declared):
    """Series compliance between the motors and the link (belts, harmonic drive, differential).

    Joint space, per DoF: the link is driven through ``tau_s = K (p - q) + D (dp - dq)`` where
    ``p = A^-1 theta_actuator`` is the motor side expressed as joint angles and ``q`` the link.
    The encoders sit on the motor side and the torque sensors on the link side (as on the
    hand), so the controller sees ``p`` and ``tau_s``. ``enabled: false`` gives the rigid
    model (motors and link one body), the plant before compliance was added.
    """

    enabled: bool = param(
        True, unit="", doc="Series compliance on; false = rigid transmission (old plant)."
    )
    abduction_stiffness_nmm_per_deg: float = param(
        800.0,
        unit="N·mm/deg",
        gt=0.0,
        le=100000.0,
        doc="Joint-level transmission stiffness, abduction: belt + harmonic drive, 300-800 "
        "N·mm/deg for this finger (estimate); the stiff end, as below ≈600 the "
        "paper's torque loop (K_fi 0.1/sample) hunts with ±40 N·mm on this plant.",
    )
    flexion_stiffness_nmm_per_deg: float = param(
        800.0,
        unit="N·mm/deg",
        gt=0.0,
        le=100000.0,
        doc="Joint-level transmission stiffness, flexion: same chain as abduction (same range).",
    )
    damping_nmm_s_per_deg: float = param(
        1.3,
        unit="N·mm·s/deg",
        ge=0.0,
        le=100.0,
        doc="Structural (hysteresis) damping of the transmission: zeta = 1.3/(2·sqrt(800·0.0056))"
        " ≈ 0.3 on the link resonance, the top of harmonic drives' 0.1-0.3 (estimate).",
    )


class GravityParams(Declared):
    """Gravity: flexion holding torque ``amplitude · cos(theta2 + orientation)``; none on abduction.

    The abduction axis is taken as vertical (the seed's finger flexes down onto a plate), so
    gravity loads flexion only.
    """

    amplitude_nmm: float = param(
        40.0,
        unit="N·mm",
        ge=0.0,
        le=1000.0,
        doc="Peak holding torque on flexion: finger ≈90 g at ≈50 mm "
        "(docs/design.md §3/§4). 0 = off.",
    )
    orientation_deg: float = param(
        0.0,
        unit="deg",
        ge=-180.0,
        le=180.0,
        doc="Hand orientation: phase added to theta2; 0 = finger horizontal at theta2 = 0.",
    )


class PlateParams(Declared):
    """The glass plate: unilateral spring-damper on flexion, tangential stick-slip on abduction."""

    enabled: bool = param(True, unit="", doc="Whether the plate is present in the scenario.")
    flexion_deg: float = param(
        26.0,
        unit="deg",
        ge=_FLEX_RANGE[0],
        le=_FLEX_RANGE[1],
        doc="Flexion angle where contact begins: ≈1.3 s after a 20 deg/s start from 0 (seed).",
    )
    stiffness_nmm_per_deg: float = param(
        500.0,
        unit="N·mm/deg",
        gt=0.0,
        le=20000.0,
        doc="Environment stiffness K_e; docs/design.md §4.",
    )
    damping_nmm_s_per_deg: float = param(
        10.0,
        unit="N·mm·s/deg",
        ge=0.0,
        le=500.0,
        doc="Environment damping D_e; docs/design.md §4 (≈2 makes the seed gains bounce).",
    )
    tangential_friction_coeff: float = param(
        0.2,
        unit="1",
        ge=0.0,
        le=2.0,
        doc="Max |abduction torque| / normal torque (equal lever arms assumed); 0.2 bounds the "
        "seed's 40-52 N·mm joint-1 variation at 300 N·mm.",
    )
    tangential_stiffness_nmm_per_deg: float = param(
        100.0,
        unit="N·mm/deg",
        gt=0.0,
        le=20000.0,
        doc="Stick spring on abduction while in contact: the fingertip pad's shear stiffness "
        "at the joint, 30-100 N·mm/deg (estimate); the first plant had 300.",
    )
    tangential_damping_nmm_s_per_deg: float = param(
        1.0,
        unit="N·mm·s/deg",
        ge=0.0,
        le=100.0,
        doc="Damping of the fingertip pad's tangential stick spring (rubber pad, 1-5 "
        "N·mm·s/deg, estimate); acts only while stuck. 0 = off. The light end: it sets how "
        "much Controller 1's zero-torque abduction loop hunts on the pad, and that motion "
        "reaches the flexion torque through the per-actuator friction of the differential "
        "(the paper's coupling); at 3 the two controllers' joint 2 errors differed by 9 %.",
    )
    normal_to_abduction_coeff: float = param(
        0.02,
        unit="1",
        ge=-0.5,
        le=0.5,
        doc="Abduction torque per normal torque (contact point off the flexion plane: lever "
        "ratio 0.02-0.1, estimate); positive pushes towards -theta1. 0 = off.",
    )


class StopParams(Declared):
    """Hard stops at the joint ranges (``transmission.JOINT_RANGE_DEG``), unilateral."""

    stiffness_nmm_per_deg: float = param(
        50000.0,
        unit="N·mm/deg",
        gt=0.0,
        le=1.0e6,
        doc="Stop stiffness: 1400 N·mm (both motors saturated) rests 0.03° inside the stop, 700 "
        "N·mm from rest 2° away overshoots ≈0.1°; "
        "omega·h = 0.047 at h = 50 µs, so semi-implicit Euler is well inside its limit.",
    )
    damping_nmm_s_per_deg: float = param(
        80.0,
        unit="N·mm·s/deg",
        ge=0.0,
        le=10000.0,
        doc="Stop damping: zeta ≈ 0.75 with 0.056 N·mm·s²/deg; h·D/M = 0.07 at h = 50 µs.",
    )


class SensorParams(Declared):
    """Actuator-side encoders and link-side joint torque sensors (docs/design.md §4)."""

    encoder_resolution_deg: float = param(
        0.001,
        unit="deg",
        gt=0.0,
        le=1.0,
        doc="Actuator-side encoder quantum; docs/design.md §4.",
    )
    torque_noise_sigma_nmm: float = param(
        11.0,
        unit="N·mm",
        ge=0.0,
        le=100.0,
        doc="Raw white noise of the torque chain before its low-pass (strain gauges near PWM "
        "motor drives: σ 5-12 N·mm, estimate); ≈4.3 N·mm after the 50 Hz low-pass. Most of "
        "the joint 1 torque variation (max - min of the abduction sensor) is this noise; at "
        "5 that figure fell to 0.4 of the paper's.",
    )
    torque_lsb_nmm: float = param(
        0.25,
        unit="N·mm",
        gt=0.0,
        le=10.0,
        doc="Torque-sensor quantum (ADC LSB); docs/design.md §4.",
    )
    torque_offset1_nmm: float = param(
        0.5,
        unit="N·mm",
        ge=-100.0,
        le=100.0,
        doc="Abduction torque-sensor zero offset: small, uncompensated (docs/design.md §4).",
    )
    torque_offset2_nmm: float = param(
        -0.8,
        unit="N·mm",
        ge=-100.0,
        le=100.0,
        doc="Flexion torque-sensor zero offset: small, uncompensated (docs/design.md §4).",
    )
    torque_range_nmm: float = param(
        1500.0,
        unit="N·mm",
        gt=0.0,
        le=100000.0,
        doc="Torque-sensor full scale: readings clamp at ±range and flag saturation.",
    )
    torque_cutoff_hz: float = param(
        50.0,
        unit="Hz",
        ge=0.0,
        le=500.0,
        doc="First-order low-pass of the torque chain (strain-gauge amplifier + DSP filter, "
        "15-50 Hz, estimate), applied to link torque + noise at each sample. 0 = off.",
    )
    torque_noise_slow_sigma_nmm: float = param(
        0.0,
        unit="N·mm",
        ge=0.0,
        le=100.0,
        doc="Slow (Gauss-Markov) part of the raw torque-chain noise, on top of the white floor: "
        "a bridge amplifier's 1/f and thermal/EMI wander (estimate). Shaped from the white "
        "floor's own draws, so 0 when that is 0. 0 = off.",
    )
    torque_noise_corner_hz: float = param(
        3.0,
        unit="Hz",
        gt=0.0,
        le=100.0,
        doc="Corner of the slow noise part (its first-order spectrum falls above it; 1/f noise "
        "and drift sit at a few Hz and below, estimate).",
    )
    torque_drift1_nmm_per_s: float = param(
        0.0,
        unit="N·mm/s",
        ge=-10.0,
        le=10.0,
        doc="Abduction torque-sensor offset drift (strain-gauge warm-up), linear in time. 0 = off.",
    )
    torque_drift2_nmm_per_s: float = param(
        0.0,
        unit="N·mm/s",
        ge=-10.0,
        le=10.0,
        doc="Flexion torque-sensor offset drift (strain-gauge warm-up), linear in time. 0 = off.",
    )
    torque_crosstalk: float = param(
        0.0,
        unit="1",
        ge=-0.2,
        le=0.2,
        doc="Fraction of the flexion torque read by the abduction sensor (strain-gauge "
        "cross-sensitivity of a 2-DoF joint, 1-5 % is typical, estimate). 0 = off.",
    )
    delay_cycles: int = param(
        2,
        unit="cycles",
        ge=0,
        le=10,
        doc="Host↔DSP delay: the DSP answers a command with the sample of this many periods "
        "earlier (ADC, filter and frame latency; 1-3 ms, estimate). 0 = off. 2, as the first "
        "prototype had: with 1, Controller 1's two integral loops hunted too little for the "
        "paper's joint 2 error (RMSE ratio 0.66).",
    )


class InitialParams(Declared):
    """Initial joint position; None means the caller starts at the reference's initial position."""

    abduction_deg: float | None = param(
        None,
        unit="deg",
        ge=_ABD_RANGE[0],
        le=_ABD_RANGE[1],
        doc="Initial abduction; None = the reference's initial value.",
    )
    flexion_deg: float | None = param(
        None,
        unit="deg",
        ge=_FLEX_RANGE[0],
        le=_FLEX_RANGE[1],
        doc="Initial flexion; None = the reference's initial value.",
    )


class PlantParams(Declared):
    """Everything the plant and the sensors need; one frozen, validated object."""

    actuator1: ActuatorParams = section(doc="actuator 1 (motor, current loop, gear)")
    actuator2: Actuator2Params = section(doc="actuator 2 (motor, current loop, gear)")
    joint: JointParams = section(doc="the two joints, link side")
    transmission: TransmissionParams = section(doc="series compliance between motors and link")
    gravity: GravityParams = section(doc="gravity on the link")
    plate: PlateParams = section(doc="the glass plate")
    stops: StopParams = section(doc="hard stops at the joint ranges")
    sensors: SensorParams = section(doc="the encoders and joint torque sensors")
    initial: InitialParams = section(doc="where the joints start")
    substeps: int = param(
        10,
        unit="1",
        ge=10,
        le=1000,
        doc="Minimum integration sub-steps per step call (100 µs at 1 kHz: the compliant "
        "model's link is implicit, its stiffest element needs h <= 165 µs; the rigid first "
        "plant used 20); more are taken automatically if dt would make a sub-step unstable.",
    )

    @field_validator("actuator2", mode="before")
    @classmethod
    def _accept_plain_actuator(cls, value: Any) -> Any:
        """Accept a plain ActuatorParams for actuator 2 (all its fields are explicit)."""
        if isinstance(value, ActuatorParams) and not isinstance(value, Actuator2Params):
            return value.model_dump()
        return value


#: The first plant (the defaults before issue 11) as overrides of today's defaults: rigid
#: transmission, none of the hand-like effects, the first friction and sensor values. With
#: these the plant, the sensors and the DSP reproduce the first plant bit for bit (tested),
#: so ``load_plant_params(FIRST_PLANT)`` is the ablation baseline "everything new off".
FIRST_PLANT: dict[str, Any] = {
    "transmission": {"enabled": False},
    "actuator1": {
        "static_friction_nmm": 12.0,
        "coulomb_friction_nmm": 9.5,
        "viscous_nmm_per_deg_s": 0.03,
        "load_friction_coeff": 0.0,
    },
    "actuator2": {
        "static_friction_nmm": 14.5,
        "coulomb_friction_nmm": 11.5,
        "viscous_nmm_per_deg_s": 0.035,
        "load_friction_coeff": 0.0,
    },
    "plate": {
        "tangential_stiffness_nmm_per_deg": 300.0,
        "tangential_damping_nmm_s_per_deg": 0.0,
        "normal_to_abduction_coeff": 0.0,
    },
    "sensors": {
        "torque_noise_sigma_nmm": 1.0,
        "torque_cutoff_hz": 0.0,
        "torque_drift1_nmm_per_s": 0.0,
        "torque_drift2_nmm_per_s": 0.0,
        "torque_crosstalk": 0.0,
        "delay_cycles": 0,
    },
    "substeps": 20,
}


def merged(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``overrides`` merged in, nested mappings key by key (neither is changed)."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merged(out[key], value)
        else:
            out[key] = value
    return out


def _format_errors(exc: ValidationError) -> str:
    lines: list[str] = []
    for err in exc.errors():
        loc = ".".join(str(part) for part in err["loc"]) or "<root>"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key" + _allowed_keys_hint(err["loc"][:-1])
        elif msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        lines.append(f"{loc}: {msg}")
    return "\n".join(lines)


def _allowed_keys_hint(parent: tuple[int | str, ...]) -> str:
    model: type[BaseModel] = PlantParams
    for part in parent:
        field = model.model_fields.get(str(part))
        ann = field.annotation if field is not None else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return ""
        model = ann
    return " (allowed: " + ", ".join(model.model_fields) + ")"


def load_plant_params(mapping: dict[str, Any] | None) -> PlantParams:
    """Validate a (possibly partial) mapping of overrides; None gives the defaults."""
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        raise PlantParamsError(
            f"<root>: plant parameters must be a mapping, got {type(mapping).__name__}"
        )
    try:
        return PlantParams.model_validate(mapping)
    except ValidationError as exc:
        raise PlantParamsError(_format_errors(exc)) from None


def load_plant_params_file(path: str | Path) -> PlantParams:
    """Load plant parameters from a YAML file (an empty file gives the defaults).

    Read within the bounds of every YAML the bench reads (``yamlsource``); each
    message names the file, the line and the key path.
    """
    try:
        located = load_file(path)
    except YamlSourceError as exc:
        raise PlantParamsError(str(exc)) from None
    try:
        return load_plant_params(located.data)
    except PlantParamsError as exc:
        out = []
        for line in str(exc).splitlines():
            key = line.split(": ", 1)[0]
            parts = () if key == "<root>" else key.split(".")
            at = located.line_of(tuple(int(p) if p.isdigit() else p for p in parts))
            out.append(f"{path}:{at}: {line}" if at is not None else f"{path}: {line}")
        raise PlantParamsError("\n".join(out)) from None

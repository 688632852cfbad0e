"""Declared controller parameters: gains, contact logic, models and ingredients.

Every gain and threshold is declared once with its unit, the seed paper's value
as default, bounds and a one-line reason (see ``hil_bench.core.declared``). Defaults
equal the paper's table; where the paper is silent the default is ours and the
``doc`` says why.

Interpretations of the paper that show up as parameters (docs/design.md §3):

- ``kfi_per_sample``: the paper's ``K_fi = 0.1 N·mm^-1·s^-1`` cannot be a
  continuous-time gain in 1/s: the integral would need tens of seconds to reach
  300 N·mm, while the paper's experiment settles within a fraction of a second.
  We read it as a gain per sample at the 1 kHz control rate
  (``I += K_fi·(T_d − T)`` each cycle, 100 1/s in continuous time).
- ``snrf_shape_s_per_rad`` stays in the paper's unit; the controller converts
  it to s/deg because all its velocities are in deg/s. Whether the paper's 10 is
  per radian or per degree is an interpretation: ``hil-bench compare`` runs both
  and checks the steep one for chatter against the noisy velocity estimate; on
  the hand-like plant 10 s/deg chatters (75 % of free-space cycles saturated by
  noise, 11 vs 0.9 N·mm RMS command change per cycle) without improving joint 1,
  so 10 s/rad is the default.
- ``us_neg_nmm`` keeps the paper's sign (−25 N·mm); only its magnitude is used,
  so that the friction compensation always pushes toward the reference.
- ``GravityModel`` is the controller's own ĝ(θ). It may differ from the plant's
  gravity on purpose (a scenario can give it an error). The switch and the
  torque loop use the *external* torque ``T_measured − ĝ(θ)``, because gravity
  alone loads the flexion sensor with more than the 30 N·mm threshold.
- ``Ingredients`` list what separates the paper's Controller 2 (hybrid) from
  Controller 1 (conventional). ``kind`` picks their defaults (all on for
  ``hybrid``, all off for ``conventional``); ingredients given explicitly win,
  so an ablation can add them one at a time.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import Discriminator, Field, Tag, ValidationError, model_validator

from hil_bench.core.declared import (
    MAX_RUN_S,
    MIN_DURATION_S,
    Declared,
    form_tag,
    param,
    section,
)

DoFName = Literal["abduction", "flexion"]


class ControllerParamsError(ValueError):
    """A controller parameter mapping is invalid; the message names each bad key path."""


class Gains(Declared):
    """Position and torque gains and the SNRF friction compensator (paper's table)."""

    kp_nmm_per_deg: float = param(
        150.0, unit="N·mm/deg", gt=0, le=5000, doc="PD proportional gain K_p (paper's table)"
    )
    kd_nmm_s_per_deg: float = param(
        5.0, unit="N·mm·s/deg", gt=0, le=200, doc="PD derivative gain K_d (paper's table)"
    )
    kfi_per_sample: float = param(
        0.1,
        unit="1 (per sample)",
        gt=0,
        le=1.0,
        doc="integral torque gain K_fi, per 1 kHz sample (paper's 0.1; docs/design.md §3 units)",
    )
    snrf_shape_s_per_rad: float = param(
        10.0,
        unit="s/rad",
        gt=0,
        le=1000,
        doc="SNRF tanh shape factor a: the paper's 10 read as s/rad (0.1745 s/deg). Read as "
        "10 s/deg (572.96 here) the velocity noise of a joint at rest saturates tanh in 75 % "
        "of free-space cycles and the commands chatter, for no joint 1 gain (compare's SNRF "
        "section)",
    )
    us_pos_nmm: float = param(
        25.0, unit="N·mm", ge=0, le=500, doc="joint-level max static friction u_s+ (paper)"
    )
    us_neg_nmm: float = param(
        -25.0,
        unit="N·mm",
        ge=-500,
        le=0,
        doc="joint-level max static friction u_s- (paper; only |u_s-| is used)",
    )
    epsilon_nmm: float = param(
        0.5, unit="N·mm", ge=0, le=50, doc="SNRF margin ε above static friction (paper)"
    )


class KeyedProblems(ValueError):
    """Problems that span keys, each with its key path below the model that raised them."""

    def __init__(self, problems: list[tuple[tuple[str | int, ...], str]]) -> None:
        super().__init__("; ".join(f"{'.'.join(map(str, k))}: {m}" for k, m in problems))
        self.problems = problems


#: The joint torque sensors' range: a desired torque beyond it could never be measured.
TORQUE_TARGET_LIMIT_NMM = 1500.0
_PROFILE_DURATION: Any = param(
    ..., unit="s", ge=MIN_DURATION_S, le=MAX_RUN_S, doc="length of the segment; a run's at most"
)
_OFFSET_NMM: Any = param(
    0.0,
    unit="N·mm",
    ge=-2 * TORQUE_TARGET_LIMIT_NMM,
    le=2 * TORQUE_TARGET_LIMIT_NMM,
    doc="added to target_nmm (target + offset ± amplitude is checked against ±1500 N·mm)",
)


class TorqueStep(Declared):
    """Hold ``target_nmm + offset_nmm`` for ``duration_s``."""

    offset_nmm: float = _OFFSET_NMM
    duration_s: float = _PROFILE_DURATION


class TorqueSine(Declared):
    """``target + offset + amplitude·sin(2π f τ)``, τ from the segment's start."""

    sine_amplitude_nmm: float = param(
        ..., unit="N·mm", ge=0, le=TORQUE_TARGET_LIMIT_NMM, doc="amplitude around the target"
    )
    sine_frequency_hz: float = param(..., unit="Hz", gt=0, le=100, doc="frequency")
    offset_nmm: float = _OFFSET_NMM
    duration_s: float = _PROFILE_DURATION


class TorqueChirp(Declared):
    """A linear chirp from ``chirp_from_hz`` to ``chirp_to_hz`` around ``target + offset``.

    The phase ``2π (f0 τ + (f1 - f0) τ² / 2 duration)`` starts at zero, so the desired torque
    leaves the target without a jump; a frequency response needs the band swept smoothly,
    which a row of sines does only at their own frequencies.
    """

    chirp_amplitude_nmm: float = param(
        ..., unit="N·mm", ge=0, le=TORQUE_TARGET_LIMIT_NMM, doc="amplitude around the target"
    )
    chirp_from_hz: float = param(..., unit="Hz", ge=0, le=100, doc="frequency at the start")
    chirp_to_hz: float = param(..., unit="Hz", ge=0, le=100, doc="frequency at the end")
    offset_nmm: float = _OFFSET_NMM
    duration_s: float = _PROFILE_DURATION


_TORQUE_FORMS = (
    ("sine", "sine_amplitude_nmm", TorqueSine),
    ("chirp", "chirp_amplitude_nmm", TorqueChirp),
    ("step", None, TorqueStep),
)


def _torque_segment_tag(value: Any) -> str | None:
    return form_tag(value, _TORQUE_FORMS)


TorqueSegment = Annotated[
    Annotated[TorqueStep, Tag("step")]
    | Annotated[TorqueSine, Tag("sine")]
    | Annotated[TorqueChirp, Tag("chirp")],
    Discriminator(_torque_segment_tag),
]
#: The union's tags, which an error location carries and a key path drops.
TORQUE_SEGMENT_TAGS = {"step", "sine", "chirp"}


class ContactParams(Declared):
    """Which DoF goes to torque control on contact, when it switches and when it lets go."""

    torque_dof: DoFName = param(
        "flexion",
        unit="",
        doc="DoF selected for torque control on contact (paper: flexion; abduction stays)",
    )
    threshold_nmm: float = param(
        30.0,
        unit="N·mm",
        gt=0,
        le=1000,
        doc="external-torque threshold T_thr that triggers the switch (paper's table)",
    )
    target_nmm: float = param(
        300.0,
        unit="N·mm",
        ge=-1500,
        le=1500,
        doc="desired external torque on torque_dof (paper's experiment: 300 N·mm)",
    )
    ramp_s: float = param(
        0.05,
        unit="s",
        ge=0,
        le=5,
        doc="T_d interpolation time from the torque at switching to the target (ours)",
    )
    release_threshold_nmm: float = param(
        10.0,
        unit="N·mm",
        ge=0,
        le=1000,
        doc="external torque below this counts as no contact; well under T_thr (hysteresis)",
    )
    release_cycles: int = param(
        20,
        unit="cycles",
        ge=1,
        le=100000,
        doc="consecutive cycles below release threshold that mean contact loss (20 ms)",
    )
    torque_source: Literal["sensor", "command"] = param(
        "sensor",
        unit="",
        doc="T_measured from the joint torque sensors, or from the last command (sensorless)",
    )
    then: list[TorqueSegment] = Field(
        default_factory=list,
        max_length=100,
        description="T_d after the ramp, segment by segment on top of target_nmm, then "
        "target_nmm again: {offset_nmm, duration_s}, {sine_amplitude_nmm, "
        "sine_frequency_hz, duration_s} or {chirp_amplitude_nmm, chirp_from_hz, "
        "chirp_to_hz, duration_s}, each with an optional offset_nmm (excitation in "
        "contact, e.g. for identify)",
        json_schema_extra={"unit": ""},
    )

    @model_validator(mode="after")
    def _release_below_threshold(self) -> ContactParams:
        if self.release_threshold_nmm >= self.threshold_nmm:
            raise ValueError(
                "release_threshold_nmm must be below threshold_nmm, or contact would chatter"
            )
        return self

    @model_validator(mode="after")
    def _profile_within_sensor_range(self) -> ContactParams:
        """Each segment's extreme desired torque inside the sensors' range (sign of the target)."""
        problems: list[tuple[tuple[str | int, ...], str]] = []
        for i, seg in enumerate(self.then):
            amplitude = 0.0 if isinstance(seg, TorqueStep) else _amplitude_nmm(seg)
            centre = self.target_nmm + seg.offset_nmm
            peak = max(abs(centre + amplitude), abs(centre - amplitude))
            if peak > TORQUE_TARGET_LIMIT_NMM:
                key = "offset_nmm" if amplitude == 0.0 else _amplitude_key(seg)
                problems.append(
                    (
                        ("then", i, key),
                        f"target_nmm + offset_nmm ± amplitude reaches {peak:g} N·mm, "
                        f"outside ±{TORQUE_TARGET_LIMIT_NMM:g} N·mm",
                    )
                )
            elif self.target_nmm and (
                math.copysign(1.0, self.target_nmm) * centre - amplitude
                < self.release_threshold_nmm
            ):
                problems.append(
                    (
                        ("then", i, _amplitude_key(seg)),
                        f"the desired torque reaches {centre - amplitude:g} .. "
                        f"{centre + amplitude:g} N·mm, below release_threshold_nmm "
                        f"({self.release_threshold_nmm:g}) on the target's side: the "
                        "controller would let go of the contact",
                    )
                )
        if problems:
            raise KeyedProblems(problems)
        return self


def _amplitude_nmm(seg: TorqueSine | TorqueChirp) -> float:
    return seg.sine_amplitude_nmm if isinstance(seg, TorqueSine) else seg.chirp_amplitude_nmm


def _amplitude_key(seg: TorqueStep | TorqueSine | TorqueChirp) -> str:
    if isinstance(seg, TorqueSine):
        return "sine_amplitude_nmm"
    if isinstance(seg, TorqueChirp):
        return "chirp_amplitude_nmm"
    return "offset_nmm"


class GravityModel(Declared):
    """The controller's gravity model ĝ on flexion: amplitude·cos(θ2 + orientation)."""

    amplitude_nmm: float = param(
        40.0,
        unit="N·mm",
        ge=0,
        le=500,
        doc="finger ≈90 g at ≈50 mm: ≈45 N·mm; 40 N·mm identified (docs/design.md §4)",
    )
    orientation_deg: float = param(
        0.0, unit="deg", ge=-180, le=180, doc="hand orientation offset added to θ2"
    )


class VelocityFilter(Declared):
    """Backward difference of the joint angle, then a first-order low-pass.

    100 Hz sits an order of magnitude above the PD loop's ≈8 Hz natural frequency
    (sqrt(K_p/J) with J ≈ 0.056 N·mm·s²/deg), so its phase lag there is ≈5°,
    while it still averages the 0.5 deg/s steps a 0.0005° joint quantum makes in a
    1 ms backward difference.
    """

    cutoff_hz: float = param(
        100.0,
        unit="Hz",
        gt=0,
        le=1000,
        doc="low-pass cutoff on the differentiated angle; ≫ 8 Hz PD bandwidth (ours)",
    )


class Ingredients(Declared):
    """The five ingredients that separate Controller 2 (all on) from Controller 1 (all off)."""

    friction_compensation: bool = param(True, unit="", doc="SNRF term u_comp in position control")
    torque_interpolation: bool = param(
        True, unit="", doc="ramp T_d from the torque at switching to the target, not a step"
    )
    handover: bool = param(
        True, unit="", doc="u_thr = position output at switching (bumpless), else 0"
    )
    selection: bool = param(
        True, unit="", doc="per-DoF selection S, else the whole joint goes to torque control"
    )
    per_actuator_mapping: bool = param(
        True,
        unit="",
        doc="friction compensation and torque gains per actuator, else averaged signals",
    )


class ActuatorModel(Declared):
    """What the controller knows about each actuator (identified on the bench).

    Static friction is the actuator's own, on its output side; reflected to a
    flexion-only motion the two add up to 12 + 14.5 = 26.5 N·mm, close to the
    paper's joint-level ±25 N·mm. The torque gain is delivered/commanded torque.
    """

    actuator1_us_pos_nmm: float = param(
        12.0, unit="N·mm", ge=0, le=500, doc="actuator 1 static friction, + direction"
    )
    actuator1_us_neg_nmm: float = param(
        -12.0, unit="N·mm", ge=-500, le=0, doc="actuator 1 static friction, − direction"
    )
    actuator2_us_pos_nmm: float = param(
        14.5, unit="N·mm", ge=0, le=500, doc="actuator 2 static friction, + direction"
    )
    actuator2_us_neg_nmm: float = param(
        -14.5, unit="N·mm", ge=-500, le=0, doc="actuator 2 static friction, − direction"
    )
    actuator1_torque_gain: float = param(
        1.0, unit="1", ge=0.5, le=1.5, doc="actuator 1 delivered/commanded torque"
    )
    actuator2_torque_gain: float = param(
        0.96, unit="1", ge=0.5, le=1.5, doc="actuator 2 delivers ≈4 % less (bench calibration)"
    )
    saturation_nmm: float = param(
        750.0, unit="N·mm", gt=0, le=5000, doc="per-actuator command limit (current limit)"
    )


class ControllerParams(Declared):
    """Everything a controller step needs; ``kind`` sets the ingredients' defaults."""

    kind: Literal["hybrid", "conventional"] = param(
        "hybrid", unit="", doc="hybrid = paper's Controller 2, conventional = Controller 1"
    )
    gains: Gains = section(doc="gains")
    contact: ContactParams = section(doc="switching and contact loss")
    gravity_model: GravityModel = section(doc="controller's ĝ(θ)")
    velocity_filter: VelocityFilter = section(doc="velocity estimate")
    ingredients: Ingredients = section(doc="Controller 1 vs 2")
    actuators: ActuatorModel = section(doc="per-actuator model")
    integrator_clamp_nmm: float = param(
        600.0,
        unit="N·mm",
        gt=0,
        le=5000,
        doc="anti-windup: |K_fi·Σ| limit; 2× the target, under the 750 N·mm saturation",
    )

    @model_validator(mode="before")
    @classmethod
    def _ingredients_follow_kind(cls, data: Any) -> Any:
        """Fill the ingredients not given explicitly from ``kind`` (conventional: all off)."""
        if not isinstance(data, dict):
            return data
        kind = data.get("kind", "hybrid")
        if kind not in ("hybrid", "conventional"):
            return data  # let the field validation report it with its path
        default = kind == "hybrid"
        given = data.get("ingredients")
        if isinstance(given, Ingredients):
            return data
        if given is None:
            given = {}
        if not isinstance(given, dict):
            return data
        filled = {name: default for name in Ingredients.model_fields}
        filled.update(given)
        return {**data, "ingredients": filled}


def _key_path(loc: tuple[int | str, ...]) -> str:
    return ".".join(str(part) for part in loc if part not in TORQUE_SEGMENT_TAGS) or "<root>"


def load_controller_params(mapping: dict[str, Any] | None) -> ControllerParams:
    """Build ControllerParams from a scenario's ``controller:`` mapping (None → defaults).

    Raises ControllerParamsError whose message lists every bad key as a dotted
    path under ``controller`` (e.g. ``controller.gains.kp_nmm_per_deg``).
    """
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        raise ControllerParamsError(f"controller: expected a mapping, got {type(mapping).__name__}")
    try:
        return ControllerParams.model_validate(mapping)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            loc = ("controller", *err["loc"])
            problem = err.get("ctx", {}).get("error")
            if isinstance(problem, KeyedProblems):
                lines += [f"{_key_path((*loc, *k))}: {m}" for k, m in problem.problems]
            else:
                lines.append(f"{_key_path(loc)}: {err['msg']}")
        raise ControllerParamsError(
            "invalid controller parameters:\n  " + "\n  ".join(lines)
        ) from exc

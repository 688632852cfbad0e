"""Torque control: the paper's modified pure-integral law, with our readings of it.

    u_f = K_fi · Σ (T_d − T) + u_thr

- **K_fi per sample.** The integral is a sum over control cycles,
  ``I += K_fi · (T_d − T)`` once per cycle; ``K_fi = 0.1`` at 1 kHz is 100 1/s
  in continuous time. Read as 0.1 1/s it would take tens of seconds to reach
  300 N·mm, which contradicts the paper's experiment (docs/design.md §3). The
  controller stores ``I`` already multiplied by ``K_fi``, in N·mm.
- **External torque.** ``T = T_measured − ĝ(θ)``: gravity alone loads the
  flexion sensor with up to ≈45 N·mm, more than the 30 N·mm threshold, so the
  loop regulates (and the switch watches) the torque the finger exerts on the
  environment, not the raw sensor reading.
- **Hand-over.** ``u_thr`` is the position controller's output on that DoF in
  the switching cycle, held constant afterwards; the integral starts at zero,
  so the command does not jump (bumpless). Without hand-over ``u_thr = 0``.
- **T_d interpolation.** ``T_d`` ramps linearly from the external torque
  measured at switching to the target over ``ramp_s``; the integrator then
  never sees the full 270 N·mm error at once, which is how the paper prevents
  windup. Without it ``T_d`` is a step to the target. In the switching cycle
  itself ``T_d = T``, so with interpolation the first integral step is zero.
- **Profile** (ours, ``contact.then``): after the ramp, ``T_d`` follows declared
  segments on top of the target (steps, sines, chirps), then the target again;
  a time-varying target is what excites the contact's dynamics (its damping)
  while the loop holds the contact. With interpolation off the profile still
  starts ``ramp_s`` after the switch.
- **Anti-windup** beyond the paper: ``|I| ≤ integrator_clamp_nmm`` always, and
  an integral step is dropped when it would push further into the saturation
  of an actuator that was saturated in the previous cycle (conditional
  integration through the ``A^-T`` map, see ``blocked_by_saturation``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: One profile segment flattened for the hot path: (start_s, end_s, offset_nmm, amplitude_nmm,
#: from_hz, sweep_hz_per_s), times from the profile's start; a sine has no sweep, a step no
#: amplitude.
FlatSegment = tuple[float, float, float, float, float, float]


def desired_torque(
    t_s: float,
    switch_t_s: float,
    start_nmm: float,
    target_nmm: float,
    ramp_s: float,
    interpolate: bool,
) -> float:
    """T_d at time ``t_s``: linear ramp from ``start_nmm`` to the target, or a step."""
    if not interpolate or ramp_s <= 0.0:
        return target_nmm
    frac = (t_s - switch_t_s) / ramp_s
    if frac >= 1.0:
        return target_nmm
    if frac <= 0.0:
        return start_nmm
    return start_nmm + (target_nmm - start_nmm) * frac


def profile_offset(tau_s: float, segments: Sequence[FlatSegment]) -> float:
    """The profile's addition to the target at ``tau_s`` after its start (0 outside it)."""
    if tau_s < 0.0:
        return 0.0
    for start_s, end_s, offset, amplitude, from_hz, sweep in segments:
        if tau_s < end_s:
            if tau_s < start_s:
                return 0.0
            tau = tau_s - start_s
            phase = 2.0 * math.pi * tau * (from_hz + 0.5 * sweep * tau)
            return offset + amplitude * math.sin(phase)
    return 0.0


def blocked_by_saturation(
    step_nmm: float, coef_a1: float, coef_a2: float, sat_sign_a1: int, sat_sign_a2: int
) -> bool:
    """True if an integral step would push a saturated actuator further into its limit.

    ``coef_aX`` is how much one N·mm on this DoF adds to actuator X's command
    (the DoF's column of ``A^-T``); ``sat_sign_aX`` is −1/0/+1 for that actuator's
    saturation in the previous cycle.
    """
    return (sat_sign_a1 * coef_a1 * step_nmm > 0.0) or (sat_sign_a2 * coef_a2 * step_nmm > 0.0)


def integrate(integral_nmm: float, step_nmm: float, clamp_nmm: float) -> float:
    """Add one integral step ``K_fi·(T_d − T)`` and clamp to ±``clamp_nmm``."""
    value = integral_nmm + step_nmm
    if value > clamp_nmm:
        return clamp_nmm
    if value < -clamp_nmm:
        return -clamp_nmm
    return value

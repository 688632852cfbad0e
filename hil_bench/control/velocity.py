"""Velocity estimate from sampled joint angles, as the finger's DSP does it.

The bench measures only positions (actuator encoders, 0.001° quantum, mapped to
joint space). The controller differentiates them itself: a backward difference
``(θ_k − θ_{k−1}) / dt`` followed by a first-order low-pass

    v_k = v_{k−1} + α · (raw_k − v_{k−1}),   α = 1 − exp(−2π f_c dt),

the exact discretisation of a first-order pole at ``f_c`` (so the filter keeps
its cutoff if the period changes). The default ``f_c = 100 Hz`` is an order of
magnitude above the PD loop's ≈8 Hz natural frequency, so the phase lag it adds
there is ≈5°, while it averages the 0.5 deg/s steps that a 0.0005° joint
quantum makes in a 1 ms difference (see ``params.VelocityFilter``).
"""

from __future__ import annotations

import math


def filter_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Smoothing factor of the first-order low-pass for one period ``dt_s``."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


def update(
    prev_deg: float, new_deg: float, prev_vel_deg_s: float, dt_s: float, alpha: float
) -> float:
    """One filter step: backward difference, then low-pass toward it."""
    raw = (new_deg - prev_deg) / dt_s
    return prev_vel_deg_s + alpha * (raw - prev_vel_deg_s)

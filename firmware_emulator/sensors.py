"""Sensor models: actuator-side encoders and link-side joint torque sensors.

``sample`` is pure: the noise comes in as an argument, so the same plant state
and noise give the same reading. ``NoiseSource`` is the plant's only
randomness: a seeded numpy Generator whose normals are drawn in blocks (a numpy
call per sample would cost more than the whole sensor model) and handed out as
Python floats. The same seed gives the same stream, which is what makes a
lock-step run bit-for-bit repeatable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_emulator.params import SensorParams
from firmware_emulator.plant import PlantState
from hil_bench.core.frozen import quick_init

Pair = tuple[float, float]


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class SensorSample:
    """One set of sensor readings, as the DSP would put them on the bus."""

    #: Actuator-side encoders (theta_actuator = A theta_joint), nearest encoder count.
    actuator_deg: Pair
    #: Link torque + offset + noise, nearest LSB, clamped at ±torque_range_nmm.
    joint_torque_nmm: Pair
    #: Whether each torque reading hit full scale (the value is then the clamp).
    saturated: tuple[bool, bool]


@quick_init  # built every cycle (hil_bench.core.frozen)
@dataclass(frozen=True, slots=True)
class ChainState:
    """State of the torque-sensor chain: the low-pass output, None before the first sample."""

    filtered_nmm: Pair | None = None
    #: The slow noise part in units of its σ (unit variance), None before the first sample.
    slow_unit: Pair | None = None


def lowpass_alpha(cutoff_hz: float, period_s: float) -> float:
    """Discrete first-order low-pass gain ``1 - exp(-2π f_c T)``; 1 (a pass-through) at 0 Hz."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period_s)


def output_noise_sigma_nmm(params: SensorParams, period_s: float) -> float:
    """Standard deviation of the chain's noise as the host sees it (after the low-pass).

    White noise of variance σ² through ``y += alpha (x - y)`` has variance
    ``σ² alpha / (2 - alpha)``. With the slow part on, the raw noise is
    ``σ_w u + σ_s m`` (``m`` the unit Gauss-Markov process driven by the same ``u``);
    its impulse response through the low-pass is ``A_a a^k + A_r r^k`` (``a = 1 - alpha``,
    ``r`` the slow pole), whose squares sum in closed form.
    """
    alpha = lowpass_alpha(params.torque_cutoff_hz, period_s)
    white = params.torque_noise_sigma_nmm
    slow = params.torque_noise_slow_sigma_nmm if white > 0.0 else 0.0
    if slow <= 0.0:
        return white * math.sqrt(alpha / (2.0 - alpha))
    a = 1.0 - alpha
    r = 1.0 - lowpass_alpha(params.torque_noise_corner_hz, period_s)
    c = math.sqrt(1.0 - r * r)
    if abs(a - r) < 1e-9:  # double pole: h_k = alpha (white + slow c (k + 1)) a^k
        q = a * a
        var = (
            alpha
            * alpha
            * (
                white * white / (1.0 - q)
                + 2.0 * white * slow * c / (1.0 - q) ** 2
                + slow * slow * c * c * (1.0 + q) / (1.0 - q) ** 3
            )
        )
        return math.sqrt(var)
    amp_a = alpha * (white + slow * c * a / (a - r))
    amp_r = -alpha * slow * c * r / (a - r)
    var = (
        amp_a * amp_a / (1.0 - a * a)
        + 2.0 * amp_a * amp_r / (1.0 - a * r)
        + amp_r * amp_r / (1.0 - r * r)
    )
    return math.sqrt(var)


def read(
    state: PlantState,
    noise_nmm: Pair,
    params: SensorParams,
    chain: ChainState,
    period_s: float,
) -> tuple[SensorSample, ChainState]:
    """One sample through the whole torque chain: ``sample`` plus crosstalk, low-pass, drift.

    The raw reading (link torque + white noise; the abduction channel also reads
    ``torque_crosstalk`` times the flexion torque) is low-passed,
    ``y += alpha (raw - y)`` with ``alpha = lowpass_alpha(torque_cutoff_hz, period_s)``
    (the strain-gauge amplifier's and the DSP's filter: the noise the host sees is
    coloured, as on the hand), then the offset ``offset + drift · t`` is added and the
    value digitised. With the cutoff, the drifts and the crosstalk 0 this is exactly ``sample``.

    The slow noise part (``torque_noise_slow_sigma_nmm`` > 0) is a unit first-order
    Gauss-Markov process, ``m_k = r m_{k-1} + sqrt(1 - r²) u_k``,
    with ``r = 1 - lowpass_alpha(torque_noise_corner_hz)`` and ``u = noise / σ_w`` the
    white floor's own draws: no second random stream, so a seed's stream is unchanged.
    """
    xt = params.torque_crosstalk
    slow_sigma = params.torque_noise_slow_sigma_nmm
    white_sigma = params.torque_noise_sigma_nmm
    slow_on = slow_sigma > 0.0 and white_sigma > 0.0
    if params.torque_cutoff_hz <= 0.0 and not (
        params.torque_drift1_nmm_per_s or params.torque_drift2_nmm_per_s or xt or slow_on
    ):
        return sample(state, noise_nmm, params), chain
    l1, l2 = state.link_torque_nmm
    n1, n2 = noise_nmm
    slow = chain.slow_unit
    if slow_on:
        u1, u2 = n1 / white_sigma, n2 / white_sigma
        if slow is None:
            m1, m2 = u1, u2
        else:
            rho = 1.0 - lowpass_alpha(params.torque_noise_corner_hz, period_s)
            c = math.sqrt(1.0 - rho * rho)
            m1 = rho * slow[0] + c * u1
            m2 = rho * slow[1] + c * u2
        slow = (m1, m2)
        n1 += slow_sigma * m1
        n2 += slow_sigma * m2
    raw1 = l1 + xt * l2 + n1
    raw2 = l2 + n2
    prev = chain.filtered_nmm
    if prev is None:
        y1, y2 = raw1, raw2
    else:
        alpha = lowpass_alpha(params.torque_cutoff_hz, period_s)
        y1 = prev[0] + alpha * (raw1 - prev[0])
        y2 = prev[1] + alpha * (raw2 - prev[1])
    t = state.t_s
    drift = (params.torque_drift1_nmm_per_s * t, params.torque_drift2_nmm_per_s * t)
    out = _digitise(state, (y1, y2), drift, params)
    return out, ChainState((y1, y2), slow)


def sample(state: PlantState, noise_nmm: Pair, params: SensorParams) -> SensorSample:
    """Read the sensors for ``state`` with additive torque noise ``noise_nmm`` (already scaled)."""
    return _digitise(state, state.link_torque_nmm, noise_nmm, params)


def _digitise(state: PlantState, torque: Pair, extra: Pair, params: SensorParams) -> SensorSample:
    """Encoders from the motor side; ``torque + offset + extra`` to the nearest LSB, clamped."""
    res = params.encoder_resolution_deg
    lsb = params.torque_lsb_nmm
    rng = params.torque_range_nmm
    floor = math.floor
    a1, a2 = state.actuator_deg  # motor side (A @ joint_deg when the transmission is rigid)
    e1 = floor(a1 / res + 0.5) * res
    e2 = floor(a2 / res + 0.5) * res
    l1, l2 = torque
    n1, n2 = extra
    t1 = floor((l1 + params.torque_offset1_nmm + n1) / lsb + 0.5) * lsb
    t2 = floor((l2 + params.torque_offset2_nmm + n2) / lsb + 0.5) * lsb
    sat1 = t1 >= rng or t1 <= -rng
    sat2 = t2 >= rng or t2 <= -rng
    if sat1:
        t1 = rng if t1 > 0.0 else -rng
    if sat2:
        t2 = rng if t2 > 0.0 else -rng
    return SensorSample(actuator_deg=(e1, e2), joint_torque_nmm=(t1, t2), saturated=(sat1, sat2))


class NoiseSource:
    """Seeded white Gaussian noise for the two torque sensors, drawn in blocks for speed."""

    __slots__ = ("_block", "_buf", "_i", "_rng")

    def __init__(self, seed: int, block: int = 4096) -> None:
        if block < 2 or block % 2:
            raise ValueError(f"block must be an even number >= 2, got {block}")
        self._rng = np.random.default_rng(seed)
        self._block = block
        self._buf: list[float] = []
        self._i = 0

    def next_pair(self, sigma_nmm: float) -> Pair:
        """Two independent N(0, sigma²) draws (the stream does not depend on sigma)."""
        i = self._i
        if i >= len(self._buf):
            self._buf = self._rng.standard_normal(self._block).tolist()
            i = 0
        buf = self._buf
        self._i = i + 2
        return (sigma_nmm * buf[i], sigma_nmm * buf[i + 1])

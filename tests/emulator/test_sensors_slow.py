"""The torque chain's slow (Gauss-Markov) noise part: recursion, host-side σ, peak factor.

The references here are independent of ``sensors``: scipy's ``lfilter`` for the two
first-order recursions, and the sum of squares of the filter's impulse response for σ.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from firmware_emulator.params import PlantParams, SensorParams
from firmware_emulator.plant import initial_state
from firmware_emulator.sensors import (
    ChainState,
    NoiseSource,
    lowpass_alpha,
    output_noise_sigma_nmm,
    read,
)

PERIOD_S = 1e-3
LINK_NMM = (12.0, -40.0)
STATE = dataclasses.replace(initial_state(PlantParams(), (0.0, 10.0)), link_torque_nmm=LINK_NMM)


def _params(**kw: float) -> SensorParams:
    """No offsets, a negligible LSB and no clamp in reach: the reading is the chain's value."""
    base = {"torque_offset1_nmm": 0.0, "torque_offset2_nmm": 0.0, "torque_lsb_nmm": 1e-9}
    return SensorParams(**{**base, **kw})


def _readings(params: SensorParams, n: int, seed: int = 7) -> np.ndarray:
    noise, chain = NoiseSource(seed), ChainState()
    out = np.empty((n, 2))
    for k in range(n):
        s, chain = read(
            STATE, noise.next_pair(params.torque_noise_sigma_nmm), params, chain, PERIOD_S
        )
        out[k] = s.joint_torque_nmm
    return out


def _first_order(x: np.ndarray, gain: float, pole: float, first: float) -> np.ndarray:
    """``y_k = pole y_{k-1} + gain x_k`` with ``y_0 = first`` (scipy's lfilter)."""
    return lfilter([gain], [1.0, -pole], x, zi=[first - gain * x[0]])[0]


def test_slow_part_is_off_by_default() -> None:
    assert SensorParams().torque_noise_slow_sigma_nmm == 0.0


@pytest.mark.parametrize("cutoff_hz", [50.0, 0.0])
def test_chain_is_white_plus_gauss_markov_through_the_lowpass(cutoff_hz: float) -> None:
    white, slow, corner = 8.0, 3.0, 2.0
    p = _params(
        torque_noise_sigma_nmm=white,
        torque_noise_slow_sigma_nmm=slow,
        torque_noise_corner_hz=corner,
        torque_cutoff_hz=cutoff_hz,
    )
    n = 3000
    got = _readings(p, n)
    src = NoiseSource(7)
    u = np.array([src.next_pair(1.0) for _ in range(n)])
    r = 1.0 - lowpass_alpha(corner, PERIOD_S)
    alpha = lowpass_alpha(cutoff_hz, PERIOD_S)
    for ch in (0, 1):
        m = _first_order(u[:, ch], math.sqrt(1.0 - r * r), r, u[0, ch])
        raw = LINK_NMM[ch] + white * u[:, ch] + slow * m
        want = _first_order(raw, alpha, 1.0 - alpha, raw[0])
        np.testing.assert_allclose(got[:, ch], want, atol=1e-6)


def test_slow_part_needs_the_white_floor_it_is_shaped_from() -> None:
    quiet = _readings(_params(torque_noise_sigma_nmm=0.0, torque_noise_slow_sigma_nmm=5.0), 50)
    assert np.all(quiet == quiet[0])


@pytest.mark.parametrize(
    ("white", "slow", "corner_hz", "cutoff_hz"),
    [
        (11.0, 0.0, 3.0, 50.0),
        (8.0, 2.3, 3.0, 50.0),
        (6.0, 3.0, 0.5, 50.0),
        (8.0, 3.0, 10.0, 0.0),
        (8.0, 3.0, 50.0, 50.0),  # the double pole: corner = cutoff
    ],
)
def test_host_side_sigma_is_the_impulse_responses_energy(
    white: float, slow: float, corner_hz: float, cutoff_hz: float
) -> None:
    p = _params(
        torque_noise_sigma_nmm=white,
        torque_noise_slow_sigma_nmm=slow,
        torque_noise_corner_hz=corner_hz,
        torque_cutoff_hz=cutoff_hz,
    )
    r = 1.0 - lowpass_alpha(corner_hz, PERIOD_S)
    alpha = lowpass_alpha(cutoff_hz, PERIOD_S)
    impulse = np.zeros(200_000)
    impulse[0] = 1.0
    m = lfilter([math.sqrt(1.0 - r * r)], [1.0, -r], impulse)
    h = lfilter([alpha], [1.0, -(1.0 - alpha)], white * impulse + slow * m)
    assert output_noise_sigma_nmm(p, PERIOD_S) == pytest.approx(math.sqrt(np.sum(h * h)), rel=1e-9)


def test_host_side_sigma_matches_the_readings() -> None:
    p = _params(torque_noise_sigma_nmm=8.0, torque_noise_slow_sigma_nmm=2.3)
    x = _readings(p, 60_000)[1000:] - np.array(LINK_NMM)
    assert np.std(x, axis=0) == pytest.approx([output_noise_sigma_nmm(p, PERIOD_S)] * 2, rel=0.05)


def test_slow_part_lowers_the_peak_factor_of_the_open_chain() -> None:
    """The premise that was tested: at the same host-side σ, slow noise peaks lower.

    Over the paper's 1.37 s error window, white noise through the 50 Hz low-pass peaks
    at ≈3.5 σ; a slow-dominated noise has fewer independent samples per window. (In
    the closed torque loop the slow part raised the joint 2 maxima instead; README.)
    """
    win = 1370

    def peak_factor(p: SensorParams) -> float:
        x = _readings(p, 40 * win)[:, 1] - LINK_NMM[1]
        sigma = output_noise_sigma_nmm(p, PERIOD_S)
        return float(np.mean(np.max(np.abs(x.reshape(40, win)), axis=1)) / sigma)

    white = peak_factor(_params())
    slow = peak_factor(
        _params(
            torque_noise_sigma_nmm=3.0, torque_noise_slow_sigma_nmm=4.0, torque_noise_corner_hz=1.0
        )
    )
    # Bounds from the model, not from a run: the 50 Hz low-pass correlates ≈3 samples at
    # 1 kHz, so a window holds ≈450 independent ones, whose largest |z| is about
    # sqrt(2 ln 900) ≈ 3.7 less its known downward correction (≈3.3-3.5). A 1 Hz corner
    # carrying most of the power leaves a few independent values per window: far lower.
    assert white > 3.2
    assert slow < white - 0.5

"""The steady-sliding window check behind the friction-velocity curve (``steady_velocity``)."""

from __future__ import annotations

import numpy as np

from hil_bench.experiments.identify import STEADY_CYCLES, STEADY_PARTS, steady_velocity

DT = 1e-3


def _window(part_speeds_deg_s: list[float]) -> np.ndarray:
    """An encoder window sliding at one speed per part (``STEADY_PARTS`` equal parts)."""
    q = STEADY_CYCLES // STEADY_PARTS
    v = np.repeat(part_speeds_deg_s, q)
    return np.concatenate([[0.0], np.cumsum(v[:-1]) * DT])


def test_a_window_at_one_speed_is_steady() -> None:
    w = steady_velocity(_window([1.0] * STEADY_PARTS), DT)
    assert w is not None and abs(w - 1.0) < 1e-9


def test_a_window_whose_last_part_speeds_up_is_not_steady() -> None:
    """Each of the parts is checked, the last one too: a window whose first parts slide at
    1 deg/s and whose last part at 1.5 deg/s has a mean (1.13 deg/s) within 20 % of the first
    parts, but its last part is 33 % above it."""
    th = _window([1.0] * (STEADY_PARTS - 1) + [1.5])
    assert steady_velocity(th, DT) is None


def test_a_window_whose_first_part_sticks_is_not_steady() -> None:
    th = _window([0.0] + [1.0] * (STEADY_PARTS - 1))
    assert steady_velocity(th, DT) is None

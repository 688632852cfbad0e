"""Controller 1's joint-1 loop in contact is stable on the hand-like plant (its error does not
grow with run length), and the fixed contact window that reports it (issue 11)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from firmware_emulator.params import FIRST_PLANT
from hil_bench.checks.tracking import CONTACT_WINDOW_S
from hil_bench.experiments.sweep import read_scenario_text
from hil_bench.run.runner import RunOptions, RunResult, run_scenario
from hil_bench.scenario.schema import load_scenario_text

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "glass_plate_contact.yaml"
LONG_S = 6.0


def _flat(prefix: str, d: dict[str, Any]) -> list[str]:
    out: list[str] = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += _flat(f"{prefix}{k}.", v)
        else:
            out.append(f"{prefix}{k}={str(v).lower() if isinstance(v, bool) else v}")
    return out


def _run(*overrides: str) -> RunResult:
    text = read_scenario_text(PAPER)
    ov = ("controller.kind=conventional", f"duration_s={LONG_S}", *overrides)
    sc = load_scenario_text(text, str(PAPER), ov)
    return run_scenario(sc, RunOptions(recording=False, handle_sigint=False))


def _window_rmse(result: RunResult, start_after_switch_s: float) -> float:
    buf = result.trace
    t = buf.column("t_s")
    modes = buf.column("mode2")
    switch_t = float(t[np.argmax(modes > 0.5)])
    sel = (t >= switch_t + start_after_switch_s) & (t < switch_t + start_after_switch_s + 1.0)
    err = (buf.column("ref_pos1_deg") - buf.column("pos1_deg"))[sel]
    return math.sqrt(float(np.mean(err * err)))


@pytest.fixture(scope="module")
def hand_like() -> RunResult:
    return _run()


@pytest.fixture(scope="module")
def hand_like_short() -> RunResult:
    """Long enough for the window (it ends 1.3 s after the switch, at about 1.3 s)."""
    return _run("duration_s=3")


@pytest.mark.slow
def test_controller1_joint1_error_does_not_grow_in_contact(hand_like: RunResult) -> None:
    early = _window_rmse(hand_like, 0.3)
    late = _window_rmse(hand_like, 3.3)
    assert 0.0 < late <= 1.5 * early + 0.01, (early, late)


@pytest.mark.slow
def test_the_first_plant_fails_that_check(hand_like: RunResult) -> None:
    """On the first plant (no damping behind the stick spring) C1's joint-1 loop is linearly
    unstable and creeps: the same check sees the error grow, so it can fail."""
    first = _run(*_flat("plant.", FIRST_PLANT))
    early = _window_rmse(first, 0.3)
    late = _window_rmse(first, 3.3)
    assert late > 1.5 * early + 0.01, (early, late)


def test_contact_window_metrics_are_the_fixed_window(hand_like_short: RunResult) -> None:
    m = hand_like_short.report.metrics
    assert CONTACT_WINDOW_S == 1.0
    assert m["joint1_position_rmse_contact_deg"] == pytest.approx(
        _window_rmse(hand_like_short, 0.3), rel=1e-3
    )
    assert m["joint1_position_mae_contact_deg"] >= m["joint1_position_rmse_contact_deg"]

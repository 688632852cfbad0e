"""Controller 1's abduction hunting on the pad reaches the joint 2 torque: the coupling the
pad damping default rests on (firmware_emulator.params, plate.tangential_damping)."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil_bench.experiments.sweep import read_scenario_text
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario_text

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "glass_plate_contact.yaml"
KEY = "joint2_torque_rmse_nmm"
#: One seed's figure moves by ≈0.6 N·mm with the noise draw; three average most of that out.
SEEDS = (1, 2, 3)


def _j2_rmse(*overrides: str) -> float:
    """Joint 2 torque RMSE, mean over ``SEEDS``."""
    text = read_scenario_text(PAPER)
    total = 0.0
    for seed in SEEDS:
        sc = load_scenario_text(text, str(PAPER), (f"seed={seed}", *overrides))
        result = run_scenario(sc, RunOptions(recording=False, handle_sigint=False))
        value = result.report.metrics[KEY]
        assert value is not None
        total += float(value)
    return total / len(SEEDS)


@pytest.fixture(scope="module")
def light_pad() -> str:
    return "plant.plate.tangential_damping_nmm_s_per_deg=1"


@pytest.mark.slow
def test_a_lightly_damped_pad_raises_controller1_joint2_error(light_pad: str) -> None:
    """Less pad damping lets the zero-torque abduction loop hunt more, and the flexion torque
    error grows with it (through the per-actuator friction of the differential)."""
    light = _j2_rmse("controller.kind=conventional", light_pad)
    stiff = _j2_rmse(
        "controller.kind=conventional", "plant.plate.tangential_damping_nmm_s_per_deg=5"
    )
    assert light > stiff, (light, stiff)


@pytest.mark.slow
def test_holding_abduction_in_position_removes_that_part(light_pad: str) -> None:
    """Controller 1 with only the selection matrix added (abduction stays in position control,
    so it does not hunt) has the smaller joint 2 error on the same pad."""
    c1 = _j2_rmse("controller.kind=conventional", light_pad)
    held = _j2_rmse(
        "controller.kind=conventional", "controller.ingredients.selection=true", light_pad
    )
    assert held < c1, (held, c1)


@pytest.mark.slow
def test_unequal_load_friction_of_the_actuators_calms_controller2_flexion_loop() -> None:
    """With equal load-dependent friction a flexion stick-slip breaks both actuators away at
    once and Controller 2's torque loop hunts; with the defaults' unequal coefficients (the
    actuators differ on purpose) they break away one at a time and its joint 2 error is smaller
    (firmware_emulator.params, actuator2.load_friction_coeff)."""
    unequal = _j2_rmse("controller.kind=hybrid")
    equal = _j2_rmse("controller.kind=hybrid", "plant.actuator2.load_friction_coeff=0.2")
    assert unequal < equal, (unequal, equal)


@pytest.mark.slow
def test_the_dsp_delay_raises_controller1_joint2_error() -> None:
    """Controller 1's two integral loops (flexion and zero-torque abduction) hunt more with
    the defaults' 2 cycles of DSP delay than with 1 (sensors.delay_cycles)."""
    two = _j2_rmse("controller.kind=conventional")
    one = _j2_rmse("controller.kind=conventional", "plant.sensors.delay_cycles=1")
    assert two > one, (two, one)

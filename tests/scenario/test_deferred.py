"""Declared models build their validators on first use (``Declared``'s ``defer_build``).

A run's start-up imports every declared model; building each one at import cost ≈30 ms.
These tests guard the two ways that saving could quietly go, and what it must not change:
the defaults and the error messages, which a fresh process now meets with validators built
at that first validation.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest
from pydantic import BaseModel

from firmware_emulator.params import PlantParams
from hil_bench.control.params import ControllerParams
from hil_bench.core.declared import Declared
from hil_bench.scenario.schema import Scenario, ScenarioError, load_scenario_text

BUILT_AT_IMPORT = """
import json
import hil_bench.cli.run, hil_bench.run.runner
from hil_bench.core.declared import Declared

def subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from subclasses(sub)

models = sorted({m.__name__ for m in subclasses(Declared)})
built = sorted({m.__name__ for m in subclasses(Declared) if m.__pydantic_complete__})
print(json.dumps([models, built]))
"""

BAD = """\
name: bad
duration_s: 1.0
controller:
  gains:
    kp_nmm_per_deg: -3
  kind: fuzzy
plant:
  actuator1: {static_friction_nmm: .nan, bogus: 1}
faults:
  - {target: bus, kind: drop, at_s: 0.1}
  - {target: sensor, kind: encoder_glitch, at_s: 5.0, joint: abduction}
expect:
  switch: {time_s: [0.9, 0.1]}
"""

FRESH_ERROR = """
import sys
from hil_bench.scenario.schema import ScenarioError, load_scenario_text
try:
    load_scenario_text(sys.stdin.read(), "bad.yaml")
except ScenarioError as exc:
    print(exc)
"""


def _subclasses(cls: type) -> list[type[BaseModel]]:
    out: list[type[BaseModel]] = []
    for sub in cls.__subclasses__():
        out += [sub, *_subclasses(sub)]
    return out


def test_importing_the_run_builds_no_validator() -> None:
    """An instance default (``x: Model = Model()``) would build ``Model`` at import."""
    done = subprocess.run(
        [sys.executable, "-c", BUILT_AT_IMPORT], capture_output=True, text=True, check=True
    )
    models, built = json.loads(done.stdout)
    assert len(models) > 40  # the run's import does reach the declared models
    assert built == []


#: What a model needs besides its defaults, to be built from nothing else.
REQUIRED: dict[type[BaseModel], dict[str, Any]] = {Scenario: {"name": "x", "duration_s": 1.0}}
SECTIONS = [
    (model, name)
    for model in _subclasses(Declared)
    for name, info in model.model_fields.items()
    if info.default == {}
]


def test_the_sections_are_found() -> None:
    owners = {model for model, _ in SECTIONS}
    assert {Scenario, PlantParams, ControllerParams} <= owners


@pytest.mark.parametrize(
    ("model", "name"), SECTIONS, ids=[f"{m.__name__}.{n}" for m, n in SECTIONS]
)
def test_a_section_default_is_its_models_defaults(model: type[BaseModel], name: str) -> None:
    """A section declared with ``section`` defaults to its model built from nothing."""
    value = getattr(model.model_validate(REQUIRED.get(model, {})), name)
    assert isinstance(value, BaseModel)
    assert value == type(value)()


def test_sections_default_as_before() -> None:
    """The defaults a scenario without sections gets: equal to building each model."""
    sc = Scenario.model_validate({"name": "x", "duration_s": 1.0})
    assert sc.plant == PlantParams() and sc.controller == ControllerParams()
    conventional = ControllerParams.model_validate({"kind": "conventional"})
    assert not any(conventional.ingredients.model_dump().values())
    assert all(ControllerParams().ingredients.model_dump().values())


def test_a_fresh_process_reports_bad_input_as_one_that_has_validated() -> None:
    """The first validation builds the validator; its messages are the same ones."""
    with pytest.raises(ScenarioError) as here:
        load_scenario_text(BAD, "bad.yaml")
    fresh = subprocess.run(
        [sys.executable, "-c", FRESH_ERROR], input=BAD, capture_output=True, text=True, check=True
    )
    lines: Any = str(here.value).splitlines()
    assert len(lines) >= 4, lines  # several sections' errors, each with file, line and key path
    assert all(line.startswith("bad.yaml:") for line in lines), lines
    assert fresh.stdout.splitlines() == lines

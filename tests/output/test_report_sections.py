"""The typed report sections survive report.json: ``Report.from_json(to_json(r)) == r``."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from hil_bench.output.report import Report, report_schema
from hil_bench.output.sections import (
    FloorReference,
    InjectedFault,
    Lateness,
    ReplayInfo,
    Stats,
    SwitchSummary,
    TimingSummary,
)
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

SC = Path(__file__).resolve().parents[2] / "scenarios"
# between them: a flood (frames + detail), sensor samples, a DSP fault seen, a contact loss
ROUND_TRIP = ("fault_bus_flood", "fault_encoder_frozen", "fault_bus_silence", "fault_plate_removed")


@pytest.fixture(scope="module")
def reports() -> list[Report]:
    opts = RunOptions(recording=False, handle_sigint=False)
    out = [run_scenario(load_scenario(SC / f"{n}.yaml"), opts).report for n in ROUND_TRIP]
    # what only a real-time run (a floor) or a replay has, put into a lock-step report
    late = Lateness(Stats(1.0, 2.0, 3.0, 4.0, 1.5), 2, Stats(990.0, 1010.0, 1020.0, 1030.0, 1e3))
    timing = dataclasses.replace(
        out[0].timing,
        lateness=late,
        reference=FloorReference("concurrent", "fifo", 50, 9, late),
        latency_us=Stats(80.0, 120.0, 150.0, 160.0, 85.0),
        round_trip_us=Stats(180.0, 220.0, 250.0, 260.0, 185.0),
    )
    out.append(dataclasses.replace(out[0], timing=timing, replay=ReplayInfo(5, 4, 4, 0.25)))
    return out


@pytest.mark.slow
def test_a_report_is_the_same_after_its_json(reports: list[Report]) -> None:
    validator = jsonschema.Draft202012Validator(report_schema())
    for r in reports:
        doc = json.loads(json.dumps(r.to_json()))  # as report.json holds it
        validator.validate(doc)
        back = Report.from_json(doc)
        for f in dataclasses.fields(Report):
            if f.name != "events":
                assert getattr(back, f.name) == getattr(r, f.name), (r.scenario, f.name)
        # report.json's events carry time, cycle, kind and text only (level and the DSP
        # states are the recording's): those four come back
        assert [(e.t_s, e.cycle, e.kind, e.text) for e in back.events] == [
            (round(e.t_s, 6), e.cycle, e.kind, e.text) for e in r.events
        ]
        assert dataclasses.replace(back, events=r.events) == r


def _sections(r: Report) -> Iterator[Any]:
    yield r.timing
    if r.timing.lateness is not None:
        yield r.timing.lateness
    if r.timing.reference is not None:
        yield r.timing.reference
    yield r.switch
    yield from r.injected_faults


@pytest.mark.slow
def test_every_optional_field_is_set_in_some_report(reports: list[Report]) -> None:
    """The round trip proves nothing of a field left at its default everywhere (a field
    ``to_json`` forgot would come back as the default): each is set in one report."""
    sections = [s for r in reports for s in _sections(r)]
    for cls in (TimingSummary, Lateness, FloorReference, SwitchSummary, InjectedFault):
        of_cls = [s for s in sections if isinstance(s, cls)]
        assert of_cls, cls
        for f in dataclasses.fields(cls):
            default = (
                f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            )
            unset = (default, None) if default is not dataclasses.MISSING else (None,)
            assert any(getattr(s, f.name) not in unset for s in of_cls), (cls.__name__, f.name)
    assert any(r.faults for r in reports) and any(r.detections for r in reports)
    assert any(r.switch.contact_loss_events for r in reports)
    assert any(r.switch.events for r in reports)

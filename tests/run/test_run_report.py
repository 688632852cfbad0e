"""The typed results: Report -> report.json (schema_version, JSON Schema), StopKind."""

from __future__ import annotations

import dataclasses
import json
import math
import signal
from pathlib import Path

import jsonschema
import pytest

from hil_bench.output.report import SCHEMA_VERSION, report_schema
from hil_bench.output.trace import EventKind
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.run.supervisor import Interrupt, StopDecision, StopKind
from hil_bench.scenario.schema import load_scenario

SC = Path(__file__).resolve().parents[2] / "scenarios"
SHIPPED = sorted(SC.glob("*.yaml"))
VALIDATOR = jsonschema.Draft202012Validator(report_schema())


def test_the_schema_is_a_valid_json_schema():
    jsonschema.Draft202012Validator.check_schema(report_schema())


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_scenarios_report_matches_the_schema(path, shipped_run):
    r = shipped_run(path)
    doc = json.loads((r.run_dir / "report.json").read_text())
    assert doc["schema_version"] == SCHEMA_VERSION
    VALIDATOR.validate(doc)
    assert doc == json.loads(json.dumps(r.report.to_json()))  # the file is the typed report


def test_the_schema_rejects_what_is_not_a_report(tmp_path):
    r = run_scenario(
        load_scenario(SC / "watchdog_trip.yaml"), RunOptions(recording=False, handle_sigint=False)
    )
    doc = json.loads(json.dumps(r.report.to_json()))
    VALIDATOR.validate(doc)
    for broken in (
        {k: v for k, v in doc.items() if k != "schema_version"},
        {**doc, "passed": "yes"},
        {**doc, "stop": {**doc["stop"], "motors_disabled": None}},
        {**doc, "events": [{**doc["events"][0], "kind": "DSP ? -> BOOT"}]},
        {**doc, "extra": 1},
    ):
        assert not VALIDATOR.is_valid(broken)


def test_event_kinds_in_the_schema_are_the_typed_ones():
    kinds = report_schema()["properties"]["events"]["items"]["properties"]["kind"]["enum"]
    assert sorted(kinds) == sorted(k.value for k in EventKind)


def test_dsp_state_events_carry_the_states_as_fields():
    r = run_scenario(
        load_scenario(SC / "watchdog_trip.yaml"), RunOptions(recording=False, handle_sigint=False)
    )
    states = [(e.dsp_from, e.dsp_to) for e in r.events if e.kind is EventKind.DSP_STATE]
    assert states[0][0] is None  # the first status of the run
    assert ("ENABLED", "FAULT") in states


def test_exit_codes_come_from_the_stop_kind_not_the_text():
    assert StopDecision(StopKind.ABORT, "interrupted by a typo").exit_code is None
    for signum, code in ((signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGHUP, 129)):
        it = Interrupt()
        it.signal(signum)
        d = it.decision()
        assert d.kind is StopKind.INTERRUPTED and d.exit_code == code and d.aborted
    it = Interrupt()
    it.stop.set()
    assert it.decision().reason == "stopped by request" and it.decision().exit_code == 130


def test_the_document_has_no_nan_like_the_file(tmp_path):
    """A measurement that has no value (NaN in a section) is null in ``to_json`` as in
    report.json: the typed report and its file are the same document."""
    r = run_scenario(
        load_scenario(SC / "watchdog_trip.yaml"), RunOptions(recording=False, handle_sigint=False)
    )
    rep = dataclasses.replace(
        r.report, switch=dataclasses.replace(r.report.switch, max_jump_nmm=math.nan)
    )
    doc = rep.to_json()
    assert doc["switch"]["max_jump_nmm"] is None
    json.dumps(doc, allow_nan=False)  # raises on a NaN


def test_the_loops_own_realtime_factor_is_timed_on_the_stopwatch_from_first_cycle_to_last():
    """A cycle reads the stopwatch four times (start, controller in, out, end): with each
    read 50 µs after the last, a 1 ms cycle takes 200 µs, 5× real time, whatever the set-up
    and the bring-up cost around the loop (they are in ``realtime_factor`` only)."""
    ticks = iter(range(0, 10**12, 50_000))
    sc = load_scenario(SC / "glass_plate_contact.yaml")
    r = run_scenario(
        sc,
        RunOptions(
            recording=False, handle_sigint=False, duration_s=1.0, stopwatch=lambda: next(ticks)
        ),
    )
    t = r.report.timing
    assert t.cycles == 1000
    assert t.loop_realtime_factor == pytest.approx(5.0, rel=1e-3)
    doc = json.loads(json.dumps(r.report.to_json()))
    VALIDATOR.validate(doc)
    assert doc["timing"]["loop_realtime_factor"] == t.loop_realtime_factor
    assert t.realtime_factor is not None and t.realtime_factor != t.loop_realtime_factor

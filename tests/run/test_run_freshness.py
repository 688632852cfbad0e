"""Freshness is exact for every hold limit (issue 10, item 1).

The 4-bit echoed counter repeats every 16 commands; a frozen last measurement
must not look fresh again on the 16th. Unit tests drive the ``Link`` with
made-up frames on a scripted bus; the run tests drop every DSP answer.
"""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from hil_bench.bus.codec import ActuatorCommand, Encoders, JointTorques, Sender, SensorStatus
from hil_bench.core.clock import SimClock
from hil_bench.faults.injection import Injection
from hil_bench.output.trace import Recorder
from hil_bench.run.link import Link
from hil_bench.run.runner import RunOptions, StopKind, run_scenario
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"


class ScriptedBus(can.BusABC):
    """A bus whose received frames the test puts in; sent frames are kept."""

    def __init__(self) -> None:
        self.inbox: list[can.Message] = []
        self.sent: list[can.Message] = []
        super().__init__(channel="scripted")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.inbox.pop(0) if self.inbox else None), False


def make_link() -> tuple[Link, ScriptedBus, Sender]:
    sc = load_scenario(SC / "free_space_tracking.yaml")
    clock = SimClock()
    rec = Recorder(10)
    bus = ScriptedBus()
    link = Link(bus, clock, rec, Injection(sc, clock, rec.event), bus_name="scripted")
    return link, bus, Sender("FINGER_DSP")


def answer(dsp: Sender, cmd_counter: int) -> list[can.Message]:
    return [
        dsp.encode(Encoders((10.0, 30.0), cmd_counter)),
        dsp.encode(JointTorques((0.0, 0.0), SensorStatus.OK, cmd_counter)),
    ]


def command(link: Link) -> None:
    link.command(ActuatorCommand((0.0, 0.0)))


def test_a_frozen_answer_never_looks_fresh_again_when_the_counter_wraps():
    link, bus, dsp = make_link()
    command(link)
    bus.inbox += answer(dsp, link.cmd_counter)
    link.poll()
    assert link.fresh
    first_counter = link.cmd_counter
    for n in range(1, 50):  # no more answers: 3 wraps of the 4-bit counter
        command(link)
        link.poll()
        assert not link.fresh, n
        if n % 16 == 0:
            assert link.cmd_counter == first_counter  # what made the old check say "fresh"


def test_an_answer_held_back_16_cycles_is_not_taken_for_the_next_command_with_its_counter():
    link, bus, dsp = make_link()
    command(link)
    first_counter = link.cmd_counter
    old = answer(dsp, first_counter)  # the answer to command 1, delivered late
    for _ in range(15):
        command(link)
        link.poll()
    bus.inbox += old  # arrives before command 17, which reuses command 1's counter
    link.poll()
    assert not link.fresh
    command(link)
    link.poll()
    assert link.cmd_counter == first_counter
    assert not link.fresh  # received before command 17 was sent: it cannot answer it
    bus.inbox += answer(dsp, link.cmd_counter)
    link.poll()
    assert link.fresh


def test_the_issue_case_ends_in_the_host_safe_stop_not_the_dsp_trip():
    """max_missing_cycles 50, every DSP answer dropped from 0.5 s (the issue's example)."""
    sc = load_scenario(
        SC / "glass_plate_contact.yaml",
        [
            "host.max_missing_cycles=50",
            "faults=[{kind: bus_drop, at_s: 0.5, direction: to_host, "
            "messages: [ENCODERS, JOINT_TORQUES], percent: 100}]",
        ],
    )
    r = run_scenario(sc, RunOptions(recording=False, handle_sigint=False, canlog=None))
    assert r.stop.kind is StopKind.HOST_SAFE_STOP, r.report.abort_reason
    assert "hold limit: no valid sensor data for 51 cycles" in (r.report.abort_reason or "")
    assert r.report.faults == []  # the DSP never tripped
    assert r.report.stop.motors_disabled


@pytest.mark.parametrize(
    "max_missing", [1, 14, 15, 16, 17, 31, 32, 50, pytest.param(10_000, marks=pytest.mark.slow)]
)
def test_the_hold_limit_fires_after_exactly_max_missing_cycles(max_missing):
    """Holding still in free space with every answer dropped: only the host can stop it."""
    drop_s = 0.1
    sc = load_scenario(
        SC / "free_space_tracking.yaml",
        [
            f"host.max_missing_cycles={max_missing}",
            f"duration_s={drop_s + (max_missing + 50) * 1e-3}",
            "reference.abduction=[{hold_deg: 0.0}]",
            "reference.flexion=[{hold_deg: 30.0}]",
            "expect={}",
            f"faults=[{{kind: bus_drop, at_s: {drop_s}, direction: to_host, "
            "messages: [ENCODERS, JOINT_TORQUES], percent: 100}]",
        ],
    )
    r = run_scenario(sc, RunOptions(recording=False, handle_sigint=False, canlog=None))
    rep = r.report
    assert r.stop.kind is StopKind.HOST_SAFE_STOP, rep.abort_reason
    assert f"no valid sensor data for {max_missing + 1} cycles" in (rep.abort_reason or "")
    assert rep.frames.missing == max_missing + 1
    assert rep.faults == [] and rep.stop.motors_disabled

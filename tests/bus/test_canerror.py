"""Error frames and failing buses: decoded, reported as events, a clean abort on bus-off.

The runs here use python-can's in-process ``virtual`` bus, which carries error
frames like any other; ``tests/test_socketcan.py`` repeats them on vcan0.
"""

from __future__ import annotations

import errno
import uuid
from pathlib import Path

import can
import pytest

from hil_bench.bus.canerror import (
    CAN_ERR_ACK,
    CAN_ERR_BUSOFF,
    CAN_ERR_CNT,
    CAN_ERR_CRTL,
    CAN_ERR_PROT,
    CAN_ERR_RESTARTED,
    decode_error_frame,
    explain,
)
from hil_bench.bus.open import BusSpec, InProcessBus
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "glass_plate_contact.yaml"


def error_frame(error_class: int, data: bytes = bytes(8)) -> can.Message:
    return can.Message(
        arbitration_id=error_class, is_error_frame=True, is_extended_id=False, dlc=8, data=data
    )


def test_decode_names_the_classes_details_and_counters() -> None:
    e = decode_error_frame(
        error_frame(CAN_ERR_CRTL | CAN_ERR_CNT, bytes([0, 0x14, 0, 0, 0, 0, 7, 130]))
    )
    assert e.kind == "controller problem: RX error-warning, RX error-passive"
    assert (e.tx_errors, e.rx_errors) == (7, 130)
    assert e.describe().endswith("(TX errors 7, RX errors 130)")
    assert not e.bus_off
    e = decode_error_frame(
        error_frame(CAN_ERR_PROT | CAN_ERR_ACK, bytes([0, 0, 0x84, 0, 0, 0, 0, 0]))
    )
    assert (
        e.kind
        == "protocol violation: stuff error, error while transmitting, no ACK on transmission"
    )
    assert e.tx_errors is None
    assert decode_error_frame(error_frame(CAN_ERR_BUSOFF)).bus_off
    assert decode_error_frame(error_frame(CAN_ERR_RESTARTED)).kind == "controller restarted"


def test_decode_never_raises_on_short_or_unknown_frames() -> None:
    short = can.Message(arbitration_id=CAN_ERR_CRTL, is_error_frame=True, data=b"", dlc=0)
    assert decode_error_frame(short).kind == "controller problem"
    assert decode_error_frame(error_frame(0x400)).kind == "error class 0x000"


def test_explain_says_what_an_errno_means_on_a_bench() -> None:
    full = can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS)
    assert "transmit queue is full" in explain(full)
    assert "interface is down" in explain(OSError(errno.ENETDOWN, "Network is down"))
    assert explain(can.CanOperationError("odd")) == "odd"


def run_with(at_first_cycle_frame: can.Message, channel: str) -> dict:
    with can.Bus(interface="virtual", channel=channel, ignore_config=True) as injector:

        def at_first_cycle(k: int, n: int) -> None:
            if k == 0:
                injector.send(at_first_cycle_frame)

        return run_scenario(
            load_scenario(PAPER),
            RunOptions(
                recording=False,
                handle_sigint=False,
                bus=BusSpec("virtual", channel),
                duration_s=0.1,
                progress=at_first_cycle,
            ),
        ).report


def test_an_error_frame_is_an_event_not_a_rejected_frame() -> None:
    rep = run_with(
        error_frame(CAN_ERR_PROT, bytes([0, 0, 0x02, 0, 0, 0, 0, 0])), f"t-{uuid.uuid4().hex[:8]}"
    )
    assert not rep.aborted, rep.abort_reason
    assert rep.can_errors == {"protocol violation: form error": 1}
    assert rep.frames.error_frames == 1
    assert rep.frames.rejected == 0  # not counted as a bad frame of the contract
    assert rep.frames.dsp_rejected == 0  # and the emulated DSP never saw it
    events = [e.text for e in rep.events if e.kind == "can_error"]
    assert events == [f"CAN error frame on {rep.bus}: protocol violation: form error"]


def test_bus_off_aborts_cleanly_and_still_disables() -> None:
    rep = run_with(error_frame(CAN_ERR_BUSOFF), f"t-{uuid.uuid4().hex[:8]}")
    assert rep.aborted
    assert rep.abort_reason is not None
    assert rep.abort_reason.startswith(f"CAN bus-off on {rep.bus} (bus-off): ")
    assert rep.timing.cycles <= 2
    assert rep.stop.disable_sent and rep.stop.motors_disabled is True


class FailingRecvBus(InProcessBus):
    """A virtual bus whose receive fails like a socket on an interface gone down."""

    down = False

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if FailingRecvBus.down:
            raise can.CanOperationError("Error receiving: Network is down", errno.ENETDOWN)
        return super()._recv_internal(timeout)


def test_a_failing_receive_is_a_clean_abort_naming_the_bus(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(can.interfaces.BACKENDS, "failing-recv", (__name__, "FailingRecvBus"))
    monkeypatch.setattr(can.util, "VALID_INTERFACES", can.util.VALID_INTERFACES | {"failing-recv"})
    monkeypatch.setattr(FailingRecvBus, "down", False)

    def at_first_cycle(k: int, n: int) -> None:
        if k == 0:
            FailingRecvBus.down = True

    spec = BusSpec("failing-recv", f"t-{uuid.uuid4().hex[:8]}", from_config=True)
    rep = run_scenario(
        load_scenario(PAPER),
        RunOptions(
            recording=False,
            handle_sigint=False,
            bus=spec,
            duration_s=0.1,
            progress=at_first_cycle,
            hardware=True,  # a bus class of the test's own is not provably virtual
        ),
    ).report
    assert rep.aborted
    assert rep.abort_reason == (
        f"CAN bus error on {rep.bus}: Error receiving: Network is down "
        "[Error Code 100]: the interface is down (ip link set <name> up)"
    )

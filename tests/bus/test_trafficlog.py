"""The traffic log names the bus it was recorded on and gives lock-step frames wire times."""

from __future__ import annotations

import itertools
from pathlib import Path

import can
import pytest

from hil_bench.bus.busload import frame_bits
from hil_bench.bus.codec import DspControl, DspRequest, Receiver, contract
from hil_bench.bus.open import BusSpec
from hil_bench.bus.trafficlog import TrafficLog, WireTimeline, to_wire
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"


def _msg(frame_id: int, dlc: int = 8) -> can.Message:
    return can.Message(arbitration_id=frame_id, is_extended_id=False, data=bytes(dlc))


def test_frames_of_one_instant_leave_in_arbitration_order_one_after_the_other():
    tl = WireTimeline(500_000)
    bit_s = 1 / 500_000
    assert tl.add(to_wire(_msg(0x100, 6), False, 1.0)) == []
    out = tl.add(to_wire(_msg(0x181, 7), True, 1.0))  # the answers: another side: command placed
    assert [(w[0], w[9]) for w, _ in out] == [(0x100, False)]
    assert out[0][1] == pytest.approx(1.0 + frame_bits(6) * bit_s)
    tl.add(to_wire(_msg(0x180, 8), True, 1.0))
    out = tl.flush()
    assert [w[0] for w, _ in out] == [0x180, 0x181]  # lower id wins
    cmd_end = 1.0 + frame_bits(6) * bit_s
    assert out[0][1] == pytest.approx(cmd_end + frame_bits(8) * bit_s)
    assert out[1][1] == pytest.approx(out[0][1] + frame_bits(7) * bit_s)
    # a frame logged later than the wire is busy starts at its own time
    tl.add(to_wire(_msg(0x100, 6), False, 2.0))
    assert tl.flush()[0][1] == pytest.approx(2.0 + frame_bits(6) * bit_s)


@pytest.fixture(scope="module")
def named_bus_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    channel = f"bench-log-{out.name}"
    sc = load_scenario(PAPER)
    rep = run_scenario(
        sc,
        RunOptions(
            out_dir=out, bus=BusSpec("virtual", channel), duration_s=0.05, handle_sigint=False
        ),
    ).report
    return out, rep, channel, list(can.LogReader(str(out / "traffic.log")))


def test_every_frame_is_labelled_with_the_bus_channel(named_bus_run):
    _, rep, channel, frames = named_bus_run
    assert frames
    assert {m.channel for m in frames} == {channel}
    assert channel in rep.bus


def test_lockstep_frames_have_a_plausible_wire_timeline(named_bus_run):
    _, _, _, frames = named_bus_run
    bit_s = 1 / 1_000_000  # the DBC's bit rate
    for a, b in itertools.pairwise(frames):
        # no two frames overlap on the wire: b ends at least its own length after a ended
        # (to the log's resolution: candump writes microseconds, so two roundings: 1 us)
        assert b.timestamp - a.timestamp >= frame_bits(b.dlc) * bit_s - 1.5e-6


def test_enable_comes_after_the_priming_command_and_its_answers(named_bus_run):
    _, _, _, frames = named_bus_run
    dsp = Receiver("FINGER_DSP")
    host_ids = contract().sent_by("HOST")
    enable = next(
        i
        for i, m in enumerate(frames)
        if m.arbitration_id in host_ids
        and isinstance(f := dsp.receive(m).frame, DspControl)
        and f.request is DspRequest.ENABLE
    )
    cmd_id = contract().db.get_message_by_name("ACTUATOR_CMD").frame_id
    prime = next(i for i, m in enumerate(frames) if m.arbitration_id == cmd_id)
    assert prime < enable
    answers = frames[prime + 1 : enable]
    assert answers and all(m.arbitration_id not in host_ids for m in answers)
    assert frames[enable].timestamp > max(m.timestamp for m in answers) > frames[prime].timestamp


@pytest.mark.parametrize("channel", ["hil-bench-d939a7848814", "vcan65535"])
@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_a_channel_name_ending_in_a_large_number_is_logged(tmp_path, suffix, channel):
    """Regression: BLF numbers a channel from its name's trailing digits plus one (an
    unsigned 16-bit); a virtual bus's random name (``hil-bench-…7848814``) failed every
    frame. The frame carries the bus's channel, as the in-process bus sets it."""
    log = TrafficLog(tmp_path / f"traffic{suffix}", epoch_s=0.0)
    log.set_bus(channel=channel, wire_bitrate=None)
    log.add(
        can.Message(arbitration_id=0x100, data=bytes(6), is_extended_id=False, channel=channel),
        is_rx=False,
        t_s=0.001,
    )
    log.close()
    assert log.error is None, log.error
    assert len(list(can.LogReader(str(tmp_path / f"traffic{suffix}")))) == 1

"""The codec: round trips over the full signal ranges, and E2E rejections."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil_bench.protocol import (
    ActuatorCommand,
    Check,
    DspControl,
    DspRequest,
    DspState,
    DspStatus,
    Encoders,
    Fault,
    JointTorques,
    Receiver,
    Sender,
    SensorStatus,
)

torque = st.floats(-1600.0, 1600.0, allow_nan=False)
angle = st.floats(-8000.0, 8000.0, allow_nan=False)
counter = st.integers(0, 15)


def roundtrip(frame, sender_node="HOST", receiver_node="FINGER_DSP"):
    msg = Sender(sender_node).encode(frame)
    rx = Receiver(receiver_node).receive(msg)
    assert rx.check is Check.OK, rx
    return msg, rx.frame


@given(torque, torque, st.integers(0, 1), st.integers(0, 1))
def test_command_roundtrip(t1, t2, m1, m2):
    _, f = roundtrip(ActuatorCommand((t1, t2), (m1, m2)))
    assert abs(f.torque_nmm[0] - t1) <= 0.025 + 1e-9
    assert abs(f.torque_nmm[1] - t2) <= 0.025 + 1e-9
    assert f.mode == (m1, m2)


@given(angle, angle, counter)
def test_encoders_roundtrip(a1, a2, c):
    _, f = roundtrip(Encoders((a1, a2), c), "FINGER_DSP", "HOST")
    assert abs(f.actuator_deg[0] - a1) <= 0.0005 + 1e-9
    assert abs(f.actuator_deg[1] - a2) <= 0.0005 + 1e-9
    assert f.cmd_counter == c


@given(torque, torque, st.integers(0, 15), counter)
def test_torques_roundtrip(t1, t2, status, c):
    _, f = roundtrip(JointTorques((t1, t2), SensorStatus(status), c), "FINGER_DSP", "HOST")
    assert abs(f.torque_nmm[0] - t1) <= 0.025 + 1e-9
    assert abs(f.torque_nmm[1] - t2) <= 0.025 + 1e-9
    assert f.status == SensorStatus(status)
    assert f.cmd_counter == c


@given(
    st.sampled_from(list(DspState)),
    st.integers(0, 31),
    st.integers(0, 65535),
    counter,
    st.integers(0, 65535),
)
def test_status_roundtrip(state, faults, rejected, last, interval):
    _, f = roundtrip(
        DspStatus(state, Fault(faults), rejected, last, interval), "FINGER_DSP", "HOST"
    )
    assert (f.state, f.faults, f.rejected_frames) == (state, Fault(faults), rejected)
    assert (f.last_cmd_counter, f.max_cmd_interval_us) == (last, interval)


@given(st.sampled_from(list(DspRequest)))
def test_control_roundtrip(req):
    _, f = roundtrip(DspControl(req))
    assert f.request is req


def test_out_of_range_is_clamped_and_counted():
    s = Sender("HOST")
    msg = s.encode(ActuatorCommand((5000.0, -5000.0)))
    f = Receiver("FINGER_DSP").receive(msg).frame
    assert f.torque_nmm == (1600.0, -1600.0)
    assert s.clamped == 2


@settings(max_examples=300)
@given(torque, torque, st.data())
def test_one_bit_flip_is_rejected(t1, t2, data):
    msg = Sender("HOST").encode(ActuatorCommand((t1, t2)))
    bit = data.draw(st.integers(0, 8 * len(msg.data) - 1))
    payload = bytearray(msg.data)
    payload[bit // 8] ^= 1 << (bit % 8)
    bad = can.Message(arbitration_id=msg.arbitration_id, data=payload, is_extended_id=False)
    assert Receiver("FINGER_DSP").receive(bad).check is not Check.OK


def test_counters_advance_and_repeats_and_skips_are_rejected():
    s, r = Sender("HOST"), Receiver("FINGER_DSP")
    msgs = [s.encode(ActuatorCommand((0.0, 0.0))) for _ in range(20)]
    assert [m.data[1] & 0xF for m in msgs[:17]] == [*range(16), 0]
    assert r.receive(msgs[0]).check is Check.OK
    assert r.receive(msgs[0]).check is Check.REPEATED_COUNTER
    assert r.receive(msgs[1]).check is Check.OK
    assert r.receive(msgs[3]).check is Check.SKIPPED_COUNTER  # one frame lost: rejected...
    assert r.receive(msgs[4]).check is Check.OK  # ...and resynchronised
    assert r.counts[Check.OK] == 3 and r.rejected == 2


def test_host_tolerates_a_gap_and_counts_it():
    s, r = Sender("FINGER_DSP"), Receiver("HOST", max_counter_gap=3)
    msgs = [s.encode(Encoders((0.0, 0.0), 0)) for _ in range(6)]
    assert r.receive(msgs[0]).check is Check.OK
    rx = r.receive(msgs[2])
    assert rx.check is Check.OK and rx.lost == 1
    assert r.receive(msgs[5]).check is Check.OK


def test_wrong_dlc_unknown_id_own_frames_and_odd_frames():
    s, r = Sender("HOST"), Receiver("FINGER_DSP")
    msg = s.encode(ActuatorCommand((1.0, 2.0)))
    short = can.Message(arbitration_id=msg.arbitration_id, data=msg.data[:5], is_extended_id=False)
    assert r.receive(short).check is Check.BAD_DLC
    assert (
        r.receive(can.Message(arbitration_id=0x555, data=b"\0" * 8, is_extended_id=False)).check
        is Check.UNKNOWN_ID
    )
    own = Sender("FINGER_DSP").encode(Encoders((0.0, 0.0), 0))
    assert r.receive(own).check is Check.NOT_FOR_US
    ext = can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=True)
    assert r.receive(ext).check is Check.BAD_FRAME
    remote = can.Message(
        arbitration_id=msg.arbitration_id, is_remote_frame=True, dlc=6, is_extended_id=False
    )
    assert r.receive(remote).check is Check.BAD_FRAME


def test_forced_counter_with_valid_crc_is_a_repeat():
    """A stale counter re-sent with a valid CRC (fault injection) is caught by the counter."""
    s, r = Sender("HOST"), Receiver("FINGER_DSP")
    first = s.encode(ActuatorCommand((1.0, 2.0)))
    stale = s.encode(ActuatorCommand((3.0, 4.0)), counter=first.data[1] & 0xF)
    assert r.receive(first).check is Check.OK
    assert r.receive(stale).check is Check.REPEATED_COUNTER


@settings(max_examples=400)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_random_frames_never_raise(arb_id, payload):
    rx = Receiver("FINGER_DSP").receive(
        can.Message(arbitration_id=arb_id, data=payload, is_extended_id=False)
    )
    assert rx.check in Check
    assert (rx.frame is not None) == (rx.check is Check.OK)


@pytest.mark.parametrize("node", ["HOST", "FINGER_DSP"])
def test_sender_last_counter(node):
    s = Sender(node)
    assert s.last_counter(DspControl) == -1
    s.encode(DspControl(DspRequest.ENABLE))
    s.encode(DspControl(DspRequest.ENABLE))
    assert s.last_counter(DspControl) == 1


@given(
    st.binary(min_size=2, max_size=8),
    st.integers(0, 15),
    st.sampled_from([0x010, 0x020, 0x100, 0x180, 0x181]),
)
def test_crc_equals_cantools_profile2_reference(payload, counter, frame_id):
    """Our fast CRC is exactly the AUTOSAR profile 2 CRC that cantools computes."""
    from cantools.autosar.end_to_end import compute_profile2_crc

    from hil_bench.protocol import contract

    c = contract()
    data_id = (c.data_id[frame_id] + counter) & 0xFF
    assert c.crc(frame_id, payload, counter) == compute_profile2_crc(payload, data_id)

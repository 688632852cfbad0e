"""The codec: round trips over the full signal ranges, and E2E rejections."""

from __future__ import annotations

import math
import sys

import can
import cantools
import numpy as np
import pytest
from budgets import examples
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hil_bench.bus import codec
from hil_bench.bus.frames import SPEC_BY_TYPE, FrameSpec, Rule, pair, scalar

torque = st.floats(-1600.0, 1600.0, allow_nan=False)
angle = st.floats(-8000.0, 8000.0, allow_nan=False)
counter = st.integers(0, 15)


def roundtrip(frame, sender_node="HOST", receiver_node="FINGER_DSP"):
    msg = codec.Sender(sender_node).encode(frame)
    rx = codec.Receiver(receiver_node).receive(msg)
    assert rx.check is codec.Check.OK, rx
    return msg, rx.frame


@given(torque, torque, st.integers(0, 1), st.integers(0, 1))
def test_command_roundtrip(t1, t2, m1, m2):
    _, f = roundtrip(codec.ActuatorCommand((t1, t2), (m1, m2)))
    assert abs(f.torque_nmm[0] - t1) <= 0.025 + 1e-9
    assert abs(f.torque_nmm[1] - t2) <= 0.025 + 1e-9
    assert f.mode == (m1, m2)


@given(angle, angle, counter)
def test_encoders_roundtrip(a1, a2, c):
    _, f = roundtrip(codec.Encoders((a1, a2), c), "FINGER_DSP", "HOST")
    assert abs(f.actuator_deg[0] - a1) <= 0.0005 + 1e-9
    assert abs(f.actuator_deg[1] - a2) <= 0.0005 + 1e-9
    assert f.cmd_counter == c


@given(torque, torque, st.integers(0, 15), counter)
def test_torques_roundtrip(t1, t2, status, c):
    _, f = roundtrip(
        codec.JointTorques((t1, t2), codec.SensorStatus(status), c), "FINGER_DSP", "HOST"
    )
    assert abs(f.torque_nmm[0] - t1) <= 0.025 + 1e-9
    assert abs(f.torque_nmm[1] - t2) <= 0.025 + 1e-9
    assert f.status == codec.SensorStatus(status)
    assert f.cmd_counter == c


@given(
    st.sampled_from(list(codec.DspState)),
    st.integers(0, 31),
    st.integers(0, 65535),
    counter,
    st.integers(0, 65535),
)
def test_status_roundtrip(state, faults, rejected, last, interval):
    _, f = roundtrip(
        codec.DspStatus(state, codec.Fault(faults), rejected, last, interval), "FINGER_DSP", "HOST"
    )
    assert (f.state, f.faults, f.rejected_frames) == (state, codec.Fault(faults), rejected)
    assert (f.last_cmd_counter, f.max_cmd_interval_us) == (last, interval)


@given(st.sampled_from(list(codec.DspRequest)))
def test_control_roundtrip(req):
    _, f = roundtrip(codec.DspControl(req))
    assert f.request is req


def test_out_of_range_is_clamped_and_counted():
    s = codec.Sender("HOST")
    msg = s.encode(codec.ActuatorCommand((5000.0, -5000.0)))
    f = codec.Receiver("FINGER_DSP").receive(msg).frame
    assert f.torque_nmm == (1600.0, -1600.0)
    assert s.clamped == 2


@examples(300)
def test_one_bit_flip_is_rejected(max_examples: int) -> None:
    @settings(max_examples=max_examples)
    @given(torque, torque, st.data())
    def check(t1, t2, data) -> None:
        msg = codec.Sender("HOST").encode(codec.ActuatorCommand((t1, t2)))
        bit = data.draw(st.integers(0, 8 * len(msg.data) - 1))
        payload = bytearray(msg.data)
        payload[bit // 8] ^= 1 << (bit % 8)
        bad = can.Message(arbitration_id=msg.arbitration_id, data=payload, is_extended_id=False)
        assert codec.Receiver("FINGER_DSP").receive(bad).check is not codec.Check.OK

    check()


def test_counters_advance_and_repeats_and_skips_are_rejected():
    s, r = codec.Sender("HOST"), codec.Receiver("FINGER_DSP")
    msgs = [s.encode(codec.ActuatorCommand((0.0, 0.0))) for _ in range(20)]
    assert [m.data[1] & 0xF for m in msgs[:17]] == [*range(16), 0]
    assert r.receive(msgs[0]).check is codec.Check.OK
    assert r.receive(msgs[0]).check is codec.Check.REPEATED_COUNTER
    assert r.receive(msgs[1]).check is codec.Check.OK
    assert r.receive(msgs[3]).check is codec.Check.SKIPPED_COUNTER  # one frame lost: rejected...
    assert r.receive(msgs[4]).check is codec.Check.OK  # ...and resynchronised
    assert r.counts[codec.Check.OK] == 3 and r.rejected == 2


def test_host_tolerates_a_gap_and_counts_it():
    s, r = codec.Sender("FINGER_DSP"), codec.Receiver("HOST", max_counter_gap=3)
    msgs = [s.encode(codec.Encoders((0.0, 0.0), 0)) for _ in range(6)]
    assert r.receive(msgs[0]).check is codec.Check.OK
    rx = r.receive(msgs[2])
    assert rx.check is codec.Check.OK and rx.lost == 1
    assert r.receive(msgs[5]).check is codec.Check.OK


def test_wrong_dlc_unknown_id_own_frames_and_odd_frames():
    s, r = codec.Sender("HOST"), codec.Receiver("FINGER_DSP")
    msg = s.encode(codec.ActuatorCommand((1.0, 2.0)))
    short = can.Message(arbitration_id=msg.arbitration_id, data=msg.data[:5], is_extended_id=False)
    assert r.receive(short).check is codec.Check.BAD_DLC
    assert (
        r.receive(can.Message(arbitration_id=0x555, data=b"\0" * 8, is_extended_id=False)).check
        is codec.Check.UNKNOWN_ID
    )
    own = codec.Sender("FINGER_DSP").encode(codec.Encoders((0.0, 0.0), 0))
    assert r.receive(own).check is codec.Check.NOT_FOR_US
    ext = can.Message(arbitration_id=msg.arbitration_id, data=msg.data, is_extended_id=True)
    assert r.receive(ext).check is codec.Check.BAD_FRAME
    remote = can.Message(
        arbitration_id=msg.arbitration_id, is_remote_frame=True, dlc=6, is_extended_id=False
    )
    assert r.receive(remote).check is codec.Check.BAD_FRAME


def test_forced_counter_with_valid_crc_is_a_repeat():
    """A stale counter re-sent with a valid CRC (fault injection) is caught by the counter."""
    s, r = codec.Sender("HOST"), codec.Receiver("FINGER_DSP")
    first = s.encode(codec.ActuatorCommand((1.0, 2.0)))
    stale = s.encode(codec.ActuatorCommand((3.0, 4.0)), counter=first.data[1] & 0xF)
    assert r.receive(first).check is codec.Check.OK
    assert r.receive(stale).check is codec.Check.REPEATED_COUNTER


@examples(400)
def test_random_frames_never_raise(max_examples: int) -> None:
    @settings(max_examples=max_examples)
    @given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
    def check(arb_id, payload) -> None:
        rx = codec.Receiver("FINGER_DSP").receive(
            can.Message(arbitration_id=arb_id, data=payload, is_extended_id=False)
        )
        assert rx.check in codec.Check
        assert (rx.frame is not None) == (rx.check is codec.Check.OK)

    check()


@pytest.mark.parametrize("node", ["HOST", "FINGER_DSP"])
def test_sender_last_counter(node):
    s = codec.Sender(node)
    assert s.last_counter(codec.DspControl) == -1
    s.encode(codec.DspControl(codec.DspRequest.ENABLE))
    s.encode(codec.DspControl(codec.DspRequest.ENABLE))
    assert s.last_counter(codec.DspControl) == 1


@given(
    st.binary(min_size=2, max_size=8),
    st.integers(0, 15),
    st.sampled_from([0x010, 0x020, 0x100, 0x180, 0x181]),
)
def test_crc_equals_cantools_profile2_reference(payload, counter, frame_id):
    """Our fast CRC is exactly the AUTOSAR profile 2 CRC that cantools computes."""
    from cantools.autosar.end_to_end import compute_profile2_crc

    c = codec.contract()
    data_id = (c.data_id[frame_id] + counter) & 0xFF
    assert c.crc(frame_id, payload, counter) == compute_profile2_crc(payload, data_id)


# -- the fast path against the cantools oracle -----------------------------------
#
# The fast path (``Contract.codecs``) must give cantools' bytes and values
# exactly, and ``Sender.encode``/``Receiver.receive`` must behave exactly as
# they do with ``oracle=True``.

SENDER_OF = {t: next(iter(codec.contract().by_name[t.MESSAGE].senders)) for t in codec.FRAME_TYPES}
RECEIVER_OF = {t: "HOST" if node == "FINGER_DSP" else "FINGER_DSP" for t, node in SENDER_OF.items()}


def _in_range(signal) -> st.SearchStrategy:
    """Physical values cantools' strict encode accepts: ints for identity signals, else floats,
    with extra weight on the exact half-steps where round-half-even matters."""
    lo, hi = signal.minimum, signal.maximum
    if signal.scale == 1 and signal.offset == 0:
        return st.integers(int(lo), int(hi))
    ends = sorted(((lo - signal.offset) / signal.scale, (hi - signal.offset) / signal.scale))
    raw_lo, raw_hi = math.ceil(ends[0]), math.floor(ends[1])
    half = st.integers(raw_lo, raw_hi - 1).map(lambda r: (r + 0.5) * signal.scale + signal.offset)
    grid = st.integers(raw_lo, raw_hi).map(lambda r: r * signal.scale + signal.offset)
    return st.one_of(st.floats(lo, hi), half, grid)


def _with_crc(c: codec.Contract, fid: int, payload: bytes | bytearray) -> bytearray:
    out = bytearray(payload)
    out[0] = c.crc(fid, out, out[1] & 0xF)
    return out


def test_packaged_dbc_is_fully_compiled():
    c = codec.contract()
    assert c.fallbacks == {}
    assert set(c.codecs) == set(codec.FRAME_TYPES)


def test_a_spec_must_name_the_dataclass_fields_in_order():
    with pytest.raises(TypeError, match="spec fields"):
        FrameSpec(codec.DspControl, ())
    with pytest.raises(TypeError, match="spec fields"):
        FrameSpec(codec.Encoders, SPEC_BY_TYPE[codec.JointTorques].fields)


def test_the_codec_generates_no_code():
    from pathlib import Path

    import hil_bench.bus.codec as codec

    source = Path(codec.__file__).read_text()
    assert "exec(" not in source and "compile(" not in source


@pytest.mark.parametrize("frame_type", codec.FRAME_TYPES, ids=lambda t: t.MESSAGE)
@examples(300)
def test_fast_pack_gives_cantools_strict_bytes(frame_type, max_examples: int) -> None:
    """Frames built from in-range signal values pack to cantools' strict bytes."""

    @settings(max_examples=max_examples, deadline=None)  # a busy machine must not fail it
    @given(data=st.data(), counter=counter)
    def check(data, counter) -> None:
        c = codec.contract()
        message = c.by_name[frame_type.MESSAGE]
        spec = SPEC_BY_TYPE[frame_type]
        values = {
            n: data.draw(_in_range(message.get_signal_by_name(n)), label=n) for n in spec.signals
        }
        frame = codec.frame_from_values(spec, values, counter)
        sender = codec.Sender(SENDER_OF[frame_type])
        raw = c.codecs[frame_type].pack(frame, counter, sender)
        fast = _with_crc(c, message.frame_id, raw.to_bytes(message.length, "little"))
        signals = values | {"E2E_CRC": 0, "E2E_Counter": counter}
        ref = _with_crc(c, message.frame_id, message.encode(signals, strict=True))
        assert fast == ref
        assert sender.clamped == 0  # in range: nothing to clamp

    check()


@pytest.mark.parametrize("frame_type", codec.FRAME_TYPES, ids=lambda t: t.MESSAGE)
@examples(300)
def test_fast_unpack_gives_the_oracles_frame(frame_type, max_examples: int) -> None:
    """Random payloads decode to the oracle's frame, types included, or fail alike."""

    @settings(max_examples=max_examples, deadline=None)  # a busy machine must not fail it
    @given(data=st.data())
    def check(data) -> None:
        c = codec.contract()
        message = c.by_name[frame_type.MESSAGE]
        payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
        x, n = int.from_bytes(payload, "little"), payload[1] & 0xF
        try:
            ref = c.oracle.frame(frame_type, payload, n)
        except ValueError:
            with pytest.raises(ValueError):
                c.codecs[frame_type].unpack(x, n)
            return
        fast = c.codecs[frame_type].unpack(x, n)
        assert fast == ref
        assert repr(fast) == repr(ref)

    check()


anything = st.one_of(
    st.floats(allow_nan=False), st.floats(-2000, 2000), st.sampled_from([math.inf, -math.inf])
)
small_int = st.integers(-(2**20), 2**20)
FRAMES = {
    codec.ActuatorCommand: st.builds(
        codec.ActuatorCommand, st.tuples(anything, anything), st.tuples(small_int, small_int)
    ),
    codec.Encoders: st.builds(
        codec.Encoders,
        st.tuples(anything.map(lambda v: v * 5), anything.map(lambda v: v * 5)),
        small_int,
    ),
    codec.JointTorques: st.builds(
        codec.JointTorques,
        st.tuples(anything, anything),
        st.integers(0, 15).map(codec.SensorStatus),
        small_int,
    ),
    codec.DspStatus: st.builds(
        codec.DspStatus,
        st.sampled_from(list(codec.DspState)),
        st.integers(0, 31).map(codec.Fault),
        st.integers(0, 2**20),
        small_int,
        st.integers(-(2**20), 2**20),
    ),
    codec.DspControl: st.builds(codec.DspControl, st.sampled_from(list(codec.DspRequest))),
}


@pytest.mark.parametrize("frame_type", codec.FRAME_TYPES, ids=lambda t: t.MESSAGE)
@examples(300)
def test_sender_matches_its_cantools_path(frame_type, max_examples: int) -> None:
    """Same bytes and clamp counts as the cantools path, for any frame, in range or not."""

    @settings(max_examples=max_examples)
    @given(data=st.data(), forced=st.none() | st.integers(-50, 50))
    def check(data, forced) -> None:
        frame = data.draw(FRAMES[frame_type])
        node = SENDER_OF[frame_type]
        fast, ref = codec.Sender(node), codec.Sender(node, oracle=True)
        for _ in range(2):  # the second frame checks the counters advance alike
            a = fast.encode(frame, counter=forced)
            b = ref.encode(frame, counter=forced)
            assert a.equals(b), (a, b)
            assert type(a.data) is bytearray
        assert fast.clamped == ref.clamped
        assert fast.last_counter(frame_type) == ref.last_counter(frame_type)

    check()


@pytest.mark.parametrize("frame_type", codec.FRAME_TYPES, ids=lambda t: t.MESSAGE)
@examples(300)
def test_receiver_matches_its_cantools_path(frame_type, max_examples: int) -> None:
    """Random frames (valid CRC, any counter sequence) are classified and decoded alike."""

    @settings(max_examples=max_examples)
    @given(data=st.data())
    def check(data) -> None:
        c = codec.contract()
        message = c.by_name[frame_type.MESSAGE]
        node = RECEIVER_OF[frame_type]
        fast = codec.Receiver(node, max_counter_gap=data.draw(st.integers(1, 4)))
        ref = codec.Receiver(node, max_counter_gap=fast.max_counter_gap, oracle=True)
        payloads = st.binary(min_size=message.length, max_size=message.length)
        for _ in range(data.draw(st.integers(1, 6))):
            payload = data.draw(payloads)
            if data.draw(st.booleans()):
                payload = _with_crc(c, message.frame_id, payload)
            msg = can.Message(
                arbitration_id=message.frame_id, data=payload, is_extended_id=False, timestamp=1.5
            )
            a, b = fast.receive(msg), ref.receive(msg)
            assert a == b
            assert repr(a) == repr(b)  # same types too (float vs int, enum members)
        assert fast.counts == ref.counts

    check()


def test_sender_exceptions_and_partial_clamps_match_cantools():
    """Bad input raises what it raised before, after the same clamp counts."""
    cases = [
        ("HOST", codec.ActuatorCommand((5000.0, math.nan))),  # clamp, then round(nan): ValueError
        ("HOST", codec.ActuatorCommand((math.nan, 5000.0))),
        ("HOST", codec.DspControl(16)),  # wider than the 4-bit signal: OverflowError
        ("HOST", codec.DspControl(-1)),
        ("FINGER_DSP", codec.Encoders((0.0, 0.0), 3.5)),  # float & int: TypeError
        ("FINGER_DSP", codec.DspStatus(99, codec.Fault.NONE, 0, 0, 0)),
    ]
    for node, frame in cases:
        fast, ref = codec.Sender(node), codec.Sender(node, oracle=True)
        with pytest.raises(Exception) as a:
            fast.encode(frame)
        with pytest.raises(Exception) as b:
            ref.encode(frame)
        assert type(a.value) is type(b.value), frame
        assert fast.clamped == ref.clamped, frame
    for send in (codec.Sender("HOST").encode, codec.Sender("HOST", oracle=True).encode):
        with pytest.raises(TypeError):
            send(codec.DspControl(codec.DspRequest.ENABLE), counter=3.5)
    # Inside the raw width but outside the DBC range passes silently, as in cantools.
    odd = codec.DspStatus(5, codec.Fault.NONE, 0, 0, 0)
    assert (
        codec.Sender("FINGER_DSP")
        .encode(odd)
        .equals(codec.Sender("FINGER_DSP", oracle=True).encode(odd))
    )


def test_numpy_scalars_encode_like_python_numbers():
    """The controller and plant hand over numpy scalars. The fast path treats them as the
    Python numbers they equal (cantools' encode raises AttributeError on numpy ints and
    float32, so the reference is fed the Python numbers)."""
    cases = [
        (
            "HOST",
            codec.ActuatorCommand((np.float64(1.25), np.float32(-3.5)), (np.int64(1), 0)),
            codec.ActuatorCommand((1.25, -3.5), (1, 0)),
        ),
        (
            "FINGER_DSP",
            codec.Encoders((np.float64(7.0005), np.float64(9000.0)), np.int64(9)),
            codec.Encoders((7.0005, 9000.0), 9),
        ),
        (
            "FINGER_DSP",
            codec.DspStatus(
                codec.DspState.READY, codec.Fault.NONE, np.int64(70000), np.int64(3), np.int64(5)
            ),
            codec.DspStatus(codec.DspState.READY, codec.Fault.NONE, 70000, 3, 5),
        ),
    ]
    for node, np_frame, py_frame in cases:
        fast, ref = codec.Sender(node), codec.Sender(node, oracle=True)
        a = fast.encode(np_frame, counter=np.int64(19))
        b = ref.encode(py_frame, counter=19)
        assert a.equals(b)
        assert fast.clamped == ref.clamped


# -- the codec on DBC features the packaged contract does not use --------------

_GENERIC_DBC = """VERSION ""
BU_: A B
BO_ 100 GENERIC: 8 A
 SG_ Offset : 0|12@1+ (0.5,-100) [-100|1947.5] "" B
 SG_ Negative : 12|10@1- (-0.25,0) [-127.75|128] "" B
 SG_ SignedInt : 22|7@1- (1,0) [-64|63] "" B
 SG_ Wide : 29|35@1+ (0.001,0) [0|34359738.367] "" B
"""


@examples(500)
def test_field_codecs_match_cantools_for_offsets_negative_scales_and_wide_signals(
    max_examples: int,
) -> None:
    message = cantools.database.load_string(_GENERIC_DBC, strict=True).get_message_by_name(
        "GENERIC"
    )
    lays = {s.name: codec.signal_layout(s) for s in message.signals}
    names = list(lays)
    maps = {
        "Offset": scalar("Offset", "Offset", Rule.CLAMP, float),
        "Negative": scalar("Negative", "Negative", Rule.CLAMP, float),
        "SignedInt": scalar("SignedInt", "SignedInt", Rule.EXACT, int),
        "Wide": scalar("Wide", "Wide", Rule.CLAMP, float),
    }
    packs = {n: codec._field_pack(maps[n], (lays[n],)) for n in names}
    unpacks = {n: codec._field_unpack(maps[n], (lays[n],), 8) for n in names}

    class Counter:
        clamped = 0

    @settings(max_examples=max_examples)
    @given(st.tuples(*(_in_range(message.get_signal_by_name(n)) for n in names)))
    def encodes_alike(values):
        x = 0
        for n, v in zip(names, values, strict=True):
            x |= packs[n](Counter, v)
        assert x.to_bytes(8, "little") == message.encode(
            dict(zip(names, values, strict=True)), strict=True
        )

    @settings(max_examples=max_examples)
    @given(st.binary(min_size=8, max_size=8))
    @example(bytes(8))
    def decodes_alike(payload):
        x = int.from_bytes(payload, "little")
        got = {n: unpacks[n](x) for n in names}
        ref = message.decode(payload, decode_choices=False)
        assert got == ref
        assert repr(got) == repr(ref)  # also -0.0 against 0.0, and int against float

    encodes_alike()
    decodes_alike()
    assert Counter.clamped == 0
    with pytest.raises(OverflowError):
        packs["SignedInt"](Counter, 64)
    pair_pack = codec._field_pack(
        pair("p", ("Offset", "Negative"), Rule.CLAMP), (lays["Offset"], lays["Negative"])
    )
    assert pair_pack(Counter, (5000.0, -5000.0)) == packs["Offset"](Counter, 1947.5) | packs[
        "Negative"
    ](Counter, -127.75)
    assert Counter.clamped == 2


@pytest.mark.parametrize(
    ("signal", "reason"),
    [
        (' SG_ X : 7|8@0+ (1,0) [0|255] "" B', "big-endian"),
        (' SG_ X : 0|8@1+ (2,0) [0|255] "" B', "LinearIntegerConversion"),
        (
            ' SG_ M M : 0|8@1+ (1,0) [0|255] "" B\n SG_ X m1 : 8|8@1+ (1,0) [0|255] "" B',
            "multiplex",
        ),
        (' SG_ X : 0|32@1- (1,0) [0|0] "" B\nSIG_VALTYPE_ 100 X : 1;', "float"),
    ],
    ids=["big_endian", "linear_integer", "multiplexed", "float"],
)
def test_unsupported_features_are_refused_not_mispacked(signal, reason):
    dbc = f'VERSION ""\nBU_: A B\nBO_ 100 M: 8 A\n{signal}\n'
    message = cantools.database.load_string(dbc, strict=False).get_message_by_name("M")
    with pytest.raises(codec.Unsupported, match=reason):
        codec.message_layouts(message)


def test_unsupported_message_falls_back_to_cantools(tmp_path):
    """A big-endian torque leaves ACTUATOR_CMD on cantools; nothing else changes."""
    text = codec.DBC_PATH.read_text()
    path = tmp_path / "big_endian.dbc"
    path.write_text(
        text.replace(
            'SG_ Torque1 : 16|16@1- (0.05,0) [-1600|1600] "N.mm" FINGER_DSP',
            'SG_ Torque1 : 23|16@0- (0.05,0) [-1600|1600] "N.mm" FINGER_DSP',
        )
    )
    c = codec.Contract(path)
    assert set(c.fallbacks) == {"ACTUATOR_CMD"}
    assert "big-endian" in c.fallbacks["ACTUATOR_CMD"]
    assert codec.ActuatorCommand not in c.codecs and codec.Encoders in c.codecs
    s, ref = codec.Sender("HOST", c), codec.Sender("HOST", c, oracle=True)
    r = codec.Receiver("FINGER_DSP", c)
    for t1, t2 in [(1.0, -2.0), (5000.0, 3.3), (-1600.0, 1599.975)]:
        frame = codec.ActuatorCommand((t1, t2), (1, 0))
        msg = s.encode(frame)
        assert msg.equals(ref.encode(frame))
        message = c.by_name["ACTUATOR_CMD"]
        assert message.decode(bytes(msg.data))["Torque1"] == min(t1, 1600.0)
        rx = r.receive(msg)
        assert rx.check is codec.Check.OK and rx.frame.torque_nmm[1] == pytest.approx(t2, abs=0.025)
    assert s.clamped == ref.clamped == 1


def test_in_process_bus_talks_to_python_cans_virtual_bus_and_copies():
    from hil_bench.bus.open import BusSpec, InProcessBus, open_bus

    fast = open_bus(BusSpec("virtual", "copy-test"))
    assert isinstance(fast, InProcessBus)
    with fast, can.Bus(interface="virtual", channel="copy-test", ignore_config=True) as plain:
        msg = codec.Sender("HOST").encode(codec.ActuatorCommand((1.0, 2.0)))
        fast.send(msg)
        msg.data[2] ^= 0xFF  # the sender's object changes after sending...
        got = plain.recv(1.0)
        assert got is not None and got.is_rx and got.arbitration_id == msg.arbitration_id
        assert (
            codec.Receiver("FINGER_DSP").receive(got).check is codec.Check.OK
        )  # ...the copy does not
        plain.send(codec.Sender("FINGER_DSP").encode(codec.Encoders((3.0, 4.0), 0)))
        back = fast.recv(1.0)
        assert back is not None and codec.Receiver("HOST").receive(back).check is codec.Check.OK


def test_in_process_bus_queue_keeps_order_wakes_a_waiting_receiver_and_detaches():
    """Its receive queue is a SimpleQueue (cheaper per frame); python-can's semantics stay:
    order, an empty poll is None, a blocking receive wakes on a send from another thread,
    a closed bus no longer collects frames, and a bounded queue is still python-can's."""
    import threading

    from can.interfaces.virtual import channels

    from hil_bench.bus.open import BusSpec, open_bus

    tx = codec.Sender("HOST")
    a = open_bus(BusSpec("virtual", "queue-test"))
    b = open_bus(BusSpec("virtual", "queue-test"))
    sent = [tx.encode(codec.ActuatorCommand((float(i), 0.0))) for i in range(5)]
    for m in sent:
        a.send(m)
    assert [bytes(b.recv(0.0).data) for _ in sent] == [bytes(m.data) for m in sent]  # type: ignore[union-attr]
    assert b.recv(0.0) is None
    late = tx.encode(codec.ActuatorCommand((9.0, 0.0)))
    t = threading.Thread(target=a.send, args=(late,))
    t.start()
    got = b.recv(10.0)
    t.join()
    assert got is not None and bytes(got.data) == bytes(late.data)
    b.shutdown()
    assert len(channels["queue-test"]) == 1  # only a's queue: b's left with it
    a.shutdown()
    bounded = open_bus(BusSpec("virtual", "queue-test", args={"rx_queue_size": 2}))
    with bounded, can.Bus(interface="virtual", channel="queue-test", ignore_config=True) as c:
        c.send(sent[0])
        c.send(sent[1])
        with pytest.raises(can.CanOperationError):  # python-can's bounded queue is full
            c.send(sent[2], timeout=0.001)


def test_an_empty_poll_of_the_in_process_bus_is_none_and_of_a_closed_one_an_error():
    """The empty poll skips ``queue.Empty``, not python-can's open check or its filters."""
    from hil_bench.bus.open import BusSpec, open_bus

    a = open_bus(BusSpec("virtual", "poll-test"))
    b = open_bus(BusSpec("virtual", "poll-test"))
    b.set_filters([{"can_id": 0x7FF, "can_mask": 0x7FF, "extended": False}])
    a.send(codec.Sender("HOST").encode(codec.ActuatorCommand((1.0, 2.0))))
    assert b.recv(0.0) is None  # filtered out in software, as by python-can
    assert b.recv(0.0) is None  # and then empty
    b.shutdown()
    with pytest.raises(can.CanOperationError):
        b.recv(0.0)
    a.shutdown()


def test_copy_message_copies_every_slot_of_can_message_and_never_shares_the_data():
    """The copy sets ``can.Message``'s slots one by one: a slot python-can adds must fail here."""
    from hil_bench.bus.message import copy_message

    slots = [s for s in can.Message.__slots__ if s != "__weakref__"]
    msg = can.Message(
        timestamp=12.5,
        arbitration_id=0x1ABCDE,
        is_extended_id=True,
        channel="c",
        data=bytearray(b"\x01\x02\x03"),
        is_fd=True,
        is_rx=False,
        bitrate_switch=True,
        error_state_indicator=True,
    )
    copy = copy_message(msg)
    assert type(copy) is can.Message
    assert {s: getattr(copy, s) for s in slots} == {s: getattr(msg, s) for s in slots}
    assert copy.data is not msg.data and isinstance(copy.data, bytearray)
    changed = copy_message(msg, timestamp=1.0, channel="d", data=b"\x09" * 5, is_rx=True)
    assert (changed.timestamp, changed.channel, bytes(changed.data), changed.dlc) == (
        1.0,
        "d",
        b"\x09" * 5,
        5,
    )
    assert changed.is_rx and msg.data == bytearray(b"\x01\x02\x03")


def test_a_poll_of_the_in_process_bus_logs_the_frame_as_python_can_does(caplog):
    """A poll skips python-can's deadline loop, not its log of every frame received."""
    from hil_bench.bus.open import BusSpec, open_bus

    a = open_bus(BusSpec("virtual", "log-test"))
    b = open_bus(BusSpec("virtual", "log-test"))
    with a, b, caplog.at_level(b.RECV_LOGGING_LEVEL, logger="can"):
        a.send(codec.Sender("HOST").encode(codec.ActuatorCommand((1.0, 2.0))))
        got = b.recv(0.0)
        assert got is not None and b.recv(0.0) is None
    assert [r.getMessage() for r in caplog.records if "Received" in r.getMessage()] == [
        f"Received: {got}"
    ]


def test_counting_a_frame_check_runs_no_python_code():
    """A receiver counts every frame by its ``Check`` (1 kHz): Enum's own hash is a Python
    method, which the profiler sees as a call; the identity hash is C, and keys stay equal
    only to themselves."""
    checks = list(codec.Check)
    counts = dict.fromkeys(checks, 0)
    calls: list[str] = []

    def profile(frame, event, arg):  # type: ignore[no-untyped-def]
        if event == "call":
            calls.append(frame.f_code.co_name)

    sys.setprofile(profile)
    try:
        for check in checks:
            counts[check] += 1
    finally:
        sys.setprofile(None)
    assert calls == []
    assert all(n == 1 for n in counts.values())
    assert len({*codec.Check, *codec.Check}) == len(codec.Check)
    assert codec.Check("ok") is codec.Check.OK and codec.Check.OK != "ok"

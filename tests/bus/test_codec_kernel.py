"""The compiled codec (hil_bench/bus/_codecc.c) against its reference, the Python fast path.

Frame by frame: the same ``can.Message`` (or the same exception, type and text) and the same
clamp counts and alive counters for any field values, in range or far beyond (NaN, ±inf,
huge ints, numpy scalars, wrong types); the same ``Received`` (check, frame with its types,
lost, timestamp), counts and receive counters for any id, length, flags and payload,
corrupted CRCs and counters included. These pass on an install without the extension (they
skip), but ``test_this_install_built_the_compiled_codec`` fails where a compiler was there
and the build still fell back.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import os
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from budgets import examples
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from kernel_runs import compiler_here, one_clear_line, python_with, scenario_digest

from hil_bench.bus import codec
from hil_bench.bus.e2e import crc8
from hil_bench.bus.message import classic_message, classic_slots, message_slots
from hil_bench.core.kernel_choice import CODEC_KERNEL_ENV, PLANT_KERNEL_ENV

BUILT = importlib.util.find_spec("hil_bench.bus._codecc") is not None
needs_c = pytest.mark.skipif(not BUILT, reason="hil_bench.bus._codecc is not built here")
SENDER_OF = {t: next(iter(codec.contract().by_name[t.MESSAGE].senders)) for t in codec.FRAME_TYPES}
RECEIVER_OF = {t: "HOST" if n == "FINGER_DSP" else "FINGER_DSP" for t, n in SENDER_OF.items()}

# -- field values, in range and far beyond -------------------------------------------------

huge_int = st.integers(-(2**70), 2**70)
floats = st.one_of(
    st.floats(),  # NaN, ±inf, subnormals, 1e308
    st.floats(-9000, 9000),
    st.integers(-64000, 64000).map(lambda r: (r + 0.5) * 0.05),  # torque half-steps
    st.integers(-(2**23), 2**23).map(lambda r: (r + 0.5) * 0.001),  # angle half-steps
)
odd = st.one_of(  # types the C table does not cover: the field's Python closure packs them
    st.floats(-9000, 9000).map(np.float64),
    st.integers(-100, 100).map(np.int64),
    st.booleans(),
    st.just(None),
    st.just("7"),
)
number = st.one_of(floats, huge_int, st.integers(-(2**53) - 2, 2**53 + 2), odd)
integer = st.one_of(huge_int, st.integers(-3, 70000), floats, odd)


def pair_of(item: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    return st.one_of(
        st.tuples(item, item),
        st.tuples(item, item),
        st.lists(item, min_size=2, max_size=2),
        st.tuples(item, item, item),
    )


def enum_or_int(kind: type) -> st.SearchStrategy[Any]:
    return st.one_of(st.sampled_from(list(kind)), integer)


FIELDS: dict[type, st.SearchStrategy[Any]] = {
    codec.ActuatorCommand: st.builds(
        codec.ActuatorCommand, pair_of(number), pair_of(integer), integer
    ),
    codec.Encoders: st.builds(codec.Encoders, pair_of(number), integer, integer),
    codec.JointTorques: st.builds(
        codec.JointTorques,
        pair_of(number),
        st.one_of(st.integers(0, 15).map(codec.SensorStatus), integer),
        integer,
        integer,
    ),
    codec.DspStatus: st.builds(
        codec.DspStatus,
        enum_or_int(codec.DspState),
        st.one_of(st.integers(0, 31).map(codec.Fault), integer),
        integer,
        integer,
        integer,
    ),
    codec.DspControl: st.builds(codec.DspControl, enum_or_int(codec.DspRequest)),
}
forced_counter = st.one_of(st.none(), st.none(), huge_int, st.integers(-50, 50).map(np.int64))


def _outcome(send: Any, frame: Any, counter: Any) -> tuple[Any, ...]:
    try:
        msg = send(frame, counter=counter) if counter is not None else send(frame)
    except Exception as exc:
        return ("raised", type(exc), str(exc))
    return ("sent", msg, bytes(msg.data), type(msg.data))


@needs_c
@pytest.mark.parametrize("frame_type", codec.FRAME_TYPES, ids=lambda t: t.MESSAGE)
@examples(1000)
def test_c_encode_is_the_fast_path_frame_for_frame(frame_type: type, max_examples: int) -> None:
    """Same message or same exception, same clamp count, same alive counters."""

    @settings(max_examples=max_examples, deadline=None)
    @given(frames=st.lists(FIELDS[frame_type], min_size=1, max_size=4), data=st.data())
    def check(frames: list[Any], data: st.DataObject) -> None:
        node = SENDER_OF[frame_type]
        c_tx = codec.Sender(node, kernel="c")
        py_tx = codec.Sender(node, kernel="python")
        assert (c_tx.kernel, py_tx.kernel) == ("c", "python")
        for frame in frames:
            forced = data.draw(forced_counter)
            a, b = _outcome(c_tx.encode, frame, forced), _outcome(py_tx.encode, frame, forced)
            assert a[0] == b[0] and a[2:] == b[2:], (frame, forced, a, b)
            if a[0] == "sent":
                assert a[1].equals(b[1]), (a[1], b[1])
            assert c_tx.clamped == py_tx.clamped, frame
            assert c_tx._counters == py_tx._counters

    check()


# -- the encoded message: python-can's constructor's object, slot for slot ----------------

#: Every slot of ``can.Message`` and its bases, found here independently of message.py.
MESSAGE_SLOTS = sorted(
    {
        name
        for cls in can.Message.__mro__
        for name in getattr(cls, "__slots__", ())
        if name not in ("__weakref__", "__dict__")
    }
)


def slot_values(msg: can.Message) -> dict[str, tuple[type, Any]]:
    """Each slot's type and value (a slot left unset raises ``AttributeError``)."""
    return {name: (type(getattr(msg, name)), getattr(msg, name)) for name in MESSAGE_SLOTS}


def constructed(msg: can.Message) -> can.Message:
    """What the codec's encoders built before: python-can's constructor, bytes data."""
    return can.Message(
        arbitration_id=msg.arbitration_id, data=bytes(msg.data), is_extended_id=False, is_fd=False
    )


def test_the_builders_know_every_slot_python_can_declares() -> None:
    assert sorted(message_slots()) == MESSAGE_SLOTS and "timestamp" in MESSAGE_SLOTS
    fixed, varying = classic_slots()
    assert len(fixed) + len(varying) == len(MESSAGE_SLOTS)


@examples(500)
def test_classic_message_is_the_constructors_message_for_any_id_and_payload(
    max_examples: int,
) -> None:
    """Every slot, with its type (data a new ``bytearray``), for any standard id and DLC."""

    @settings(max_examples=max_examples, deadline=None)
    @given(fid=st.integers(0, 0x7FF), payload=st.binary(max_size=8))
    def check(fid: int, payload: bytes) -> None:
        msg = classic_message(arbitration_id=fid, data=payload)
        assert type(msg) is can.Message
        assert slot_values(msg) == slot_values(constructed(msg))

    check()


@st.composite
def bus_frames(draw: st.DrawFn, frame_type: type) -> Any:
    """Any frame the bus can carry: a drawn payload decoded (the enum codes it has)."""
    length = int(codec.contract().by_name[frame_type.MESSAGE].length)
    x = draw(st.integers(0, 2 ** (8 * length) - 1))
    try:
        return codec.contract().codecs[frame_type].unpack(x, 0)
    except ValueError:  # a code with no member
        assume(False)


@pytest.mark.parametrize("kernel", [pytest.param("c", marks=needs_c), "python"])
@pytest.mark.parametrize("frame_type", codec.FRAME_TYPES, ids=lambda t: t.MESSAGE)
@examples(300)
def test_both_encoders_build_the_constructors_message_slot_for_slot(
    kernel: str, frame_type: type, max_examples: int
) -> None:
    """The message each kernel builds without ``can.Message.__init__`` is the one the
    constructor builds from its id and payload: every slot, value and type."""

    @settings(
        max_examples=max_examples,
        deadline=None,
        suppress_health_check=[HealthCheck.filter_too_much],
    )
    @given(frame=bus_frames(frame_type))
    def check(frame: Any) -> None:
        tx = codec.Sender(SENDER_OF[frame_type], kernel=kernel)
        assert tx.kernel == kernel
        msg = tx.encode(frame)
        assert type(msg) is can.Message and msg.arbitration_id == tx.contract.frame_id(frame_type)
        assert slot_values(msg) == slot_values(constructed(msg))
        assert msg.data is not tx.encode(frame).data  # a new bytearray for every frame

    check()


@needs_c
@pytest.mark.parametrize(
    "slots",
    [
        ((("not a descriptor", 0),), classic_slots()[1]),
        (classic_slots()[0], classic_slots()[1][:2]),
        (classic_slots()[0], ("arbitration_id", "dlc", "data")),
    ],
    ids=["fixed", "too-few", "varying"],
)
def test_the_c_encoder_refuses_slots_that_are_no_member_descriptors(slots: Any) -> None:
    """C sets slots through the descriptors it is given: anything else fails at once."""
    from hil_bench.bus import _codecc  # type: ignore[attr-defined]

    with pytest.raises((TypeError, ValueError), match="_codecc"):
        _codecc.Tx((), {}, None, can.Message, slots, None)


# -- receiving: any id, length, flags and payload ------------------------------------------

IDS = sorted(m.frame_id for m in codec.contract().db.messages)


@st.composite
def messages(draw: st.DrawFn, frame_type: type) -> can.Message:
    c = codec.contract()
    message = c.by_name[frame_type.MESSAGE]
    fid = draw(st.one_of(st.just(message.frame_id), st.sampled_from(IDS), st.integers(0, 0x7FF)))
    length = c.by_id[fid].length if fid in c.by_id else 8
    length = draw(st.one_of(st.just(length), st.integers(0, 9)))
    payload = bytearray(draw(st.binary(min_size=length, max_size=length)))
    how = draw(st.sampled_from(["crc", "crc", "crc", "raw", "crc+1", "counter"]))
    if len(payload) >= 2 and fid in c.data_id and how != "raw":
        if how == "counter":  # a valid CRC for a counter the payload does not carry
            payload[0] = c.crc(fid, payload, (payload[1] + 1) & 0xF)
        else:
            payload[0] = (c.crc(fid, payload, payload[1] & 0xF) + (how == "crc+1")) & 0xFF
    flags = draw(st.sampled_from([(), (), (), (), ("is_extended_id",), ("is_remote_frame",)]))
    flags += draw(st.sampled_from([(), (), (), (), ("is_error_frame",), ("is_fd",)]))
    data: Any = payload if draw(st.integers(0, 9)) else bytes(payload)
    msg = can.Message(
        arbitration_id=fid,
        data=data,
        is_extended_id="is_extended_id" in flags,
        is_remote_frame="is_remote_frame" in flags,
        is_error_frame="is_error_frame" in flags,
        is_fd="is_fd" in flags,
        timestamp=draw(st.floats(0, 1e6)),
    )
    if isinstance(data, bytes):
        msg.data = data  # bytes rather than python-can's bytearray: C reads both
    return msg


@st.composite
def streams(draw: st.DrawFn, frame_type: type) -> list[can.Message]:
    """Valid frames of this type with counters in and out of order, and junk between them."""
    node = SENDER_OF[frame_type]
    tx = codec.Sender(node)
    out = []
    for _ in range(draw(st.integers(1, 14))):
        if draw(st.booleans()):
            out.append(draw(messages(frame_type)))
            continue
        frame = draw(FIELDS[frame_type])
        forced = draw(st.one_of(st.none(), st.none(), st.integers(0, 15)))
        try:
            out.append(tx.encode(frame, counter=forced))
        except Exception:
            continue
    return out


@needs_c
@pytest.mark.parametrize("frame_type", codec.FRAME_TYPES, ids=lambda t: t.MESSAGE)
@examples(1000)
def test_c_receive_is_the_fast_path_frame_for_frame(frame_type: type, max_examples: int) -> None:
    """Same ``Received`` (types and repr too), counts and receive counters."""

    @settings(max_examples=max_examples, deadline=None)
    @given(msgs=streams(frame_type), gap=st.integers(1, 15), data=st.data())
    def check(msgs: list[can.Message], gap: int, data: st.DataObject) -> None:
        for node in ("HOST", "FINGER_DSP"):
            c_rx = codec.Receiver(node, max_counter_gap=gap, kernel="c")
            py_rx = codec.Receiver(node, max_counter_gap=gap, kernel="python")
            assert (c_rx.kernel, py_rx.kernel) == ("c", "python")
            for msg in msgs:
                if data.draw(st.integers(0, 20)) == 0:
                    c_rx.resync()
                    py_rx.resync()
                a, b = c_rx.receive(msg), py_rx.receive(msg)
                assert a == b, msg
                assert repr(a) == repr(b)  # float vs int, enum members, -0.0
                assert type(a) is type(b) and type(a.frame) is type(b.frame)
                assert hash(a) == hash(b)
            assert c_rx.counts == py_rx.counts
            assert c_rx._last == py_rx._last

    check()


@needs_c
def test_a_changed_counter_gap_reaches_the_c_receiver() -> None:
    tx = codec.Sender("FINGER_DSP")
    msgs = [tx.encode(codec.Encoders((1.0, 2.0), i), counter=2 * i) for i in range(4)]
    for gap, check in [(1, codec.Check.SKIPPED_COUNTER), (2, codec.Check.OK)]:
        for kernel in ("c", "python"):
            rx = codec.Receiver("HOST", kernel=kernel)
            rx.max_counter_gap = gap
            got = [rx.receive(m) for m in msgs]
            assert [r.check for r in got[1:]] == [check] * 3, kernel
            assert rx.max_counter_gap == gap


@needs_c
def test_the_c_crc_is_crc8_autosar() -> None:
    from hil_bench.bus import _codecc

    rng = np.random.default_rng(7)
    for n in range(0, 12):
        for _ in range(200):
            data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
            assert _codecc.crc8(data) == crc8(data)


@needs_c
def test_a_message_c_refuses_is_packed_by_the_python_path_from_c(tmp_path: Path) -> None:
    """ACTUATOR_CMD big-endian (the oracle's) and ENCODERS with an integer scale (the fast
    path's, which C refuses): the same bytes and frames as the Python kernel."""
    text = codec.DBC_PATH.read_text()
    text = text.replace(
        'SG_ Torque1 : 16|16@1- (0.05,0) [-1600|1600] "N.mm" FINGER_DSP',
        'SG_ Torque1 : 23|16@0- (0.05,0) [-1600|1600] "N.mm" FINGER_DSP',
    ).replace(
        'SG_ Angle1 : 16|24@1- (0.001,0) [-8000|8000] "deg" HOST',
        'SG_ Angle1 : 16|24@1- (1,0.5) [-8000|8000] "deg" HOST',
    )
    path = tmp_path / "odd.dbc"
    path.write_text(text)
    c = codec.Contract(path)
    assert set(c.fallbacks) == {"ACTUATOR_CMD"} and codec.Encoders in c.codecs
    fid = c.frame_id(codec.Encoders)
    with pytest.raises(codec.Unsupported, match="scale 1"):
        codec._field_tables(c.codecs[codec.Encoders], c.ids[fid])
    cases = [
        ("HOST", "FINGER_DSP", codec.ActuatorCommand((5000.0, 1.25), (1, 0))),
        ("FINGER_DSP", "HOST", codec.Encoders((12.5, -9000.0), 3)),
        ("FINGER_DSP", "HOST", codec.Encoders((-7.5, 2.5), 4)),
    ]
    c_rx = {n: codec.Receiver(n, c, kernel="c") for n in ("HOST", "FINGER_DSP")}
    py_rx = {n: codec.Receiver(n, c, kernel="python") for n in ("HOST", "FINGER_DSP")}
    c_tx = {n: codec.Sender(n, c, kernel="c") for n in ("HOST", "FINGER_DSP")}
    py_tx = {n: codec.Sender(n, c, kernel="python") for n in ("HOST", "FINGER_DSP")}
    for tx, rx, frame in cases:
        a, b = c_tx[tx].encode(frame), py_tx[tx].encode(frame)
        assert a.equals(b)
        got, ref = c_rx[rx].receive(a), py_rx[rx].receive(b)
        assert got.check is codec.Check.OK and repr(got) == repr(ref)
    assert c_tx["HOST"].clamped == py_tx["HOST"].clamped == 1
    assert c_tx["FINGER_DSP"].clamped == py_tx["FINGER_DSP"].clamped == 1


#: The packaged DBC has no offsets, no negative scale and adjacent flag bits; this one has.
_ODD_LAYOUT = [
    (
        'SG_ Angle1 : 16|24@1- (0.001,0) [-8000|8000] "deg" HOST',
        'SG_ Angle1 : 16|24@1- (0.001,0.5) [-8000|8000] "deg" HOST',
    ),
    (
        'SG_ Torque2 : 32|16@1- (0.05,0) [-1600|1600] "N.mm" HOST',
        'SG_ Torque2 : 32|16@1- (-0.05,10) [-1590|1610] "N.mm" HOST',
    ),
    (
        'SG_ Sensor2Fault : 49|1@1+ (1,0) [0|1] "" HOST',
        'SG_ Sensor2Fault : 54|1@1+ (1,0) [0|1] "" HOST',
    ),
    (
        'SG_ RejectedFrames : 24|16@1+ (1,0) [0|65535] "frames" HOST',
        'SG_ RejectedFrames : 24|15@1+ (1,0) [0|32767] "frames" HOST',
    ),
]


@pytest.fixture(scope="module")
def odd_contract(tmp_path_factory: pytest.TempPathFactory) -> codec.Contract:
    text = codec.DBC_PATH.read_text()
    for old, new in _ODD_LAYOUT:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("dbc") / "odd_layout.dbc"
    path.write_text(text)
    c = codec.Contract(path)
    assert c.fallbacks == {}
    return c


@needs_c
@pytest.mark.parametrize(
    "frame_type", [codec.Encoders, codec.JointTorques, codec.DspStatus], ids=lambda t: t.MESSAGE
)
@examples(500)
def test_c_matches_python_on_offsets_negative_scales_and_scattered_bits(
    odd_contract: codec.Contract, frame_type: type, max_examples: int
) -> None:
    c = odd_contract

    @settings(max_examples=max_examples, deadline=None)
    @given(frame=FIELDS[frame_type], payloads=st.lists(st.binary(min_size=8, max_size=8)))
    def check(frame: Any, payloads: list[bytes]) -> None:
        c_tx, py_tx = (codec.Sender("FINGER_DSP", c, kernel=k) for k in ("c", "python"))
        a, b = _outcome(c_tx.encode, frame, None), _outcome(py_tx.encode, frame, None)
        assert a[0] == b[0] and a[2:] == b[2:], (frame, a, b)
        assert c_tx.clamped == py_tx.clamped
        fid = c.frame_id(frame_type)
        length = c.by_id[fid].length
        msgs = [a[1]] if a[0] == "sent" else []
        for raw in payloads:
            data = bytearray(raw[:length])
            data[0] = c.crc(fid, data, data[1] & 0xF)
            msgs.append(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        c_rx, py_rx = (
            codec.Receiver("HOST", c, max_counter_gap=15, kernel=k) for k in ("c", "python")
        )
        for msg in msgs:
            got, ref = c_rx.receive(msg), py_rx.receive(msg)
            assert got == ref and repr(got) == repr(ref)

    check()


def test_only_plain_slotted_dataclasses_are_filled_slot_by_slot() -> None:
    """C fills an object's slots instead of calling its class only where ``__init__`` would
    do nothing else; the frames and ``Received`` qualify."""
    for cls in (*codec.FRAME_TYPES, codec.Received):
        slots = codec._descriptors(cls)
        assert slots is not None and len(slots) == len(dataclasses.fields(cls)), cls

    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        x: int

        def __post_init__(self) -> None:
            raise ValueError

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        x: int

    @dataclasses.dataclass(frozen=True, slots=True)
    class Derived:
        x: int
        y: int = dataclasses.field(init=False, default=0)

    @dataclasses.dataclass(frozen=True, slots=True)
    class OwnInit:
        x: int

        def __init__(self, x: int) -> None:
            object.__setattr__(self, "x", abs(x))

    for cls in (Checked, NoSlots, Derived, OwnInit):
        assert codec._descriptors(cls) is None, cls


# -- the kernel choice, seen from outside ---------------------------------------------------


@pytest.mark.skipif(not compiler_here(), reason="no C compiler or Python headers here")
def test_this_install_built_the_compiled_codec() -> None:
    """With a compiler the install builds the kernel (the Extension is optional, so a broken
    build would otherwise pass unnoticed), and Sender and Receiver run it unless forced off."""
    assert BUILT
    forced = os.environ.get(CODEC_KERNEL_ENV, "").strip().lower() == "python"
    expected = "python" if forced else "c"
    assert expected == codec.CODEC_KERNEL
    assert codec.Sender("HOST").kernel == codec.Receiver("HOST").kernel == expected
    assert codec.Sender("HOST", oracle=True).kernel == "python"


@needs_c
@pytest.mark.slow
@pytest.mark.crossprocess
def test_paper_scenario_trace_and_metrics_are_the_same_with_either_codec() -> None:
    """The whole paper scenario (3 s lock-step), Python codec vs C: identical trace, report
    metrics and frame counts, and the report says which codec ran."""
    py, c = scenario_digest(CODEC_KERNEL_ENV, "python"), scenario_digest(CODEC_KERNEL_ENV, "c")
    assert (py["codec"], py["report_codec"]) == ("python", "python")
    assert (c["codec"], c["report_codec"]) == ("c", "c")
    assert py["rows"] == c["rows"] == 3000
    assert c["frames"] == py["frames"] and c["frames"][0] > 0
    assert c["digest"] == py["digest"]


@pytest.mark.crossprocess
@pytest.mark.parametrize("value", ["fortran", "C++"])
@pytest.mark.parametrize(
    "front_end",
    [("-m", "hil_bench", "list"), ("-m", "hil_bench.run.emulator_entry", "--help")],
    ids=["hil-bench", "firmware-emulator"],
)
@pytest.mark.parametrize("variable", [PLANT_KERNEL_ENV, CODEC_KERNEL_ENV])
def test_a_bad_kernel_name_is_one_clear_line(
    variable: str, value: str, front_end: tuple[str, ...]
) -> None:
    """Both kernels' variables, both console scripts (``firmware-emulator`` is
    ``emulator_entry:entry``)."""
    line = one_clear_line(variable, value, *front_end)
    assert variable in line and "expected c, python or auto" in line


@needs_c
def test_the_forced_kernels_are_the_ones_that_run() -> None:
    code = "from hil_bench.bus import codec; print(codec.CODEC_KERNEL, codec.Sender('HOST').kernel)"
    for kernel, expected in [("python", "python python"), ("c", "c c"), ("auto", "c c")]:
        done = python_with(CODEC_KERNEL_ENV, kernel, "-c", code)
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == expected.split(), kernel

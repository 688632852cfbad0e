"""The typed codec for the finger bus: frames <-> CAN messages, counters and CRC.

This is the only module that packs raw bytes; host and emulator both use it,
so the DBC stays the single contract between them (as it would be between a
host PC and real firmware). A ``Sender`` owns the transmit counters; a
``Receiver`` owns the receive counters and classifies every frame. Neither
ever raises on bad input from the bus: a bad frame is a status, not an
exception, so garbage on the bus cannot crash either side.

Each frame's mapping is declared once, in ``hil_bench.bus.frames.SPECS``;
``Contract`` binds every spec to its DBC message and derives two codecs:

- the fast path (``FrameCodec``): closures, built once per field, that do
  cantools' arithmetic on one Python ``int`` (``round((v - offset) / scale)``
  with Python's round-half-even, masked and shifted; decoding shifts, masks,
  sign-extends and computes ``raw * scale + offset``). cantools'
  ``Message.encode``/``decode`` cost 5-8 µs a frame (signal dicts, range
  checks, bitstruct), and the lock-step loop handles six frames per 1 ms
  cycle against a 100 µs budget;
- the oracle (``CantoolsOracle``): the same spec fed through cantools'
  ``Message.encode``/``decode``. The tests compare the two byte for byte; a
  message with a DBC feature the fast path cannot reproduce exactly
  (big-endian, float or multiplexed signals, a conversion other than identity
  or linear) is served by the oracle (``Contract.fallbacks`` says why), so the
  fast path cannot silently mis-pack.

A third, compiled, path runs ``Sender.encode`` and ``Receiver.receive`` whole in C
(``_codecc.c``) when it was built: ``CODEC_KERNEL`` is ``"c"``, and
``HIL_BENCH_CODEC_KERNEL=python`` forces the fast path (``hil_bench.core.kernel_choice``).
The C code knows no DBC: ``_plan_table`` hands it each message's layouts, derived once
from the fast path's, with the fast path's closures for values of a type the table does not
cover (a numpy scalar, a list for a pair); what C cannot do exactly (a signal of more than
62 bits, an integer scale) it refuses, and that message is packed by the fast path, called
from C. The fast path is its reference, frame by frame (tests/bus/test_codec_kernel.py).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import operator
import types
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from hil_bench.bus.dbctable import (
    DbcTable,
    MessageInfo,
    SignalLayout,
    Unsupported,
    load_table,
    message_layouts,
    signal_layout,
)
from hil_bench.bus.e2e import COUNTER_SIGNAL, CRC_SIGNAL, crc8, profile2_crc
from hil_bench.bus.frames import (
    FAULT_NAMES,
    FRAME_TYPES,
    SPEC_BY_TYPE,
    SPECS,
    ActuatorCommand,
    Check,
    DspControl,
    DspRequest,
    DspState,
    DspStatus,
    Encoders,
    Fault,
    FieldMap,
    Frame,
    FrameSpec,
    JointTorques,
    Pair,
    Received,
    Rule,
    SensorStatus,
    fault_names,
)
from hil_bench.bus.message import classic_message, classic_slots
from hil_bench.core.kernel_choice import load_codec_kernel
from hil_bench.core.shipped import DBC_PATH

if TYPE_CHECKING:
    import cantools

__all__ = [
    "CODEC_KERNEL",
    "DBC_PATH",
    "FAULT_NAMES",
    "FRAME_TYPES",
    "SPECS",
    "ActuatorCommand",
    "CantoolsOracle",
    "Check",
    "Contract",
    "DspControl",
    "DspRequest",
    "DspState",
    "DspStatus",
    "Encoders",
    "Fault",
    "Frame",
    "FrameCodec",
    "FrameSpec",
    "JointTorques",
    "Pair",
    "Received",
    "Receiver",
    "Sender",
    "SensorStatus",
    "SignalLayout",
    "Unsupported",
    "contract",
    "fault_names",
    "message_layouts",
    "signal_layout",
]


# ``SignalLayout``, ``signal_layout``, ``message_layouts`` and ``Unsupported`` live in
# ``hil_bench.bus.dbctable``, which caches the layouts; they are this module's names too.


def _range(lay: SignalLayout) -> tuple[float, float]:
    lo = lay.minimum if lay.minimum is not None else float("-inf")
    hi = lay.maximum if lay.maximum is not None else float("inf")
    return float(lo), float(hi)


def _check_rule(spec: FrameSpec, fm: FieldMap, lay: SignalLayout) -> None:
    """Refuse a rule the fast path would get wrong for this signal."""
    where = f"{spec.message}.{lay.name}"
    if fm.rule is Rule.CLAMP:
        if lay.minimum is None or lay.maximum is None:
            raise Unsupported(f"{where}: clamped but has no DBC range")
        lo, hi = _range(lay)
        if not (lay.raw_fits(lay.to_raw(lo)) and lay.raw_fits(lay.to_raw(hi))):
            raise Unsupported(f"{where}: DBC range wider than the raw width")
    elif lay.linear or (fm.rule is not Rule.EXACT and lay.signed):
        raise Unsupported(f"{where}: rule {fm.rule.value} needs an unsigned integer signal")


# -- the mapping, as values: what the oracle hands cantools -----------------------------


def signal_values(
    spec: FrameSpec, layouts: Mapping[str, SignalLayout], frame: Frame, sender: Sender
) -> dict[str, Any]:
    """The physical value of every mapped signal of ``frame``, after the spec's rules.

    Clamps are counted in ``sender.clamped``. This is what the oracle hands
    cantools; the fast path computes the same values inline.
    """
    out: dict[str, Any] = {}
    for fm in spec.fields:
        value = getattr(frame, fm.field)
        if fm.shape == "bits":
            flags = int(value)
            for i, name in enumerate(fm.signals):
                out[name] = (flags >> i) & 1
            continue
        items = (value,) if fm.shape == "scalar" else (value[0], value[1])
        for name, v in zip(fm.signals, items, strict=True):
            lay = layouts[name]
            if fm.rule is Rule.CLAMP:
                lo, hi = _range(lay)
                if v < lo or v > hi:
                    sender.clamped += 1
                    v = lo if v < lo else hi
                out[name] = v
            elif fm.rule is Rule.WRAP:
                out[name] = int(v & lay.mask)
            elif fm.rule is Rule.SATURATE:
                out[name] = min(max(int(v), 0), lay.mask)
            else:
                out[name] = int(v)
    return out


def frame_from_values(spec: FrameSpec, values: Mapping[str, Any], counter: int) -> Frame:
    """The frame whose mapped signals have ``values`` (raises ``ValueError`` for a bad code)."""
    args: list[Any] = []
    for fm in spec.fields:
        if fm.shape == "bits":
            flags = 0
            for i, name in enumerate(fm.signals):
                flags |= int(values[name]) << i
            args.append(fm.kind(flags))
        elif fm.shape == "pair":
            args.append(tuple(fm.kind(values[name]) for name in fm.signals))
        else:
            args.append(fm.kind(values[fm.signals[0]]))
    make: Callable[..., Frame] = spec.frame_type
    return make(*args, counter)


def _oracle_layouts(message: cantools.database.can.Message) -> dict[str, SignalLayout]:
    """The widths and ranges ``signal_values`` needs, for any message cantools loads."""
    return {
        s.name: SignalLayout(
            s.name,
            int(s.start),
            int(s.length),
            bool(s.is_signed),
            False,
            1,
            0,
            s.minimum,
            s.maximum,
        )
        for s in message.signals
    }


class CantoolsOracle:
    """The reference codec: each spec's signal values through cantools' ``encode``/``decode``.

    Tests compare the fast path against it byte for byte and value for value;
    ``Sender(..., oracle=True)`` and ``Receiver(..., oracle=True)`` use it for
    every frame, and the fast path falls back on it for a message it cannot
    reproduce exactly. It is slower than the fast path, not less right.
    """

    def __init__(self, contract_: Contract) -> None:
        self.contract = contract_
        self._layouts: dict[str, dict[str, SignalLayout]] = {}

    def payload(self, frame: Frame, counter: int, sender: Sender) -> int:
        """The payload of ``frame`` as a little-endian int, CRC byte left zero."""
        spec = SPEC_BY_TYPE[type(frame)]
        message = self.contract.by_name[spec.message]
        layouts = self._layouts.get(spec.message)
        if layouts is None:
            layouts = self._layouts[spec.message] = _oracle_layouts(message)
        values = signal_values(spec, layouts, frame, sender)
        values[CRC_SIGNAL[0]] = 0
        values[COUNTER_SIGNAL[0]] = counter
        return int.from_bytes(message.encode(values, scaling=True, strict=False), "little")

    def frame(self, frame_type: type[Frame], payload: bytes, counter: int) -> Frame:
        """Decode a payload of ``frame_type``'s message (raises if it is no valid frame)."""
        spec = SPEC_BY_TYPE[frame_type]
        message = self.contract.by_name[spec.message]
        values = message.decode(payload, decode_choices=False, scaling=True)
        return frame_from_values(spec, values, counter)  # type: ignore[arg-type]


# -- the fast path, derived from the same specs -------------------------------------------

#: ``pack(sender, field value) -> the field's bits in the payload int``.
_FieldPack = Callable[[Any, Any], int]
#: ``unpack(payload int) -> field value``.
_FieldUnpack = Callable[[int], Any]
#: A frame's packers: (field getter, field packer) in field order.
_Packs = tuple[tuple[Callable[[Any], Any], _FieldPack], ...]


def _members(kind: type) -> Callable[[int], Any]:
    """``kind(raw)`` through a table (a dict lookup is 10× faster than an enum call)."""
    if kind is int or kind is float:
        return kind
    table: dict[int, Any] = {}

    def member(raw: int) -> Any:
        m = table.get(raw)
        if m is None:
            m = table[raw] = kind(raw)  # raises ValueError for a value with no member
        return m

    return member


def _clamp_pack(a: SignalLayout, b: SignalLayout | None) -> _FieldPack:
    """Clamp to the DBC range (counted), then round as cantools does; one signal or a pair."""
    lo0, hi0 = _range(a)
    s0, o0, m0, st0 = a.scale, a.offset, a.mask, a.start
    if b is None:

        def pack1(sender: Any, v: Any) -> int:
            if v < lo0:
                v = lo0
                sender.clamped += 1
            elif v > hi0:
                v = hi0
                sender.clamped += 1
            raw: int = round((v - o0) / s0)
            return (raw & m0) << st0

        return pack1
    lo1, hi1 = _range(b)
    s1, o1, m1, st1 = b.scale, b.offset, b.mask, b.start

    def pack2(sender: Any, pair_: Any) -> int:
        v, w = pair_
        if v < lo0:
            v = lo0
            sender.clamped += 1
        elif v > hi0:
            v = hi0
            sender.clamped += 1
        if w < lo1:
            w = lo1
            sender.clamped += 1
        elif w > hi1:
            w = hi1
            sender.clamped += 1
        r0: int = round((v - o0) / s0)
        r1: int = round((w - o1) / s1)
        return (r0 & m0) << st0 | (r1 & m1) << st1

    return pack2


def _int_pack(rule: Rule, a: SignalLayout) -> _FieldPack:
    """One integer signal's bits, in place, after ``rule``."""
    mask, half, length, name, st = a.mask, a.half, a.length, a.name, a.start
    if rule is Rule.WRAP:
        return lambda sender, v: int(v & mask) << st
    if rule is Rule.SATURATE:
        return lambda sender, v: min(max(int(v), 0), mask) << st

    def exact(sender: Any, v: Any) -> int:
        raw = int(v)
        if (raw + half) >> length:
            raise OverflowError(f"signal {name}: raw value {raw} out of range")
        return (raw & mask) << st

    return exact


def _field_pack(fm: FieldMap, lays: tuple[SignalLayout, ...]) -> _FieldPack:
    if fm.rule is Rule.CLAMP:
        return _clamp_pack(lays[0], lays[1] if fm.shape == "pair" else None)
    if fm.shape == "bits":
        starts = tuple(lay.start for lay in lays)
        if starts == tuple(range(starts[0], starts[0] + len(starts))):  # adjacent bits
            first, mask = starts[0], (1 << len(starts)) - 1
            return lambda sender, v: (int(v) & mask) << first

        def scatter(sender: Any, v: Any) -> int:
            flags, out = int(v), 0
            for i, start in enumerate(starts):
                out |= ((flags >> i) & 1) << start
            return out

        return scatter
    if fm.shape == "scalar":
        return _int_pack(fm.rule, lays[0])
    if fm.rule is Rule.WRAP:  # the common pair, in one closure
        m0, st0, m1, st1 = lays[0].mask, lays[0].start, lays[1].mask, lays[1].start
        return lambda sender, v: int(v[0] & m0) << st0 | int(v[1] & m1) << st1
    f0, f1 = _int_pack(fm.rule, lays[0]), _int_pack(fm.rule, lays[1])
    return lambda sender, v: f0(sender, v[0]) | f1(sender, v[1])


def _field_unpack(fm: FieldMap, lays: tuple[SignalLayout, ...], length: int) -> _FieldUnpack:
    if fm.shape == "bits":
        starts = tuple(lay.start for lay in lays)
        member = _members(fm.kind)
        if starts == tuple(range(starts[0], starts[0] + len(starts))):
            first, mask = starts[0], (1 << len(starts)) - 1
            return lambda x: member((x >> first) & mask)

        def gather(x: int) -> Any:
            return member(sum(((x >> s) & 1) << i for i, s in enumerate(starts)))

        return gather

    def raw_of(lay: SignalLayout) -> _FieldUnpack:
        st, m, h, s, o = lay.start, lay.mask, lay.half, lay.scale, lay.offset
        if lay.linear:
            # ``raw * s + o`` as cantools computes it (also ``+ 0``: -0.0 + 0 is 0.0).
            if fm.kind is float:
                return lambda x: (((x >> st) & m ^ h) - h) * s + o
            to = fm.kind
            return lambda x: to((((x >> st) & m ^ h) - h) * s + o)
        member = _members(fm.kind)
        if h:
            return lambda x: member(((x >> st) & m ^ h) - h)
        return lambda x: member((x >> st) & m)

    u0 = raw_of(lays[0])
    if fm.shape == "scalar":
        return u0
    u1 = raw_of(lays[1])
    return lambda x: (u0(x), u1(x))


def _frame_pack(packs: _Packs) -> Callable[[Any, Any, int], int]:
    """``pack(sender, frame, counter)`` over the field packers, unrolled for up to 5 fields.

    One call instead of a loop: a loop over (getter, packer) pairs costs ≈0.1 µs
    a frame more, on the path every frame takes.
    """
    n = len(packs)
    if n == 1:
        ((g0, p0),) = packs
        return lambda s, f, c: c << 8 | p0(s, g0(f))
    if n == 2:
        (g0, p0), (g1, p1) = packs
        return lambda s, f, c: c << 8 | p0(s, g0(f)) | p1(s, g1(f))
    if n == 3:
        (g0, p0), (g1, p1), (g2, p2) = packs
        return lambda s, f, c: c << 8 | p0(s, g0(f)) | p1(s, g1(f)) | p2(s, g2(f))
    if n == 4:
        (g0, p0), (g1, p1), (g2, p2), (g3, p3) = packs
        return lambda s, f, c: c << 8 | p0(s, g0(f)) | p1(s, g1(f)) | p2(s, g2(f)) | p3(s, g3(f))

    def pack_n(s: Any, f: Any, c: int) -> int:
        x = c << 8
        for get, pack in packs:
            x |= pack(s, get(f))
        return x

    return pack_n


class FrameCodec:
    """One spec bound to its DBC message: identity, DLC, data ID, and the fast pack/unpack.

    ``pack(frame, counter, sender)`` returns the payload int with the CRC byte
    zero; ``unpack(x, counter)`` builds the frame from payload int ``x``.
    Raises ``Unsupported`` if the message has a feature the fast path cannot
    reproduce exactly.
    """

    def __init__(self, spec: FrameSpec, message: MessageInfo) -> None:
        self.spec = spec
        self.frame_id = message.frame_id
        self.length = message.length
        self.data_id = message.data_id
        if message.layouts is None:
            raise Unsupported(message.unsupported)
        layouts = message.layouts
        mapped = {CRC_SIGNAL[0], COUNTER_SIGNAL[0], *spec.signals}
        if set(layouts) != mapped:
            raise Unsupported(
                f"{spec.message}: DBC signals {sorted(layouts)} are not the mapped {sorted(mapped)}"
            )
        packs: list[tuple[Callable[[Any], Any], _FieldPack]] = []
        unpacks: list[_FieldUnpack] = []
        for fm in spec.fields:
            lays = tuple(layouts[s] for s in fm.signals)
            for lay in lays:
                _check_rule(spec, fm, lay)
            packs.append((operator.attrgetter(fm.field), _field_pack(fm, lays)))
            unpacks.append(_field_unpack(fm, lays, self.length))
        self.packs: _Packs = tuple(packs)
        self._pack = _frame_pack(self.packs)
        self._unpacks = tuple(unpacks)
        self._cls: Callable[..., Frame] = spec.frame_type

    def pack(self, frame: Any, counter: int, sender: Any) -> int:
        return self._pack(sender, frame, counter)

    def unpack(self, x: int, counter: int) -> Frame:
        return self._cls(*[u(x) for u in self._unpacks], counter)


class Contract:
    """The DBC loaded once: messages by name and id, their E2E data IDs, senders, codecs.

    ``table`` is what the codecs are built from (``hil_bench.bus.dbctable``, cached
    beside the DBC): ``messages`` and ``ids`` hold its ``MessageInfo`` by name and id.
    ``db`` is cantools' database, and ``by_name``/``by_id`` its messages, parsed when first
    read (the oracle, ``hil-bench dbc``), so that a run never imports cantools.
    ``codecs`` holds the fast codec of every frame type the DBC supports;
    ``fallbacks`` names the messages left on the cantools oracle, with the reason.
    """

    def __init__(self, path: Path | str = DBC_PATH) -> None:
        self.path = Path(path)
        self.table: DbcTable
        self.table, db = load_table(self.path)
        if db is not None:
            self.db = db  # parsed already: ``db`` is not parsed twice
        self.messages = {m.name: m for m in self.table.messages}
        self.ids = {m.frame_id: m for m in self.table.messages}
        self.data_id: dict[int, int] = {m.frame_id: m.data_id for m in self.table.messages}
        self.type_by_name: dict[str, type[Frame]] = {t.MESSAGE: t for t in FRAME_TYPES}
        missing = set(self.type_by_name) - set(self.messages)
        if missing:
            raise ValueError(f"{self.path}: DBC lacks messages {sorted(missing)}")
        self.fallbacks: dict[str, str] = {}
        self.codecs: dict[type[Frame], FrameCodec] = {}
        for spec in SPECS:
            try:
                self.codecs[spec.frame_type] = FrameCodec(spec, self.messages[spec.message])
            except Unsupported as e:
                self.fallbacks[spec.message] = str(e)
        if self.fallbacks:  # parsed now, at set-up: never on a first encode inside the loop
            _ = (self.oracle, self.by_name, self.by_id)

    @functools.cached_property
    def db(self) -> cantools.database.can.Database:
        """cantools' database of the DBC (parsed on first use)."""
        from hil_bench.bus.dbctable import parse

        return parse(self.path)

    @functools.cached_property
    def by_name(self) -> dict[str, cantools.database.can.Message]:
        return {m.name: m for m in self.db.messages}

    @functools.cached_property
    def by_id(self) -> dict[int, cantools.database.can.Message]:
        return {m.frame_id: m for m in self.db.messages}

    @functools.cached_property
    def oracle(self) -> CantoolsOracle:
        return CantoolsOracle(self)

    def frame_id(self, frame_type: type[Frame]) -> int:
        return self.messages[frame_type.MESSAGE].frame_id

    def sent_by(self, node: str) -> set[int]:
        """Arbitration ids of the messages ``node`` transmits."""
        return {m.frame_id for m in self.table.messages if node in m.senders}

    def crc(self, frame_id: int, payload: bytes | bytearray, counter: int) -> int:
        """Profile 2 CRC: over bytes 1.. and the data ID chosen by ``counter``."""
        return profile2_crc(self.data_id[frame_id], payload, counter)


_CONTRACT: Contract | None = None


def contract() -> Contract:
    """The packaged contract, loaded once per process."""
    global _CONTRACT
    if _CONTRACT is None:
        _CONTRACT = Contract()
    return _CONTRACT


# -- the compiled kernel: tables derived from the fast path --------------------------------

_KERNEL = load_codec_kernel()
#: The codec ``Sender`` and ``Receiver`` run by default: ``"c"`` (``_codecc``) or ``"python"``.
CODEC_KERNEL = "python" if _KERNEL is None else "c"

_RULE_CODE = {Rule.CLAMP: 0, Rule.WRAP: 1, Rule.SATURATE: 2, Rule.EXACT: 3}
_BIT_CODE = 4
_SHAPE_CODE = {"scalar": 0, "pair": 1, "bits": 2}
#: The largest integer every double below it represents exactly, less one bit of headroom.
_EXACT_FLOAT = 2**52


def _kernel_module(kernel: str | None, oracle: bool) -> types.ModuleType | None:
    """The C module a Sender/Receiver runs: ``kernel`` None is ``CODEC_KERNEL``."""
    if oracle or kernel == "python":
        return None
    if kernel is None:
        return _KERNEL
    if kernel != "c":
        raise ValueError(f"kernel={kernel!r}: expected 'c', 'python' or None")
    return importlib.import_module("hil_bench.bus._codecc")  # ImportError: not built here


def _sig_table(lay: SignalLayout, code: int) -> tuple[Any, ...]:
    """One signal for C, or ``Unsupported`` where C doubles would not round as Python does."""
    where = f"signal {lay.name}"
    if lay.length > 62:
        raise Unsupported(f"{where}: {lay.length} bits (C holds 62)")
    if lay.linear:
        # raw * scale with an int scale is an exact int product in Python, not in C
        if type(lay.scale) is not float or abs(lay.offset) > _EXACT_FLOAT:
            raise Unsupported(f"{where}: scale {lay.scale!r}, offset {lay.offset!r}")
    elif (lay.scale, lay.offset) != (1, 0):
        raise Unsupported(f"{where}: identity with scale {lay.scale!r}")
    lo, hi = _range(lay)
    if code == _RULE_CODE[Rule.CLAMP] and max(abs(lo), abs(hi)) > _EXACT_FLOAT:
        raise Unsupported(f"{where}: range beyond 2**52")
    return (
        code,
        lay.start,
        lay.length,
        int(lay.signed),
        int(lay.linear),
        float(lay.scale),
        float(lay.offset),
        lo,
        hi,
        lay.name,
    )


def _kind_code(kind: type) -> tuple[int, dict[int, Any] | None]:
    """How C makes a decoded value: int, float, or ``kind(raw)`` cached (``_members``)."""
    if kind is int:
        return 0, None
    if kind is float:
        return 1, None
    return 2, {}


def _field_tables(codec_: FrameCodec, message: MessageInfo) -> tuple[Any, ...]:
    """Each field of ``codec_``'s frame for C: attribute, shape, fast-path packer, signals."""
    layouts = message.layouts
    if layouts is None:
        raise Unsupported(message.unsupported)
    out: list[tuple[Any, ...]] = []
    for fm, (_, pack) in zip(codec_.spec.fields, codec_.packs, strict=True):
        code = _BIT_CODE if fm.shape == "bits" else _RULE_CODE[fm.rule]
        sigs = tuple(_sig_table(layouts[name], code) for name in fm.signals)
        if fm.kind is not float and any(layouts[name].linear for name in fm.signals):
            raise Unsupported(f"{message.name}.{fm.field}: a scaled signal decoded as {fm.kind}")
        kind, cache = _kind_code(fm.kind)
        out.append((fm.field, _SHAPE_CODE[fm.shape], pack, kind, fm.kind, cache, sigs))
    if len(out) > 64:
        raise Unsupported(f"{message.name}: more than 64 fields")
    return tuple(out)


def _descriptors(cls: type) -> tuple[Any, ...] | None:
    """The slots C may fill in field order instead of calling ``cls``, or None to call it.

    Only for a slotted dataclass whose ``__init__`` is the generated one, storing its
    arguments and nothing else (no ``__post_init__``, every field an ``__init__`` argument,
    ``object.__new__``): then the object is the one ``cls(*args)`` returns, without the
    Python call (benchmarks/bench_codec.py measures both).
    """
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__post_init__"):
        return None
    init = getattr(cls.__init__, "__code__", None)
    if init is None or init.co_filename != "<string>":  # the one dataclasses generates from text
        return None
    fields_ = dataclasses.fields(cls)
    if cls.__new__ is not object.__new__ or not all(f.init for f in fields_):
        return None
    slots = tuple(vars(cls).get(f.name) for f in fields_)
    if not all(isinstance(d, types.MemberDescriptorType) for d in slots):
        return None
    return slots


def _plan_table(
    c: Contract, frame_type: Any, fid: int, codec_: FrameCodec | None, code: Any
) -> tuple[Any, ...]:
    """One message for C: its frame, id, DLC, data ID, and either its fields or ``code``."""
    message = c.ids[fid]
    length = message.length
    if not 2 <= length <= 8:
        raise Unsupported(f"{message.name}: DLC {length} (C holds 2..8)")
    fields_, descrs = None, None
    if codec_ is not None:
        try:
            fields_ = _field_tables(codec_, message)
            descrs = _descriptors(frame_type)
            code = None
        except Unsupported:
            pass  # C calls the fast path's own function for this message
    return (frame_type, fid, length, c.data_id[fid], descrs, fields_, code)


class Sender:
    """Encodes typed frames for one node; owns its alive counters.

    Values outside the DBC range are clamped and counted in ``clamped`` (cantools
    would silently pass values inside the raw width and raise beyond it).
    ``oracle=True`` encodes every frame through cantools (the reference).
    """

    def __init__(
        self,
        node: str,
        contract_: Contract | None = None,
        *,
        oracle: bool = False,
        kernel: str | None = None,
    ) -> None:
        self.contract = c = contract_ or contract()
        self.node = node
        self._counters: dict[int, int] = {}
        self.clamped = 0
        # Per type: (id, DLC, data ID, shift of the data-ID byte after bytes 1..,
        # ``pack(sender, frame, counter)``: the fast path's, or the oracle's).
        self._plans: dict[type[Frame], tuple[int, int, int, int, Callable[..., int]]] = {}
        for t in FRAME_TYPES:
            m = c.messages[t.MESSAGE]
            codec = c.codecs.get(t)
            pack = codec._pack if codec is not None and not oracle else _oracle_pack(c)
            fid = m.frame_id
            self._plans[t] = (fid, int(m.length), c.data_id[fid], 8 * (m.length - 1), pack)
        #: The codec this sender runs, ``"c"`` or ``"python"`` (``kernel``: None is
        #: ``CODEC_KERNEL``; ``oracle`` is always Python).
        self.kernel = "python"
        compiled = _kernel_module(kernel, oracle)
        if compiled is not None:
            try:
                tables = tuple(
                    _plan_table(c, t, plan[0], c.codecs.get(t), plan[4])
                    for t, plan in self._plans.items()
                )
            except Unsupported:
                return  # a message C cannot hold at all: this sender stays on Python
            reference = types.MethodType(Sender.encode, self)
            tx = compiled.Tx(tables, self._counters, self, can.Message, classic_slots(), reference)
            self.encode = tx.encode  # type: ignore[method-assign]
            self.kernel = "c"

    def last_counter(self, frame_type: type[Frame]) -> int:
        """The counter used by the last frame of this type (-1 before the first)."""
        fid = self.contract.frame_id(frame_type)
        if fid not in self._counters:
            return -1
        return (self._counters[fid] - 1) & 0xF

    def encode(self, frame: Frame, *, counter: int | None = None) -> can.Message:
        """Encode ``frame`` with the next alive counter (or a forced one) and its CRC."""
        fid, length, data_id_, id_shift, pack = self._plans[type(frame)]
        if counter is None:
            counter = self._counters.get(fid, 0)
            self._counters[fid] = (counter + 1) & 0xF
        else:
            counter = int(counter & 0xF)  # a Python int, whatever int-like was forced
        body = pack(self, frame, counter) >> 8  # bytes 1..
        crc = crc8((body | ((data_id_ + counter) & 0xFF) << id_shift).to_bytes(length, "little"))
        data = (body << 8 | crc).to_bytes(length, "little")
        return classic_message(arbitration_id=fid, data=data)


class Receiver:
    """Checks and decodes frames addressed to one node; owns its receive counters.

    ``max_counter_gap`` is the largest counter step still accepted (1: every
    skipped counter is rejected, as the DSP does; more: lost frames are counted
    in ``Received.lost`` but the frame is used). A rejected counter resyncs, so
    one bad frame costs one frame, not a stream. ``oracle=True`` decodes every
    frame through cantools (the reference).
    """

    def __init__(
        self,
        node: str,
        contract_: Contract | None = None,
        *,
        max_counter_gap: int = 1,
        oracle: bool = False,
        kernel: str | None = None,
    ) -> None:
        self.contract = c = contract_ or contract()
        self.node = node
        self._rx: Any = None
        self.max_counter_gap = max_counter_gap
        self._own = c.sent_by(node)
        self._last: dict[int, int] = {}
        self.counts: dict[Check, int] = dict.fromkeys(Check, 0)
        # Per accepted id: (DLC, data ID, shift of the data-ID byte after bytes 1.., decode fn).
        self._plans: dict[int, tuple[int, int, int, Callable[[int, int], Frame]]] = {}
        compiled = _kernel_module(kernel, oracle)
        tables: list[tuple[Any, ...]] = []
        for m in c.table.messages:
            fid = m.frame_id
            if fid in self._own:
                continue
            t = c.type_by_name.get(m.name)
            decode = _no_frame_type(m.name)
            codec = None
            if t is not None:
                codec = c.codecs.get(t) if not oracle else None
                decode = codec.unpack if codec is not None else _oracle_decode(c, t)
            self._plans[fid] = (m.length, c.data_id[fid], 8 * (m.length - 1), decode)
            if compiled is not None:
                tables.append((t or object, fid, codec, decode))
        #: The codec this receiver runs, ``"c"`` or ``"python"`` (as ``Sender.kernel``).
        self.kernel = "python"
        if compiled is not None:
            try:
                plans = tuple(_plan_table(c, *args) for args in tables)
            except Unsupported:
                return  # a message C cannot hold at all: this receiver stays on Python
            self._rx = compiled.Rx(
                plans,
                frozenset(self._own),
                self._last,
                self.counts,
                tuple(Check),
                max_counter_gap,
                Received,
                _descriptors(Received),
                types.MethodType(Receiver.receive, self),
            )
            self.receive = self._rx.receive  # type: ignore[method-assign]
            self.kernel = "c"

    @property
    def max_counter_gap(self) -> int:
        """The largest counter step still accepted (see the class doc)."""
        return self._max_counter_gap

    @max_counter_gap.setter
    def max_counter_gap(self, gap: int) -> None:
        if self._rx is not None:
            self._rx.max_gap = gap
        self._max_counter_gap = gap

    @property
    def rejected(self) -> int:
        """Frames rejected (everything but OK and our own echoes)."""
        return sum(n for k, n in self.counts.items() if k not in (Check.OK, Check.NOT_FOR_US))

    def resync(self, frame_type: type[Frame] | None = None) -> None:
        """Forget the receive counter(s), e.g. after the peer rebooted."""
        if frame_type is None:
            self._last.clear()
        else:
            self._last.pop(self.contract.frame_id(frame_type), None)

    def _result(
        self, check: Check, msg: can.Message, frame: Frame | None = None, lost: int = 0
    ) -> Received:
        self.counts[check] += 1
        return Received(check, msg.arbitration_id, frame, lost, msg.timestamp)

    def receive(self, msg: can.Message) -> Received:
        """Classify and decode one frame; never raises."""
        fid = msg.arbitration_id
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            return self._result(Check.BAD_FRAME, msg)
        plan = self._plans.get(fid)
        if plan is None:
            return self._result(Check.NOT_FOR_US if fid in self._own else Check.UNKNOWN_ID, msg)
        length, data_id_, id_shift, decode = plan
        data = msg.data
        if len(data) != length:
            return self._result(Check.BAD_DLC, msg)
        x = int.from_bytes(data, "little")
        body = x >> 8  # bytes 1..
        counter = body & 0xF
        if crc8((body | ((data_id_ + counter) & 0xFF) << id_shift).to_bytes(length, "little")) != (
            x & 0xFF
        ):
            return self._result(Check.BAD_CRC, msg)
        lost = 0
        last = self._last.get(fid)
        self._last[fid] = counter
        if last is not None:
            gap = (counter - last) & 0xF
            if gap == 0:
                return self._result(Check.REPEATED_COUNTER, msg)
            if gap > self._max_counter_gap:
                return self._result(Check.SKIPPED_COUNTER, msg, lost=gap - 1)
            lost = gap - 1
        try:
            frame = decode(x, counter)
        except Exception:  # a CRC-valid frame that still does not decode: reject, count
            return self._result(Check.BAD_FRAME, msg)
        self.counts[Check.OK] += 1
        return Received(Check.OK, fid, frame, lost, msg.timestamp)


def _oracle_pack(c: Contract) -> Callable[[Any, Any, int], int]:
    return lambda sender, frame, counter: c.oracle.payload(frame, counter, sender)


def _oracle_decode(c: Contract, t: type[Frame]) -> Callable[[int, int], Frame]:
    length = c.messages[t.MESSAGE].length
    return lambda x, counter: c.oracle.frame(t, x.to_bytes(length, "little"), counter)


def _no_frame_type(name: str) -> Callable[[int, int], Frame]:
    def decode(x: int, counter: int) -> Frame:
        raise LookupError(f"no frame type for {name}")

    return decode

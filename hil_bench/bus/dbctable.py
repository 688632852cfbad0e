"""What the codec needs from the DBC, derived once from cantools' parse and cached.

A run needs each message's id, length, senders and E2E data ID, and each signal's layout
(``SignalLayout``); importing cantools and parsing the DBC cost the main job more of its
start-up than the rest of the codec's set-up.
``load_table`` derives that table from cantools' parse (``derive``, the reference) and
keeps it in a JSON file beside the DBC, in ``__pycache__`` as Python keeps bytecode
(under ``sys.pycache_prefix`` when set, and not written under ``dont_write_bytecode``):
keyed by the DBC's sha256, this module's format, cantools' version and the deriving
code's hash, written atomically where the directory is writable. A cache that is
missing, stale, unreadable or malformed is never used: the DBC is parsed again.
Anything else (the oracle, ``hil-bench dbc``) reads cantools' database itself.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil_bench.bus import e2e
from hil_bench.bus.e2e import COUNTER_SIGNAL, CRC_SIGNAL, data_id

if TYPE_CHECKING:
    import cantools

#: Bumped whenever ``derive``'s output changes meaning: older caches are then stale.
FORMAT = 1


class Unsupported(ValueError):
    """A DBC feature the fast path cannot reproduce exactly: the message stays on cantools."""


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """One signal as cantools packs it: payload bits ``start .. start+length-1`` (Intel order).

    ``scale`` and ``offset`` are cantools' own objects (an ``int`` stays an
    ``int``); an identity conversion has scale 1 and offset 0, so one formula
    serves both and gives values of cantools' value and type.
    """

    name: str
    start: int
    length: int
    signed: bool
    linear: bool  # False: identity conversion, the raw value is the physical value
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def half(self) -> int:
        """The sign bit's weight for a signed signal (sign-extension: ``(r ^ h) - h``), else 0."""
        return 1 << (self.length - 1) if self.signed else 0

    def raw_fits(self, raw: int) -> bool:
        """Whether cantools (bitstruct) would pack ``raw`` without an ``OverflowError``."""
        lo = -self.half
        return lo <= raw <= lo + self.mask

    def to_raw(self, value: float) -> int:
        """cantools' ``numeric_scaled_to_raw`` for this conversion."""
        return round((value - self.offset) / self.scale)


def signal_layout(signal: cantools.database.can.Signal) -> SignalLayout:
    """The layout of ``signal``, or ``Unsupported`` if the fast path cannot match cantools."""
    from cantools.database.conversion import (
        BaseConversion,
        IdentityConversion,
        LinearConversion,
        NamedSignalConversion,
    )

    name = signal.name
    conv = signal.conversion
    if signal.byte_order != "little_endian":
        raise Unsupported(f"signal {name}: big-endian (Motorola) byte order")
    if conv.is_float:
        raise Unsupported(f"signal {name}: IEEE float")
    if signal.is_multiplexer or signal.multiplexer_ids is not None:
        raise Unsupported(f"signal {name}: multiplexed")
    kind = type(conv)
    if kind is NamedSignalConversion:
        # Choices change nothing with decode_choices=False: cantools delegates to the
        # conversion its factory picks for (scale, offset); pick it the same way.
        kind = type(BaseConversion.factory(scale=conv.scale, offset=conv.offset))
    scale: float
    offset: float
    if kind is IdentityConversion:
        linear, scale, offset = False, 1, 0
    elif kind is LinearConversion and conv.scale != 0:
        linear, scale, offset = True, conv.scale, conv.offset
    else:  # LinearIntegerConversion rounds through divmod; not worth a second code path
        raise Unsupported(f"signal {name}: {kind.__name__} scaling")
    if signal.length < 1:
        raise Unsupported(f"signal {name}: length {signal.length}")
    return SignalLayout(
        name,
        int(signal.start),
        int(signal.length),
        bool(signal.is_signed),
        linear,
        scale,
        offset,
        signal.minimum,
        signal.maximum,
    )


def message_layouts(message: cantools.database.can.Message) -> dict[str, SignalLayout]:
    """Every signal's layout; ``Unsupported`` for containers, multiplexing, overlaps."""
    if message.is_container:
        raise Unsupported(f"{message.name}: container message")
    if message.is_multiplexed():
        raise Unsupported(f"{message.name}: multiplexed message")
    out: dict[str, SignalLayout] = {}
    used = 0
    for signal in message.signals:
        lay = signal_layout(signal)
        field_bits = lay.mask << lay.start
        if lay.start < 0 or lay.start + lay.length > 8 * int(message.length):
            raise Unsupported(f"{message.name}.{lay.name}: outside the payload")
        if used & field_bits:
            raise Unsupported(f"{message.name}.{lay.name}: overlaps another signal")
        used |= field_bits
        out[lay.name] = lay
    for name, start, length in (CRC_SIGNAL, COUNTER_SIGNAL):
        e2e = out.get(name)
        if e2e is None or (e2e.start, e2e.length, e2e.signed, e2e.linear) != (
            start,
            length,
            False,
            False,
        ):
            raise Unsupported(f"{message.name}: {name} is not at {start}|{length}@1+ (profile 2)")
    return out


@dataclass(frozen=True, slots=True)
class MessageInfo:
    """One DBC message as the codec sees it; ``layouts`` None: ``unsupported`` says why."""

    name: str
    frame_id: int
    length: int
    senders: tuple[str, ...]
    data_id: int
    layouts: dict[str, SignalLayout] | None
    unsupported: str | None


@dataclass(frozen=True, slots=True)
class DbcTable:
    """Every message in the DBC's order, and the DBC's ``Baudrate`` attribute (None: none)."""

    messages: tuple[MessageInfo, ...]
    bitrate: int | None


def derive(db: cantools.database.can.Database) -> DbcTable:
    """The table of ``db``: the reference a cached table must equal."""
    messages = []
    for m in db.messages:
        try:
            layouts: dict[str, SignalLayout] | None = message_layouts(m)
            why = None
        except Unsupported as exc:
            layouts, why = None, str(exc)
        senders = tuple(m.senders)
        info = MessageInfo(
            m.name, int(m.frame_id), int(m.length), senders, data_id(m), layouts, why
        )
        messages.append(info)
    attr = db.dbc.attributes.get("Baudrate") if db.dbc is not None else None
    return DbcTable(tuple(messages), int(attr.value) if attr is not None else None)


def parse(path: Path) -> cantools.database.can.Database:
    """cantools' parse of ``path``, strict (``ValueError`` for a file that is no CAN DBC)."""
    import cantools

    db = cantools.database.load_file(str(path), strict=True)
    if not isinstance(db, cantools.database.can.Database):
        raise ValueError(f"{path}: not a CAN database")
    return db


def _key(text: bytes) -> dict[str, Any]:
    """What a cache must have been made from: this DBC, this format, this cantools, and
    this code (the derivation here and the E2E data IDs), so that a checkout switched to
    other code never reads a table it did not derive."""
    code = hashlib.sha256()
    for module in (__file__, e2e.__file__):
        code.update(Path(module).read_bytes())
    return {
        "format": FORMAT,
        "sha256": hashlib.sha256(text).hexdigest(),
        "cantools": importlib.metadata.version("cantools"),
        "code": code.hexdigest(),
    }


def cache_path(path: Path, sha256: str) -> Path:
    """Beside the DBC in ``__pycache__``, or under ``sys.pycache_prefix`` when it is set,
    as Python places bytecode."""
    name = f"{path.stem}.{sha256[:16]}.json"
    if sys.pycache_prefix is not None:
        folder = path.parent.resolve()
        return Path(sys.pycache_prefix) / folder.relative_to(folder.anchor) / name
    return path.parent / "__pycache__" / name


def _to_json(table: DbcTable) -> dict[str, Any]:
    return {"messages": [dataclasses.asdict(m) for m in table.messages], "bitrate": table.bitrate}


#: What each cached field must be (JSON gives int, float, str, bool, None, lists).
_NUMBER = (int, float)
_LAYOUT_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "start": (int,),
    "length": (int,),
    "signed": (bool,),
    "linear": (bool,),
    "scale": _NUMBER,
    "offset": _NUMBER,
    "minimum": (*_NUMBER, type(None)),
    "maximum": (*_NUMBER, type(None)),
}
_MESSAGE_TYPES: dict[str, tuple[type, ...]] = {
    "name": (str,),
    "frame_id": (int,),
    "length": (int,),
    "senders": (list,),
    "data_id": (int,),
    "layouts": (dict, type(None)),
    "unsupported": (str, type(None)),
}


def _typed(doc: Any, types: dict[str, tuple[type, ...]]) -> dict[str, Any]:
    """``doc`` if it has exactly these fields of these types (a bool is no int here)."""
    if not isinstance(doc, dict) or set(doc) != set(types):
        raise TypeError(f"bad fields {doc!r}")
    for k, allowed in types.items():
        v = doc[k]
        if (isinstance(v, bool) and bool not in allowed) or not isinstance(v, allowed):
            raise TypeError(f"bad {k} {v!r}")
    return doc


def _from_json(doc: dict[str, Any]) -> DbcTable:
    """The table in ``doc``; raises (``KeyError``, ``TypeError``...) on anything malformed."""
    messages = []
    for raw in doc["messages"]:
        m = _typed(raw, _MESSAGE_TYPES)
        lays = m["layouts"]
        layouts = (
            None
            if lays is None
            else {k: SignalLayout(**_typed(v, _LAYOUT_TYPES)) for k, v in lays.items()}
        )
        if not all(isinstance(s, str) for s in m["senders"]):
            raise TypeError(f"bad senders {m!r}")
        messages.append(
            MessageInfo(
                m["name"],
                m["frame_id"],
                m["length"],
                tuple(m["senders"]),
                m["data_id"],
                layouts,
                m["unsupported"],
            )
        )
    bitrate = doc["bitrate"]
    if bitrate is not None and not isinstance(bitrate, int):
        raise TypeError(f"bad bitrate {bitrate!r}")
    return DbcTable(tuple(messages), bitrate)


def load_table(path: Path) -> tuple[DbcTable, cantools.database.can.Database | None]:
    """The table of the DBC at ``path``, and cantools' database if it had to be parsed."""
    text = path.read_bytes()
    key = _key(text)
    cache = cache_path(path, key["sha256"])
    try:
        doc = json.loads(cache.read_text(encoding="utf-8"))
        if doc["key"] == key:
            return _from_json(doc["table"]), None
    except Exception:  # missing, unreadable, malformed: parse the DBC instead
        pass
    db = parse(path)
    table = derive(db)
    if not sys.dont_write_bytecode:  # PYTHONDONTWRITEBYTECODE: no caches written, as for .pyc
        _write(cache, {"key": key, "table": _to_json(table)})
    return table, db


def _write(cache: Path, doc: dict[str, Any]) -> None:
    """Write ``doc`` atomically (a reader sees the old file or the whole new one), if we may."""
    try:
        cache.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=cache.parent, prefix=cache.name, suffix=".tmp")
        try:
            umask = os.umask(0)
            os.umask(umask)
            os.fchmod(fd, 0o666 & ~umask)  # mkstemp's 0600 would hide it from other users
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(doc, f)
            os.replace(tmp, cache)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        pass  # a read-only install: the next run parses the DBC again

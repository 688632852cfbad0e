"""A ``can.Message`` without its constructor: an encoded frame, or one passed on with a few
fields changed (by a bus, a traffic log, a fault).

Every frame of the lock-step cycle is built once and copied once per receiver, and
python-can's constructor (keywords, defaults, type checks) costs more than setting the
slots does (``python benchmarks/bench_codec.py`` times whole encodes). Both builders
here make the object the constructor makes for the same arguments (``check=False``):
``copy_message`` sets each slot by name, the C encoder (``_codecc.c``) sets them
through ``classic_slots``. tests/bus/test_codec_kernel.py compares both with the
constructor over every slot python-can declares, so a slot it adds fails there.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from functools import partial
from typing import Any

import can
from can.typechecking import Channel

_Message = can.Message
_new = object.__new__


def copy_message(
    msg: can.Message,
    *,
    timestamp: float | None = None,
    arbitration_id: int | None = None,
    channel: Channel | None = None,
    data: bytes | bytearray | None = None,
    is_rx: bool | None = None,
) -> can.Message:
    """``msg`` field for field (its data copied, never shared), but for the fields given.

    New ``data`` sets the DLC to its length. Not re-checked: the copy is the frame that
    was on the bus. The data is copied once, into a new ``bytearray``.
    """
    copy = _new(_Message)
    copy.timestamp = msg.timestamp if timestamp is None else timestamp
    copy.arbitration_id = msg.arbitration_id if arbitration_id is None else arbitration_id
    copy.is_extended_id = msg.is_extended_id
    copy.is_remote_frame = msg.is_remote_frame
    copy.is_error_frame = msg.is_error_frame
    copy.channel = msg.channel if channel is None else channel
    copy.dlc = msg.dlc if data is None else len(data)
    copy.data = bytearray(msg.data if data is None else data)
    copy.is_fd = msg.is_fd
    copy.is_rx = msg.is_rx if is_rx is None else is_rx
    copy.bitrate_switch = msg.bitrate_switch
    copy.error_state_indicator = msg.error_state_indicator
    return copy


#: ``can.Message(is_extended_id=False, is_fd=False)``: a classic data frame, every other
#: slot the constructor's default (timestamp 0.0, no channel, received, no flags).
_CLASSIC = can.Message(is_extended_id=False, is_fd=False)

#: ``classic_message(arbitration_id=i, data=d)`` is
#: ``can.Message(arbitration_id=i, data=d, is_extended_id=False, is_fd=False)`` (the codec's
#: frame), with ``d`` copied into a new ``bytearray`` as the constructor copies ``bytes``.
classic_message: Callable[..., can.Message] = partial(copy_message, _CLASSIC)


def message_slots() -> tuple[str, ...]:
    """Every slot holding a value of ``can.Message`` and its bases (not ``__weakref__``)."""
    names: list[str] = []
    for cls in _Message.__mro__:
        slots = vars(cls).get("__slots__", ())
        names += [slots] if isinstance(slots, str) else slots
    return tuple(n for n in names if n not in ("__weakref__", "__dict__"))


#: The slots a built frame sets per frame (the rest are the same on every frame).
VARYING = ("arbitration_id", "dlc", "data")


def classic_slots() -> tuple[tuple[tuple[Any, Any], ...], tuple[Any, ...]]:
    """How C builds ``classic_message``'s frame: ``(descriptor, value)`` for each slot with
    the same value on every frame, and the descriptors of ``VARYING``, in that order."""
    if _Message.__new__ is not object.__new__:  # pragma: no cover - python-can
        raise TypeError("can.Message has its own __new__: C cannot allocate it")
    fixed, varying = [], {}
    for name in message_slots():
        descr = next(vars(c)[name] for c in _Message.__mro__ if name in vars(c))
        if not isinstance(descr, types.MemberDescriptorType):  # pragma: no cover - python-can
            raise TypeError(f"can.Message.{name} is no plain slot")
        if name in VARYING:
            varying[name] = descr
        else:
            fixed.append((descr, getattr(_CLASSIC, name)))
    return tuple(fixed), tuple(varying[name] for name in VARYING)

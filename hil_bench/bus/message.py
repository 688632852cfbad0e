"""A ``can.Message`` passed on with a few fields changed: by a bus, a traffic log, a fault."""

from __future__ import annotations

import can
from can.typechecking import Channel

_Message = can.Message
_new = object.__new__


def copy_message(
    msg: can.Message,
    *,
    timestamp: float | None = None,
    channel: Channel | None = None,
    data: bytes | bytearray | None = None,
    is_rx: bool | None = None,
) -> can.Message:
    """``msg`` field for field (its data copied, never shared), but for the fields given.

    New ``data`` sets the DLC to its length. Not re-checked: the copy is the frame that
    was on the bus. The in-process bus copies every frame once per receiver, so the copy
    sets ``can.Message``'s slots directly: its constructor, with the same values and
    ``check=False``, cost 3.4 µs a frame here against 0.7 (a tenth of the lock-step cycle
    for its three frames). The data is copied once, into a new ``bytearray``.
    """
    copy = _new(_Message)
    copy.timestamp = msg.timestamp if timestamp is None else timestamp
    copy.arbitration_id = msg.arbitration_id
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

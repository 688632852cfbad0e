"""A ``can.Message`` passed on with a few fields changed: by a bus, a traffic log, a fault."""

from __future__ import annotations

import can
from can.typechecking import Channel


def copy_message(
    msg: can.Message,
    *,
    timestamp: float | None = None,
    channel: Channel | None = None,
    data: bytes | bytearray | None = None,
    is_rx: bool | None = None,
) -> can.Message:
    """``msg`` field for field (its data copied, never shared), but for the fields given.

    New ``data`` sets the DLC to its length. Not re-checked (``check=False``): the
    copy is the frame that was on the bus. Keyword arguments, no dict of fields: the
    in-process bus copies every frame once per receiver. The data is copied once, into
    a new ``bytearray``, which ``can.Message`` keeps as it is (from ``bytes`` it would
    copy it again).
    """
    return can.Message(
        timestamp=msg.timestamp if timestamp is None else timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        channel=msg.channel if channel is None else channel,
        dlc=msg.dlc if data is None else len(data),
        data=bytearray(msg.data if data is None else data),
        is_fd=msg.is_fd,
        is_rx=msg.is_rx if is_rx is None else is_rx,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        check=False,
    )

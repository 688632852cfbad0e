"""End-to-end protection of every frame: AUTOSAR E2E profile 2, as the DBC describes it.

Byte 0 is the CRC, the low nibble of byte 1 the alive counter (0..15, one
step per frame of that message). The CRC is CRC-8/AUTOSAR (polynomial 0x2F,
init 0xFF, final XOR 0xFF) over bytes 1..DLC-1 followed by one data-ID byte,
``(E2EDataId + counter) mod 256``, where ``E2EDataId`` is the message's DBC
attribute. This is exactly the profile-2 CRC of
``cantools.autosar.end_to_end.compute_profile2_crc``; we use anycrc's C
implementation because it costs 0.3 µs a frame instead of 6.5 µs, and six
CRCs a 1 ms cycle with the cantools helper cost a third of the lock-step budget.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import anycrc

if TYPE_CHECKING:
    import cantools

#: The attribute that holds a message's data ID.
DATA_ID_ATTRIBUTE = "E2EDataId"
#: Where profile 2 puts its fields: (signal, start bit, length).
CRC_SIGNAL = ("E2E_CRC", 0, 8)
COUNTER_SIGNAL = ("E2E_Counter", 8, 4)

_CRC8_AUTOSAR = anycrc.Model("CRC8-AUTOSAR")
#: CRC-8/AUTOSAR of a byte string.
crc8: Callable[[bytes], int] = _CRC8_AUTOSAR.calc


def data_id(message: cantools.database.can.Message) -> int:
    """The message's ``E2EDataId`` attribute (0 if the DBC gives none)."""
    attr = message.dbc.attributes.get(DATA_ID_ATTRIBUTE) if message.dbc is not None else None
    return int(attr.value) if attr is not None else 0


def profile2_crc(message_data_id: int, payload: bytes | bytearray, counter: int) -> int:
    """The CRC of ``payload`` (byte 0 ignored) for alive counter ``counter``."""
    return int(crc8(bytes(payload[1:]) + bytes(((message_data_id + counter) & 0xFF,))))

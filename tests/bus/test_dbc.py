"""The DBC is a complete, self-explaining contract, and the cyclic traffic fits the bus."""

from __future__ import annotations

import subprocess
import sys
import warnings

import cantools
import pytest

from hil_bench.bus.busload import cyclic_bus_load, frame_bits
from hil_bench.bus.codec import DBC_PATH, Contract


def test_dbc_loads_strictly_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cantools.database.load_file(str(DBC_PATH), strict=True)


@pytest.mark.slow
def test_cantools_dump_is_clean():
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC_PATH)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stderr == ""
    for name in ("ACTUATOR_CMD", "ENCODERS", "JOINT_TORQUES", "DSP_STATUS", "DSP_CONTROL"):
        assert name in out.stdout


def test_every_message_documented_with_senders_receivers_and_e2e():
    c = Contract()
    assert {n.name for n in c.db.nodes} == {"HOST", "FINGER_DSP"}
    for m in c.db.messages:
        assert m.comment, m.name
        assert len(m.senders) == 1, m.name
        assert c.data_id[m.frame_id] > 0, m.name
        for s in m.signals:
            assert s.receivers, (m.name, s.name)
        names = {s.name for s in m.signals}
        assert {"E2E_CRC", "E2E_Counter"} <= names
        assert m.get_signal_by_name("E2E_CRC").start == 0
        assert m.get_signal_by_name("E2E_Counter").start == 8
    assert len(set(c.data_id.values())) == len(c.data_id)


def test_resolution_and_ranges_meet_the_contract():
    c = Contract()
    cmd = c.by_name["ACTUATOR_CMD"]
    for s in ("Torque1", "Torque2"):
        sig = cmd.get_signal_by_name(s)
        assert sig.scale <= 0.05 and sig.minimum <= -1000 and sig.maximum >= 1000
    enc = c.by_name["ENCODERS"]
    for s in ("Angle1", "Angle2"):
        sig = enc.get_signal_by_name(s)
        assert sig.scale <= 0.001 and sig.minimum <= -200 and sig.maximum >= 200
    trq = c.by_name["JOINT_TORQUES"]
    for s in ("Torque1", "Torque2"):
        sig = trq.get_signal_by_name(s)
        assert sig.scale <= 0.1 and sig.minimum <= -1500 and sig.maximum >= 1500
    assert c.by_name["DSP_STATUS"].cycle_time == 10
    for name in ("ACTUATOR_CMD", "ENCODERS", "JOINT_TORQUES"):
        assert c.by_name[name].cycle_time == 1
    state = c.by_name["DSP_STATUS"].get_signal_by_name("State")
    assert {str(v) for v in state.choices.values()} == {"BOOT", "READY", "ENABLED", "FAULT"}


def test_priorities_safety_first_then_command_then_sensors():
    c = Contract()
    ids = {m.name: m.frame_id for m in c.db.messages}
    assert (
        ids["DSP_CONTROL"]
        < ids["DSP_STATUS"]
        < ids["ACTUATOR_CMD"]
        < ids["ENCODERS"]
        < ids["JOINT_TORQUES"]
    )


def test_frame_bits_worst_case_stuffing():
    # 8-byte standard frame: 111 bits + 24 stuff bits worst case (Davis et al. 2007)
    assert frame_bits(8, stuffed=False) == 111
    assert frame_bits(8) == 135
    assert frame_bits(0) == 55


def test_cyclic_load_under_60_percent_at_1khz_1mbit():
    load = cyclic_bus_load(period_us=1000, bitrate=1_000_000)
    assert {m.name for m in load.messages} == {
        "ACTUATOR_CMD",
        "ENCODERS",
        "JOINT_TORQUES",
        "DSP_STATUS",
    }
    assert load.load_pct < 60.0
    # the same traffic would not fit a 500 kbit/s bus with the same margin
    assert cyclic_bus_load(period_us=1000, bitrate=500_000).load_pct > 60.0


# -- CANoe conventions (Vector's CANdb++ interaction-layer attributes) -----------------

#: The send types of Vector's interaction layer, by index: what CANoe's IL understands.
VECTOR_MSG_SEND_TYPES = ["Cyclic", *["NotUsed"] * 6, "IfActive", "NoMsgSendType"]
VECTOR_SIG_SEND_TYPES = [
    "Cyclic",
    "OnWrite",
    "OnWriteWithRepetition",
    "OnChange",
    "OnChangeWithRepetition",
    "IfActive",
    "IfActiveWithRepetition",
    "NoSigSendType",
]


def _canmatrix_db(caplog):
    import logging

    import canmatrix.formats

    with caplog.at_level(logging.WARNING):
        db = canmatrix.formats.loadp_flat(str(DBC_PATH))
    assert [r.getMessage() for r in caplog.records] == []  # canmatrix had nothing to complain
    return db


def test_dbc_follows_canoes_conventions_as_canmatrix_reads_it(caplog):
    db = _canmatrix_db(caplog)
    assert db.attributes["DBName"] == DBC_PATH.stem  # CANoe names the database by it
    assert DBC_PATH.stem.isidentifier() and len(DBC_PATH.stem) <= 32
    assert db.attributes["BusType"] == "CAN" and int(db.attributes["Baudrate"]) == 1_000_000
    assert db.frame_defines["GenMsgSendType"].values == VECTOR_MSG_SEND_TYPES
    assert db.signal_defines["GenSigSendType"].values == VECTOR_SIG_SEND_TYPES
    assert "GenSigStartValue" in db.signal_defines
    for f in db.frames:
        send = f.attribute("GenMsgSendType", db)
        assert send in VECTOR_MSG_SEND_TYPES and send != "NotUsed", f.name
        assert f.attribute("VFrameFormat", db) == "StandardCAN", f.name
        if send == "Cyclic":
            assert int(f.attribute("GenMsgCycleTime", db)) > 0, f.name
        for s in f.signals:
            assert s.attribute("GenSigSendType", db) in VECTOR_SIG_SEND_TYPES, (f.name, s.name)
            start = int(s.attribute("GenSigStartValue", db))  # raw, as CANoe reads it
            lo = -(1 << (s.size - 1)) if s.is_signed else 0
            assert lo <= start < lo + (1 << s.size), (f.name, s.name)


def test_send_types_say_who_sends_what_and_when():
    """Cyclic: the command (host's period) and the heartbeat; the rest on demand or in answer."""
    c = Contract()
    send = {m.name: m.send_type for m in c.db.messages}
    assert send == {
        "ACTUATOR_CMD": "Cyclic",
        "DSP_STATUS": "Cyclic",
        "DSP_CONTROL": "NoMsgSendType",
        "ENCODERS": "NoMsgSendType",
        "JOINT_TORQUES": "NoMsgSendType",
    }
    request = c.by_name["DSP_CONTROL"].get_signal_by_name("Request")
    assert request.dbc.attributes["GenSigSendType"].value == VECTOR_SIG_SEND_TYPES.index("OnWrite")
    state = c.by_name["DSP_STATUS"].get_signal_by_name("State")
    assert state.dbc.attributes["GenSigSendType"].value == VECTOR_SIG_SEND_TYPES.index("OnChange")


def test_start_values_are_safe():
    """What a CANoe node sends before its application writes: no torque, no request."""
    c = Contract()
    cmd = c.by_name["ACTUATOR_CMD"]
    assert cmd.get_signal_by_name("Torque1").initial == 0
    assert cmd.get_signal_by_name("Torque2").initial == 0
    assert str(cmd.get_signal_by_name("ModeAbduction").initial) == "POSITION"
    assert str(c.by_name["DSP_CONTROL"].get_signal_by_name("Request").initial) == "NONE"
    assert str(c.by_name["DSP_STATUS"].get_signal_by_name("State").initial) == "BOOT"


def _crc8_autosar_bitwise(data: bytes) -> int:
    """CRC-8/AUTOSAR written from docs/can-contract.md alone, bit by bit, as CAPL would."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_the_documented_e2e_rule_reproduces_the_codecs_frames():
    """A node written from the documented rule accepts every frame the codec sends."""
    from hil_bench.bus import codec

    c = Contract()
    frames = [
        ("HOST", codec.ActuatorCommand((12.5, -3.25), (1, 0))),
        ("HOST", codec.DspControl(codec.DspRequest.ENABLE)),
        ("FINGER_DSP", codec.Encoders((1.0, 2.0), 3)),
        ("FINGER_DSP", codec.JointTorques((4.0, -5.0), codec.SensorStatus.OK, 3)),
        ("FINGER_DSP", codec.DspStatus(codec.DspState.READY, codec.Fault.NONE, 0, 0, 0)),
    ]
    checked = 0
    for node, frame in frames:
        sender = codec.Sender(node, c)
        for _ in range(17):  # every counter value, and the wrap
            msg = sender.encode(frame)
            data = bytes(msg.data)
            data_id = c.by_id[msg.arbitration_id].dbc.attributes["E2EDataId"].value
            counter = data[1] & 0x0F
            assert data[0] == _crc8_autosar_bitwise(data[1:] + bytes([(data_id + counter) % 256]))
            checked += 1
    assert checked == 5 * 17

"""The emulated DSP under real frames on a virtual bus, with a simulated clock."""

from __future__ import annotations

import can
from budgets import examples
from hypothesis import example, given, settings
from hypothesis import strategies as st

from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.params import PlantParams
from hil_bench.bus import codec


def statuses(rx):
    return [r.frame for r in rx if isinstance(r.frame, codec.DspStatus)]


def boot_and_enable(bench):
    rx = []
    for _ in range(25):
        rx += bench.step()
    assert bench.dsp.state is codec.DspState.READY
    bench.send(bench.sender.encode(codec.DspControl(codec.DspRequest.ENABLE)))
    rx += bench.step()
    assert bench.dsp.state is codec.DspState.ENABLED
    return rx


def test_boot_ready_enabled_and_heartbeat_every_10_ms(bench):
    rx = []
    for _ in range(100):
        rx += bench.step()
    st = statuses(rx)
    assert st[0].state is codec.DspState.BOOT
    assert st[-1].state is codec.DspState.READY
    assert [s for s in st if s.state is codec.DspState.BOOT]
    assert 9 <= len(st) <= 11  # 100 ms of heartbeats at 10 ms, plus one on the state change


def test_motors_produce_torque_only_when_enabled(bench):
    for _ in range(25):
        bench.step()
    start = bench.dsp.plant_state.joint_deg
    for _ in range(50):  # READY: commands are answered but not applied
        bench.send(bench.sender.encode(codec.ActuatorCommand((-200.0, 200.0))))
        bench.step()
    ready_move = bench.dsp.plant_state.joint_deg[1] - start[1]
    bench.send(bench.sender.encode(codec.DspControl(codec.DspRequest.ENABLE)))
    bench.step()
    mid = bench.dsp.plant_state.joint_deg
    for _ in range(50):
        bench.send(bench.sender.encode(codec.ActuatorCommand((-200.0, 200.0))))
        bench.step()
    enabled_move = bench.dsp.plant_state.joint_deg[1] - mid[1]
    assert enabled_move > 1.0
    assert abs(enabled_move) > 10 * abs(ready_move)


def test_every_valid_command_is_answered_with_its_counter(bench):
    boot_and_enable(bench)
    for _ in range(40):
        msg = bench.sender.encode(codec.ActuatorCommand((0.0, 40.0)))
        rx = bench.step()
        enc = [r.frame for r in rx if isinstance(r.frame, codec.Encoders)]
        trq = [r.frame for r in rx if isinstance(r.frame, codec.JointTorques)]
        bench.send(msg)
        rx = bench.step()
        enc = [r.frame for r in rx if isinstance(r.frame, codec.Encoders)]
        trq = [r.frame for r in rx if isinstance(r.frame, codec.JointTorques)]
        assert len(enc) == 1 and len(trq) == 1
        assert enc[0].cmd_counter == trq[0].cmd_counter == msg.data[1] & 0xF


def test_watchdog_trips_on_time_and_disables_motors(bench):
    boot_and_enable(bench)
    for _ in range(5):
        bench.send(bench.sender.encode(codec.ActuatorCommand((0.0, 40.0))))
        bench.step()
    # stop commanding: 10 ms watchdog; at +10 ms still enabled, at +11 ms in FAULT
    for _ in range(9):
        bench.step()
    assert bench.dsp.state is codec.DspState.ENABLED
    rx = bench.step(1.0) + bench.step(1.0)
    assert bench.dsp.state is codec.DspState.FAULT
    assert bench.dsp.faults & codec.Fault.WATCHDOG
    st = statuses(rx)
    assert st and st[-1].state is codec.DspState.FAULT and st[-1].faults & codec.Fault.WATCHDOG
    # no torque in FAULT even when commands resume
    assert not bench.dsp.enabled
    # reset fault -> READY, fault bits cleared
    bench.send(bench.sender.encode(codec.DspControl(codec.DspRequest.RESET_FAULT)))
    bench.step()
    assert bench.dsp.state is codec.DspState.READY and bench.dsp.faults == codec.Fault.NONE


def test_watchdog_configurable(bench):
    bench.dsp.config = DspConfig(watchdog_ms=3.0)
    boot_and_enable(bench)
    bench.send(bench.sender.encode(codec.ActuatorCommand((0.0, 0.0))))
    bench.step()
    bench.step(), bench.step()
    assert bench.dsp.state is codec.DspState.ENABLED
    bench.step(), bench.step()
    assert bench.dsp.state is codec.DspState.FAULT


def test_e2e_rejections_are_counted_and_invalid_commands_let_the_watchdog_trip(bench):
    boot_and_enable(bench)
    for _ in range(15):
        msg = bench.sender.encode(codec.ActuatorCommand((0.0, 10.0)))
        bad = bytearray(msg.data)
        bad[3] ^= 0x10  # corrupt a byte: the CRC fails
        bench.send(can.Message(arbitration_id=msg.arbitration_id, data=bad, is_extended_id=False))
        bench.step()
    assert bench.dsp.state is codec.DspState.FAULT and bench.dsp.faults & codec.Fault.WATCHDOG
    assert bench.dsp.counters.rejected_by["bad_crc"] == 15
    status = statuses(bench.step(10.0))[-1]
    assert status.rejected_frames == 15


def test_repeated_counter_wrong_dlc_unknown_id_rejected(bench):
    boot_and_enable(bench)
    msg = bench.sender.encode(codec.ActuatorCommand((0.0, 10.0)))
    bench.send(msg)
    bench.send(msg)  # repeated counter
    bench.send(
        can.Message(arbitration_id=msg.arbitration_id, data=msg.data[:4], is_extended_id=False)
    )
    bench.send(can.Message(arbitration_id=0x7E0, data=b"\x01\x02", is_extended_id=False))
    bench.step()
    by = bench.dsp.counters.rejected_by
    assert by == {"repeated_counter": 1, "bad_dlc": 1, "unknown_id": 1}
    assert bench.dsp.counters.commands_applied == 1


def test_flood_of_garbage_does_not_stop_valid_commands(bench):
    boot_and_enable(bench)
    answered = 0
    for k in range(50):
        valid = bench.sender.encode(codec.ActuatorCommand((0.0, 10.0)))
        for j in range(20):  # 20 garbage frames per valid command
            if j % 2:  # unknown identifiers
                bench.send(
                    can.Message(arbitration_id=0x300 + j, data=bytes([k, j]), is_extended_id=False)
                )
            else:  # the command with one bit flipped: CRC-8 detects every single-bit error
                bad = bytearray(valid.data)
                bad[2 + j % 4] ^= 1 << (j % 8)
                bench.send(
                    can.Message(arbitration_id=valid.arbitration_id, data=bad, is_extended_id=False)
                )
        bench.send(valid)
        rx = bench.step()
        answered += sum(isinstance(r.frame, codec.Encoders) for r in rx)
    assert answered == 50
    assert bench.dsp.state is codec.DspState.ENABLED
    assert bench.dsp.counters.rejected == 50 * 20


HOST_IDS = codec.contract().sent_by("HOST")
DSP_IDS = codec.contract().sent_by("FINGER_DSP")
DSP_CONTROL_ID = codec.contract().frame_id(codec.DspControl)
VALID_COMMAND = codec.Sender("HOST").encode(codec.ActuatorCommand((0.0, 10.0)))
VALID_ENABLE = codec.Sender("HOST").encode(codec.DspControl(codec.DspRequest.ENABLE))


@examples(300)
def test_random_frames_are_each_rejected_or_handled_never_lost(max_examples: int) -> None:
    """Every frame is accounted for: its own frames echoed back are ignored, unknown ids
    and damaged host frames are rejected with a reason, a valid host frame is handled
    (a command applied, a control request answered). Nothing else, and no exception."""

    @settings(max_examples=max_examples, deadline=None)
    @given(
        st.one_of(st.sampled_from(sorted(HOST_IDS | DSP_IDS)), st.integers(0, 0x7FF)),
        st.binary(max_size=8),
    )
    @example(VALID_COMMAND.arbitration_id, bytes(VALID_COMMAND.data))
    @example(VALID_ENABLE.arbitration_id, bytes(VALID_ENABLE.data))
    def check(arb_id, payload) -> None:
        dsp = Dsp(PlantParams(), DspConfig(boot_ms=0), mode="lockstep")
        dsp.on_time(0)
        assert dsp.state is codec.DspState.READY
        msg = can.Message(arbitration_id=arb_id, data=payload, is_extended_id=False)
        out = dsp.on_frame(msg, 1000)
        c = dsp.counters
        assert sum(c.rejected_by.values()) == c.rejected <= 1
        assert all(m.arbitration_id in DSP_IDS for m in out)
        if arb_id in DSP_IDS:
            assert (c.rejected, c.commands_applied, out) == (0, 0, [])
        elif arb_id not in HOST_IDS:
            assert c.rejected_by == {"unknown_id": 1} and c.commands_applied == 0 and out == []
        elif c.rejected == 0:  # a host frame that passed DLC, CRC and counter checks
            assert c.commands_applied == 1 or (arb_id == DSP_CONTROL_ID and len(out) >= 1)
        else:
            assert c.commands_applied == 0 and dsp.state is codec.DspState.READY

    check()


def _stream(seed):
    dsp = Dsp(
        PlantParams(),
        DspConfig(boot_ms=0),
        seed=seed,
        mode="lockstep",
        initial_joint_deg=(0.0, 20.0),
    )
    s = codec.Sender("HOST")
    out = []
    now = 0
    out += dsp.on_time(now)
    out += dsp.on_frame(s.encode(codec.DspControl(codec.DspRequest.ENABLE)), now)
    for k in range(300):
        now += 1_000_000
        out += dsp.on_frame(s.encode(codec.ActuatorCommand((-60.0 + k * 0.1, 60.0))), now)
    return [bytes(m.data) for m in out]


def test_same_seed_identical_sensor_streams_different_seed_differs():
    a, b, c = _stream(3), _stream(3), _stream(4)
    assert a == b
    assert a != c


def test_dsp_reset_goes_back_to_boot(bench):
    boot_and_enable(bench)
    bench.dsp.reset(bench.clock.now_ns())
    assert bench.dsp.state is codec.DspState.BOOT
    for _ in range(25):
        bench.step()
    assert bench.dsp.state is codec.DspState.READY


def test_receiver_check_counts_host_side(bench):
    rx = []
    for _ in range(30):
        rx += bench.step()
    assert all(r.check is codec.Check.OK for r in rx)


def test_limit_checks_name_the_first_joint_out_of_range_or_over_torque():
    """The per-command limit checks (written out for speed): which joint, which fault."""
    import dataclasses

    from firmware_emulator.dsp import DspEventKind

    cases = [
        (dict(joint_deg=(0.0, 95.0)), codec.Fault.JOINT_LIMIT, "flexion at 95.00 deg"),
        (dict(joint_deg=(-25.0, 95.0)), codec.Fault.JOINT_LIMIT, "abduction at -25.00 deg"),
        (dict(link_torque_nmm=(0.0, -1500.0)), codec.Fault.OVER_TORQUE, "joint2 torque -1500"),
        (dict(link_torque_nmm=(1450.0, 1500.0)), codec.Fault.OVER_TORQUE, "joint1 torque 1450"),
        (dict(joint_deg=(float("nan"), 20.0)), codec.Fault.NONE, None),  # as before: no fault
    ]
    for change, fault, text in cases:
        dsp = Dsp(PlantParams(), DspConfig(boot_ms=0, over_torque_nmm=1400.0), mode="lockstep")
        dsp.on_time(0)
        dsp.state = codec.DspState.ENABLED
        dsp.plant_state = dataclasses.replace(dsp.plant_state, **change)
        dsp._check_limits(1000, [])
        assert dsp.faults == fault, change
        faults = [e.detail for e in dsp.events if e.kind is DspEventKind.FAULT]
        assert (text is None and not faults) or (text is not None and text in faults[0]), faults


def test_service_runs_the_timers_once_per_instant_and_again_when_the_clock_moves(bench):
    """A frame handled at a standing clock ran the timers; ``service`` does not run them a
    second time at that instant, but does with no frame, and after the clock moved."""
    boot_and_enable(bench)
    calls: list[int] = []
    on_time = bench.dsp.on_time

    def counted(now_ns: int) -> list[can.Message]:
        calls.append(now_ns)
        return on_time(now_ns)

    bench.dsp.on_time = counted
    now = bench.clock.now_ns()
    bench.send(bench.sender.encode(codec.ActuatorCommand((0.0, 0.0))))
    bench.node.service()
    assert calls == [now]  # on_frame's; not once more at the same instant
    assert [r.frame.cmd_counter for r in bench.collect() if isinstance(r.frame, codec.Encoders)]
    bench.node.service()  # nothing waiting, same instant: the timers ran already
    assert calls == [now]
    bench.clock.advance(1_000_000)
    bench.node.service()  # no frame, the clock moved: the timers run
    assert calls == [now, now + 1_000_000]


def test_a_heartbeat_due_with_a_command_goes_out_once(bench):
    """At the instant a heartbeat is due, a command's turn sends it once, before the answer."""
    boot_and_enable(bench)
    bench.collect()
    due = bench.dsp._next_status_ns
    bench.clock.advance(due - bench.clock.now_ns())
    bench.send(bench.sender.encode(codec.ActuatorCommand((0.0, 0.0))))
    bench.node.service()
    bench.node.service()
    kinds = [type(r.frame).__name__ for r in bench.collect()]
    assert kinds == ["DspStatus", "Encoders", "JointTorques"]
    assert bench.dsp._next_status_ns > due

"""Fault injection: the schema, the bus wrapper, the emulator faults, plausibility, the scenarios.

Everything here runs in lock-step on a simulated clock: deterministic, no
wall-clock assertions.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from pydantic import TypeAdapter

from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.faults import EmulatorFaults
from firmware_emulator.params import PlantParams
from firmware_emulator.sensors import SensorSample, output_noise_sigma_nmm
from hil_bench.bus import codec
from hil_bench.checks.plausibility import Monitor, PlausibilityParams
from hil_bench.control import Measurement, Phase, Reference
from hil_bench.core.clock import SimClock
from hil_bench.faults.bus import FaultBus
from hil_bench.faults.injection import Injection, InjectionError
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.faults import FAULT_KINDS, FaultSpec
from hil_bench.scenario.schema import ScenarioError, load_scenario, load_scenario_text

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"
FAULT_SCENARIOS = [*sorted(SC.glob("fault_*.yaml")), SC / "watchdog_trip.yaml"]
PLAIN_SCENARIOS = sorted(p for p in SC.glob("*.yaml") if not p.stem.startswith("fault_"))
SPEC = TypeAdapter(FaultSpec)
MS = 1_000_000


def quick(**kw: Any) -> RunOptions:
    return RunOptions(recording=False, handle_sigint=False, **kw)


def spec(**kw: Any) -> Any:
    if "at_cycle" not in kw:
        kw.setdefault("at_s", 0.0)
    return SPEC.validate_python(kw)


# -- the shipped fault scenarios ---------------------------------------------------------


def test_every_fault_class_has_a_shipped_scenario():
    kinds = set()
    for p in FAULT_SCENARIOS:
        kinds |= {f.kind_name() for f in load_scenario(p).faults}
    assert kinds == set(FAULT_KINDS), set(FAULT_KINDS) - kinds


@pytest.mark.parametrize("path", FAULT_SCENARIOS, ids=lambda p: p.stem)
@pytest.mark.slow
def test_shipped_fault_scenario_passes_with_its_expected_outcome(path):
    sc = load_scenario(path)
    rep = run_scenario(sc, quick()).report
    failed = [c for c in rep.checks if not c.passed]
    assert rep.passed and not rep.aborted, (rep.abort_reason, failed)
    assert rep.stop.motors_disabled is True
    assert len(rep.injected_faults) == len(sc.faults)
    for entry in rep.injected_faults:
        assert entry.injected, entry
        assert entry.injected_t_s is not None and entry.reaction, entry
    names = {c.name for c in rep.checks}
    for d in sc.expect.detection_list():
        assert f"detections.{d.name}" in names
    if sc.expect.host_stop:
        assert rep.stop_reason.startswith("host safe stop")
    if sc.expect.ride_through is not None:
        assert rep.stop_reason == "end of scenario"


@pytest.mark.slow
def test_plain_scenarios_have_no_detections():
    """No false positives: without faults nothing is detected, nothing is held."""
    for path in PLAIN_SCENARIOS:
        if path.stem == "watchdog_trip":
            continue
        # in lock-step: in real time (realtime_contact) a loaded machine's stalls are real
        # stale answers, judged by that scenario's timing checks against the floor
        rep = run_scenario(load_scenario(path, ["mode=lockstep"]), quick()).report
        assert rep.detections == {}, (path.stem, rep.detections)
        assert rep.frames.missing == 0 and rep.injected_faults == []


@pytest.mark.slow  # every shipped scenario, full length
def test_every_shipped_scenario_passes_its_own_expectations_in_lock_step():
    """A shipped scenario is an example a user starts from: its verdict must be PASS.
    ``realtime_contact`` kept the first plant's switch bounds (a 5 N·mm jump, a 5 % band)
    after the hand-like plant's re-derivation, and failed on every run, in lock-step as
    in real time. In lock-step: real time is judged by the real-time runs themselves."""
    failed = {}
    for path in sorted(SC.glob("*.yaml")):
        rep = run_scenario(load_scenario(path, ["mode=lockstep"]), quick()).report
        if rep.verdict != "PASS":
            failed[path.stem] = [(c.name, c.value, c.limit) for c in rep.checks if not c.passed]
    assert failed == {}


@pytest.mark.slow  # three full runs of the drop scenario
def test_random_drops_are_deterministic_for_a_seed_and_change_with_it():
    path = SC / "fault_bus_drop.yaml"
    a = run_scenario(load_scenario(path), quick()).report
    b = run_scenario(load_scenario(path), quick()).report
    assert a.injected_faults == b.injected_faults and a.metrics == b.metrics
    assert a.detections == b.detections
    c = run_scenario(load_scenario(path, ["seed=99"]), quick()).report
    assert c.injected_faults[0].frames_affected != a.injected_faults[0].frames_affected


@pytest.mark.slow  # two 3 s runs, one with 36 000 extra frames
def test_flood_changes_nothing_the_controller_sees():
    flood = run_scenario(load_scenario(SC / "fault_bus_flood.yaml"), quick()).report
    clean = run_scenario(load_scenario(SC / "fault_bus_flood.yaml", ["faults=[]"]), quick()).report
    assert flood.frames.missing == 0 and flood.frames.sent == clean.frames.sent
    assert flood.metrics == clean.metrics
    assert flood.frames.rejected >= 12 * 2999  # 12 kHz for 3 s, every one rejected
    assert flood.frames.dsp_rejected >= 12 * 2999


def test_an_unexpected_detection_outcome_fails_the_run():
    # the same silence without expecting the host stop is an aborted, failed run
    rep = run_scenario(
        load_scenario(SC / "fault_bus_silence.yaml", ["expect.host_stop=false"]), quick()
    ).report
    assert rep.aborted and not rep.passed and "host safe stop" in rep.abort_reason
    assert rep.stop.motors_disabled
    # a ride-through bound that is too tight fails exactly that check
    rep = run_scenario(
        load_scenario(
            SC / "fault_encoder_glitch.yaml", ["expect.ride_through.max_position_error_deg=0.01"]
        ),
        quick(),
    ).report
    assert [c.name for c in rep.checks if not c.passed] == ["ride_through.max_position_error_deg"]
    # a detection that never happens
    rep = run_scenario(
        load_scenario(SC / "fault_friction_change.yaml", ["expect.detections=[encoder_jump]"]),
        quick(),
    ).report
    bad = [c for c in rep.checks if not c.passed]
    assert [c.name for c in bad] == ["detections.encoder_jump"] and bad[0].value is None


def test_dsp_reset_seen_as_leaving_enabled():
    """Reset at 0.807 s: the restarted status counter is rejected once (a skip), the next
    heartbeat (2 ms later) is accepted, the host sees BOOT and stops at the next cycle."""
    rep = run_scenario(
        load_scenario(
            SC / "fault_dsp_reset.yaml",
            [
                "faults.0.at_s=0.807",
                "expect.detections=[{name: dsp_not_enabled, within_cycles: 3}]",
            ],
        ),
        quick(),
    ).report
    assert rep.passed, [c for c in rep.checks if not c.passed]
    assert "DSP left ENABLED for BOOT" in rep.stop_reason
    assert rep.stop.dsp_state in ("BOOT", "READY")


@pytest.mark.realtime
@pytest.mark.slow
def test_emulator_faults_also_run_in_real_time():
    rep = run_scenario(
        load_scenario(
            SC / "fault_spurious_fault.yaml",
            # margins above this VM's stalls, so only the injected fault ends the run
            [
                "mode=realtime",
                "faults.0.at_s=0.2",
                "dsp.watchdog_ms=100",
                "host.max_missing_cycles=200",
            ],
        ),
        quick(duration_s=0.4, measure_floor=False),
    ).report
    assert rep.injected_faults[0].injected
    assert "internal" in [f.name for f in rep.faults]
    assert rep.stop.motors_disabled


def test_emulator_faults_need_the_in_process_emulator():
    inj = Injection(load_scenario(SC / "fault_torque_stuck.yaml"), SimClock(), lambda *a: None)

    class Remote:
        description = "firmware-emulator process (pid 1)"

    with pytest.raises(InjectionError, match="in-process emulator"):
        inj.attach(can.Bus(interface="virtual", channel="x", ignore_config=True), Remote())


# -- the schema -----------------------------------------------------------------------------

BAD_FAULTS = [
    ("{kind: bus_drop, at_s: 0.5}", "faults.0: give exactly one of count or percent"),
    ("{kind: bus_drop, at_s: 0.5, percent: 150}", "faults.0.percent: Input should be less"),
    ("{kind: bus_drop, at_s: 0.5, count: 1, frames: 2}", "faults.0.frames: unknown key"),
    ("{kind: bus_delay, at_s: 0.5}", "faults.0.delay_ms: required key is missing"),
    ("{kind: bus_corrupt, at_cycle: 5, byte: 9}", "faults.0.byte: Input should be less"),
    ("{kind: bus_drop, at_s: 0.1, count: 1, messages: [NOPE]}", "faults.0.messages: unknown"),
    (
        "{kind: bus_drop, at_s: 0.1, count: 1, messages: [ACTUATOR_CMD]}",
        "faults.0.messages: ACTUATOR_CMD is sent by the host",
    ),
    ("{kind: bus_flood, at_s: 0.1, rate_hz: 100, arbitration_id: 0x100}", "is ACTUATOR_CMD"),
    ("{kind: bus_flood, at_s: 0.1, rate_hz: -3}", "faults.0.rate_hz: Input should be greater"),
    ("{kind: encoder_glitch, at_s: 0.1, counts: 0}", "faults.0.counts: a glitch of 0 counts"),
    ("{kind: encoder_glitch, at_s: 0.1, counts: 5, actuator: 3}", "faults.0.actuator"),
    ("{kind: torque_noise, at_s: 0.1, factor: 0.5}", "faults.0.factor: Input should be greater"),
    ("{kind: dsp_reset, at_s: 0.1, duration_s: 1}", "faults.0: dsp_reset happens at one instant"),
    ("{kind: spurious_fault, at_s: 0.1, fault: meltdown}", "faults.0.fault: Input should be"),
    ("{kind: plate_move, at_s: 0.1}", "faults.0: give exactly one of to_flexion_deg or by_deg"),
    ("{kind: plate_move, at_s: 0.1, to_flexion_deg: 120}", "faults.0.to_flexion_deg"),
    ("{kind: friction_change, at_s: 0.1}", "faults.0.factor: required key is missing"),
    ("{kind: warp_drive, at_s: 0.1}", "faults.0.kind: unknown fault kind 'warp_drive'"),
    ("{at_s: 0.1}", "faults.0.kind: required key is missing"),
    ("{kind: bus_silence, at_s: 0.1, at_cycle: 3}", "faults.0: give exactly one of at_s"),
    ("{kind: bus_silence, at_s: 99}", "faults.0.at_s: starts at 99 s, after the run ends"),
    ("bus_silence", "faults.0: a fault is a mapping with `kind:`"),
]


def test_a_plate_fault_needs_a_plate():
    doc = "name: x\nduration_s: 1\nplant: {plate: {enabled: false}}\nfaults:\n"
    with pytest.raises(ScenarioError, match=r"s.yaml:5: faults.0.kind: there is no plate"):
        load_scenario_text(doc + "  - {kind: plate_remove, at_s: 0.5}\n", "s.yaml")


@pytest.mark.parametrize(("text", "message"), BAD_FAULTS, ids=[m for _, m in BAD_FAULTS])
def test_bad_fault_specs_name_their_key_path(text, message):
    doc = f"name: x\nduration_s: 1\nfaults:\n  - {text}\n"
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(doc, "s.yaml")
    assert message in str(err.value)
    assert str(err.value).startswith("s.yaml:4: ")


def test_bad_expectations_name_their_key_path():
    base = "name: x\nduration_s: 1\nexpect:\n"
    for text, message in [
        ("  detections: [telepathy]", "expect.detections.0.name: Input should be"),
        ("  detections: [{name: e2e_crc, within_cycles: -1}]", "within_cycles: Input should be"),
        ("  ride_through: {max_torque_error_nmm: -3}", "expect.ride_through.max_torque_error"),
        ("  host_stop: maybe", "expect.host_stop: Input should be a valid boolean"),
    ]:
        with pytest.raises(ScenarioError, match=message):
            load_scenario_text(base + text + "\n")


def test_every_kind_round_trips_through_yaml_with_defaults():
    minimal = {
        "bus_drop": {"count": 1},
        "bus_delay": {"delay_ms": 1},
        "bus_flood": {"rate_hz": 10},
        "encoder_glitch": {"counts": 3},
        "torque_offset": {"offset_nmm": 5},
        "torque_noise": {"factor": 2},
        "watchdog_shortened": {"watchdog_ms": 1},
        "plate_move": {"by_deg": 1},
        "friction_change": {"factor": 2},
        "host_stall": {"duration_s": 0.01},
    }
    for kind in FAULT_KINDS:
        f = spec(kind=kind, **minimal.get(kind, {}))
        assert f.kind_name() == kind and f.target in ("host", "bus", "sensor", "firmware", "plant")
        assert SPEC.validate_python(f.model_dump()) == f


# -- the bus wrapper ------------------------------------------------------------------------


class Wire:
    """Host side through a FaultBus, DSP side plain, on one private virtual channel."""

    def __init__(self, faults: list[Any], seed: int = 0) -> None:
        channel = f"fb-{uuid.uuid4().hex[:8]}"
        self.clock = SimClock()
        self.dsp_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        inner = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.bus = FaultBus(inner, list(enumerate(faults)), self.clock, 1000, seed)
        self.bus.arm(0)
        self.dsp_tx = codec.Sender("FINGER_DSP")
        self.host_tx = codec.Sender("HOST")

    def close(self) -> None:
        self.bus.shutdown()
        self.dsp_bus.shutdown()

    def to_host(self, n: int = 1) -> list[can.Message]:
        """One encoder frame per ms from the DSP; what the host receives each time."""
        got: list[can.Message] = []
        for i in range(n):
            self.dsp_bus.send(self.dsp_tx.encode(codec.Encoders((float(i), 0.0), i & 0xF)))
            got += self.host_drain()
            self.clock.advance(MS)
        return got

    def host_drain(self) -> list[can.Message]:
        out = []
        while (m := self.bus.recv(0.0)) is not None:
            out.append(m)
        return out

    def to_dsp(self, n: int = 1) -> list[can.Message]:
        got: list[can.Message] = []
        for _ in range(n):
            self.bus.send(self.host_tx.encode(codec.ActuatorCommand((1.0, 2.0))))
            while (m := self.dsp_bus.recv(0.0)) is not None:
                got.append(m)
            self.clock.advance(MS)
        return got


@pytest.fixture
def wire() -> Iterator[Any]:
    made: list[Wire] = []

    def make(*faults: Any, seed: int = 0) -> Wire:
        w = Wire(list(faults), seed)
        made.append(w)
        return w

    yield make
    for w in made:
        w.close()


def checks(msgs: list[can.Message], node: str = "HOST") -> list[codec.Check]:
    rx = codec.Receiver(node, max_counter_gap=3 if node == "HOST" else 1)
    return [rx.receive(m).check for m in msgs]


def test_wrapper_passes_everything_before_arm_and_outside_the_window(wire):
    w = wire(spec(kind="bus_drop", at_s=0.005, duration_s=0.003, count=100))
    got = w.to_host(10)
    assert len(got) == 7  # cycles 5, 6, 7 dropped
    assert w.bus.affected()[0] == (3, 5 * MS)


def test_drop_percent_is_seeded(wire):
    def kept(seed: int) -> list[bytes]:
        return [
            bytes(m.data) for m in wire(spec(kind="bus_drop", percent=30), seed=seed).to_host(200)
        ]

    a, b, c = kept(1), kept(1), kept(2)
    assert a == b != c and 100 < len(a) < 180


def test_delay_releases_on_the_runners_clock(wire):
    w = wire(spec(kind="bus_delay", delay_ms=2.5, duration_s=0.001))
    w.dsp_bus.send(w.dsp_tx.encode(codec.Encoders((1.0, 0.0), 0)))
    assert w.host_drain() == []
    w.clock.advance(2 * MS)
    assert w.host_drain() == []
    w.clock.advance(MS)
    (m,) = w.host_drain()
    assert checks([m]) == [codec.Check.OK]


def test_duplicate_reorder_corrupt_wrong_dlc_stale_counter(wire):
    assert checks(wire(spec(kind="bus_duplicate", count=2)).to_host(3)) == [
        codec.Check.OK,
        codec.Check.REPEATED_COUNTER,
        codec.Check.OK,
        codec.Check.REPEATED_COUNTER,
        codec.Check.OK,
    ]
    got = wire(spec(kind="bus_reorder")).to_host(4)
    assert [codec.Receiver("HOST").receive(m).frame.cmd_counter for m in got] == [1, 0, 3, 2]
    assert checks(wire(spec(kind="bus_corrupt", count=1)).to_host(2)) == [
        codec.Check.BAD_CRC,
        codec.Check.OK,
    ]
    got = wire(spec(kind="bus_wrong_dlc", dlc=6, count=1)).to_host(2)
    assert len(got[0].data) == 6 and checks(got) == [codec.Check.BAD_DLC, codec.Check.OK]
    # the counter sticks at the last one before the fault; the CRC stays valid
    got = wire(spec(kind="bus_stale_counter", at_s=0.002, count=2)).to_host(5)
    assert checks(got) == [
        codec.Check.OK,
        codec.Check.OK,
        codec.Check.REPEATED_COUNTER,
        codec.Check.REPEATED_COUNTER,
        codec.Check.OK,
    ]


def test_to_dsp_direction_and_silence(wire):
    w = wire(spec(kind="bus_corrupt", direction="to_dsp", count=1))
    assert checks(w.to_dsp(2), "FINGER_DSP") == [codec.Check.BAD_CRC, codec.Check.OK]
    w = wire(spec(kind="bus_silence", duration_s=0.003))
    assert len(w.to_dsp(5)) == 2 and len(w.to_host(5)) == 5  # silence over after 3 ms
    w = wire(spec(kind="bus_silence", duration_s=0.003))
    assert len(w.to_host(5)) == 2


def test_flood_rate_on_both_sides(wire):
    w = wire(spec(kind="bus_flood", rate_hz=5000, duration_s=0.010, arbitration_id=0x7F0))
    got = w.to_host(12)
    flood = [m for m in got if m.arbitration_id == 0x7F0]
    assert len(flood) == 50 and len(got) - len(flood) == 12
    assert set(checks(flood)) == {codec.Check.UNKNOWN_ID}
    dsp_side = []
    while (m := w.dsp_bus.recv(0.0)) is not None:
        dsp_side.append(m)
    assert len(dsp_side) == 50


# -- emulator faults ------------------------------------------------------------------------


def _dsp() -> Dsp:
    return Dsp(PlantParams(), DspConfig(), seed=3, initial_joint_deg=(0.0, 20.0))


def _sample() -> SensorSample:
    return SensorSample((-20.0, 20.0), (1.25, 40.5), (False, False))


def test_sensor_faults_alter_samples_only_in_their_window():
    dsp = _dsp()
    faults = EmulatorFaults(
        dsp,
        [
            (0, spec(kind="encoder_glitch", at_cycle=2, duration_s=0.001, counts=-250)),
            (1, spec(kind="torque_offset", at_cycle=3, offset_nmm=10, joint=2)),
            (2, spec(kind="torque_saturated", at_cycle=5, joint=1, sign="negative")),
        ],
        1000,
    )
    hook = dsp.sensor_hook
    assert hook is not None
    assert hook(_sample(), 2 * MS) == _sample()  # not armed yet
    faults.arm(0)
    assert hook(_sample(), 1 * MS) == _sample()
    assert hook(_sample(), 2 * MS).actuator_deg == (-20.25, 20.0)
    s = hook(_sample(), 3 * MS)
    assert s.actuator_deg == (-20.0, 20.0) and s.joint_torque_nmm == (1.25, 50.5)
    s = hook(_sample(), 5 * MS)
    assert s.joint_torque_nmm == (-1500.0, 50.5) and s.saturated == (True, False)
    assert [r.samples for r in faults.records] == [1, 2, 1]


def test_frozen_and_stuck_hold_their_first_value_and_noise_is_seeded():
    dsp = _dsp()
    faults = EmulatorFaults(
        dsp,
        [
            (0, spec(kind="encoder_frozen", actuator="both")),
            (1, spec(kind="torque_stuck", joint=2)),
            (2, spec(kind="torque_noise", factor=10, joint=1)),
        ],
        1000,
        seed=5,
    )
    faults.arm(0)
    hook = dsp.sensor_hook
    assert hook is not None
    first = hook(_sample(), 0)
    later = hook(SensorSample((-25.0, 25.0), (0.0, 99.0), (False, False)), MS)
    assert later.actuator_deg == first.actuator_deg == (-20.0, 20.0)
    assert later.joint_torque_nmm[1] == 40.5
    noisy = [hook(_sample(), k * MS).joint_torque_nmm[0] for k in range(200)]
    # ×10 of the noise the host sees (after the chain's low-pass): extra σ·sqrt(10² − 1)
    sigma = output_noise_sigma_nmm(dsp.plant_params.sensors, dsp.config.period_us * 1e-6)
    spread = (sum((x - 1.25) ** 2 for x in noisy) / len(noisy)) ** 0.5
    assert 0.5 * 10 * sigma < spread < 1.5 * 10 * sigma
    again = EmulatorFaults(_dsp(), [(2, spec(kind="torque_noise", factor=10, joint=1))], 1000, 5)
    again.arm(0)
    h2 = again.dsp.sensor_hook
    assert h2 is not None
    again_noisy = [h2(_sample(), k * MS).joint_torque_nmm[0] for k in range(202)]
    assert again_noisy[2:] == noisy  # the first injector drew twice before


def test_firmware_and_plant_faults_apply_and_revert_on_time():
    dsp = _dsp()
    dsp.state = codec.DspState.ENABLED
    plate0 = dsp.plant_params.plate
    friction0 = dsp.plant_params.actuator2.coulomb_friction_nmm
    faults = EmulatorFaults(
        dsp,
        [
            (0, spec(kind="watchdog_shortened", at_cycle=1, duration_s=0.002, watchdog_ms=0.5)),
            (1, spec(kind="plate_move", at_cycle=1, duration_s=0.002, to_flexion_deg=30)),
            (2, spec(kind="friction_change", at_cycle=1, factor=2, actuator=2)),
            (3, spec(kind="spurious_fault", at_cycle=4, fault="over_torque")),
        ],
        1000,
    )
    faults.arm(0)
    assert dsp.time_hook is not None
    dsp.time_hook(MS)
    assert dsp.config.watchdog_ms == 0.5 and dsp.plant_params.plate.flexion_deg == 30
    assert dsp.plant_params.actuator2.coulomb_friction_nmm == 2 * friction0
    assert dsp.plant_params.actuator1 == PlantParams().actuator1
    dsp.time_hook(3 * MS)
    assert dsp.config.watchdog_ms == 10.0 and dsp.plant_params.plate == plate0
    assert dsp.plant_params.actuator2.coulomb_friction_nmm == 2 * friction0  # no end
    out = dsp.time_hook(4 * MS)
    assert dsp.state is codec.DspState.FAULT and out  # the FAULT status frame goes out


# -- plausibility -------------------------------------------------------------------------


def _monitor(**kw: Any) -> Monitor:
    m = Monitor(PlausibilityParams(**kw), 0.001)
    m.armed = True
    return m


def _meas(e: tuple[float, float], t: tuple[float, float] = (0.0, 40.0)) -> Measurement:
    return Measurement(((e[0] + e[1]) / 2, (e[1] - e[0]) / 2), t)


def _feed(m: Monitor, cycle: int, e: tuple[float, float], **kw: Any) -> list[str]:
    names = [n for n, _ in m.check(_meas(e, **kw), e, codec.SensorStatus.OK, cycle, 40.0)]
    if not names:
        m.accept(e, cycle)
    return names


def test_encoder_jump_against_the_prediction():
    m = _monitor()
    for k in range(5):  # moving 0.02 deg per cycle on actuator 2
        assert _feed(m, k, (0.0, 0.02 * k), t=(0.0, 40.0 + (k % 3))) == []
    assert _feed(m, 5, (0.0, 0.10 + 0.2)) == ["encoder_jump"]
    assert _feed(m, 6, (0.0, 0.12), t=(0.0, 41.0)) == []  # back on the track: accepted
    # after two held cycles the tolerance has grown with (n dt)^2
    assert _feed(m, 9, (0.0, 0.18 + 0.5), t=(0.0, 42.0)) == []


def test_torque_range_stuck_and_free_space_direction():
    m = _monitor(stuck_cycles=5)
    assert _feed(m, 0, (0.0, 0.0), t=(1460.0, 40.0)) == ["torque_out_of_range"]
    for k in range(1, 5):
        assert _feed(m, k, (0.0, 0.0), t=(1.0, 40.0 + k)) == []
    assert _feed(m, 5, (0.0, 0.0), t=(1.0, 40.0)) == ["torque_stuck"]
    m = _monitor()
    m.observe(Phase.FREE, Reference(0.0, (0.0, 20.0), (0.0, 20.0)))
    assert _feed(m, 0, (0.0, 0.0), t=(0.0, 40.0 - 70.0)) == ["torque_implausible"]
    assert _feed(m, 1, (0.0, 0.0), t=(0.0, 40.0 + 70.0)) == []  # a contact pushes back: fine
    m.observe(Phase.CONTACT, Reference(0.0, (0.0, 20.0), (0.0, 20.0)))
    assert _feed(m, 2, (0.0, 0.0), t=(0.0, 40.0 - 70.0)) == []


def test_frozen_encoder_needs_reference_motion_in_free_space():
    m = _monitor(frozen_cycles=10, frozen_min_motion_deg=0.1)
    found = []
    for k in range(15):
        q2 = 10.0 + 0.02 * k
        m.observe(Phase.FREE, Reference(k * 0.001, (0.0, q2), (0.0, 20.0)))
        found += _feed(m, k, (-10.0, 10.0), t=(float(k % 2), 40.0 + k % 3))
    assert "encoder_frozen" in found
    m = _monitor(frozen_cycles=10)
    for k in range(15):  # standing still: an unchanged encoder is expected
        m.observe(Phase.FREE, Reference(k * 0.001, (0.0, 10.0), (0.0, 0.0)))
        assert _feed(m, k, (-10.0, 10.0), t=(float(k % 2), 40.0 + k % 3)) == []


def test_a_saturated_sensor_status_bit_alone_is_out_of_range_a_fault_bit_is_not():
    """The status bits are read as plain ints (faster than IntFlag ops): the same verdicts."""
    S = codec.SensorStatus
    for status, expected in [
        (S.SENSOR1_SATURATED, ["torque_out_of_range"]),
        (S.SENSOR2_SATURATED, ["torque_out_of_range"]),
        (S.SENSOR1_FAULT | S.SENSOR2_FAULT, []),
        (S.OK, []),
    ]:
        m = _monitor()
        e = (0.0, 0.0)
        assert [n for n, _ in m.check(_meas(e), e, status, 0, 40.0)] == expected, status

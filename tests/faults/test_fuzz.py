"""Bad input everywhere it enters (Hypothesis, derandomized so CI is repeatable).

- Random frames into the codec and into the emulator's frame handler: never an
  exception; every frame that is not a genuinely valid one is counted as rejected.
- Random, structurally valid but semantically wrong YAML into the scenario
  loader: a ``ScenarioError`` whose every line names file, line and key path,
  never any other exception.
- Random fault schedules through a short lock-step run: the run ends with a
  report, never with an internal error, and the motors end disabled.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any

import can
import pytest
import yaml
from budgets import examples
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hil_bench.run.runner as runner_module
from firmware_emulator.dsp import Dsp, DspConfig
from firmware_emulator.params import PlantParams
from hil_bench.bus.codec import Check, DspState, Receiver, contract
from hil_bench.run.peer import InProcessEmulator
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.faults import FAULT_KINDS
from hil_bench.scenario.schema import Scenario, ScenarioError, load_scenario_text

ROOT = Path(__file__).resolve().parents[2]
BASE: dict[str, Any] = yaml.safe_load((ROOT / "scenarios" / "glass_plate_contact.yaml").read_text())
FUZZ = settings(deadline=None, derandomize=True, database=None)
REJECTED = {c for c in Check if c not in (Check.OK, Check.NOT_FOR_US)}

# -- frames ---------------------------------------------------------------------------------

ids = st.one_of(st.sampled_from(sorted(contract().by_id)), st.integers(0, 0x7FF))
frames = st.builds(
    lambda arb, data, ext, remote, err, fd: can.Message(
        arbitration_id=arb if not ext else arb | 0x10000,
        data=data if not remote else b"",
        dlc=len(data),
        is_extended_id=ext,
        is_remote_frame=remote,
        is_error_frame=err,
        is_fd=fd,
        check=False,
    ),
    ids,
    st.binary(min_size=0, max_size=8),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.booleans(),
)


def _valid_for(rx_node: str, msg: can.Message) -> bool:
    """Whether a frame is genuinely valid for a fresh receiver (right id, length and CRC)."""
    c = contract()
    m = c.by_id.get(msg.arbitration_id)
    if m is None or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
        return False
    if len(msg.data) != m.length:
        return False
    return c.crc(msg.arbitration_id, msg.data, msg.data[1] & 0xF) == msg.data[0]


@examples(600)
def test_random_frames_into_the_codec_are_rejected_and_counted(max_examples: int) -> None:
    @settings(FUZZ, max_examples=max_examples)
    @given(st.lists(frames, min_size=1, max_size=20), st.sampled_from(["HOST", "FINGER_DSP"]))
    def check(msgs, node) -> None:
        rx = Receiver(node, max_counter_gap=3)
        for msg in msgs:
            before = dict(rx.counts)
            result = rx.receive(msg)
            changed = {k for k in Check if rx.counts[k] != before[k]}
            assert changed == {result.check} and rx.counts[result.check] == before[result.check] + 1
            assert (result.frame is not None) == (result.check is Check.OK)
            if result.check is Check.OK:
                assert _valid_for(node, msg)
            elif result.check is not Check.NOT_FOR_US:
                assert result.check in REJECTED

    check()


@examples(300)
def test_random_frames_into_the_emulators_frame_handler_never_raise(max_examples: int) -> None:
    @settings(FUZZ, max_examples=max_examples)
    @given(st.lists(frames, min_size=1, max_size=30), st.sampled_from(list(DspState)[:3]))
    def check(msgs, state) -> None:
        dsp = Dsp(PlantParams(), DspConfig(), seed=1, now_ns=0, initial_joint_deg=(0.0, 20.0))
        dsp.state = state
        now = 30_000_000
        for msg in msgs:
            before = dsp.counters.rejected
            out = dsp.on_frame(msg, now)
            assert all(isinstance(m, can.Message) for m in out)
            own = msg.arbitration_id in contract().sent_by("FINGER_DSP") and not (
                msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd
            )
            if not own and not _valid_for("FINGER_DSP", msg):
                assert dsp.counters.rejected == before + 1
            now += 1_000_000
        assert dsp.state in DspState

    check()


# -- scenarios ------------------------------------------------------------------------------

#: ``file:line: key.path: message`` (a key may itself hold any character, even ": ")
LINE = re.compile(r"^<fuzz>:\d+: (?!<top level>)\S.*: .+$")

wrong_values = st.one_of(
    st.text(max_size=12),
    st.integers(-(10**12), 10**12),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.none(),
    st.lists(st.integers(-5, 5), max_size=3),
    st.dictionaries(st.text(max_size=6), st.integers(), max_size=2),
)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


PATHS = _paths(BASE)
PARAM_NAMES = sorted(
    {name for t in FAULT_KINDS.values() for name in t.model_fields} | {"speed", "bogus", "count"}
)

fault_entries = st.fixed_dictionaries(
    {"kind": st.one_of(st.sampled_from(sorted(FAULT_KINDS)), st.text(max_size=8))},
    optional={
        "at_s": st.one_of(st.floats(-1, 10), st.text(max_size=3)),
        "at_cycle": st.integers(-5, 10_000),
        "duration_s": st.one_of(st.floats(-1, 2), st.none()),
    },
).flatmap(
    lambda d: st.dictionaries(st.sampled_from(PARAM_NAMES), wrong_values, max_size=3).map(
        lambda extra: {**extra, **d}
    )
)


def _set(doc: dict[str, Any], path: tuple[Any, ...], value: Any) -> None:
    node = _get(doc, path[:-1])  # an earlier mutation may have replaced a parent
    last = path[-1]
    if isinstance(node, dict) or (
        isinstance(node, list) and isinstance(last, int) and last < len(node)
    ):
        node[last] = value


@st.composite
def wrong_scenarios(draw: st.DrawFn) -> dict[str, Any]:
    doc = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 3))):
        what = draw(st.sampled_from(["value", "value", "unknown_key", "fault", "expect"]))
        if what == "value":
            _set(doc, draw(st.sampled_from(PATHS)), draw(wrong_values))
        elif what == "unknown_key":
            maps = [p for p in PATHS if isinstance(_get(doc, p), dict)] + [()]
            node = _get(doc, draw(st.sampled_from(maps)))
            if isinstance(node, dict):
                node[draw(st.text(min_size=1, max_size=8))] = draw(wrong_values)
        elif what == "fault":
            doc["faults"] = draw(st.lists(fault_entries, min_size=1, max_size=3))
        else:
            doc["expect"] = draw(
                st.fixed_dictionaries(
                    {},
                    optional={
                        "detections": st.lists(
                            st.one_of(
                                st.text(max_size=10),
                                st.dictionaries(
                                    st.sampled_from(["name", "within_cycles", "x"]), wrong_values
                                ),
                            ),
                            max_size=3,
                        ),
                        "detect_within_cycles": wrong_values,
                        "ride_through": st.one_of(
                            wrong_values,
                            st.dictionaries(
                                st.sampled_from(["max_torque_error_nmm", "max_pos", "x"]),
                                wrong_values,
                            ),
                        ),
                        "host_stop": wrong_values,
                        "faults": st.lists(st.text(max_size=8), max_size=2),
                    },
                )
            )
    return doc


def _get(doc: Any, path: tuple[Any, ...]) -> Any:
    node = doc
    for p in path:
        try:
            node = node[p]
        except (KeyError, IndexError, TypeError):
            return None
    return node


@examples(200)
def test_wrong_yaml_is_a_scenario_error_with_a_key_path(max_examples: int) -> None:
    @settings(FUZZ, max_examples=max_examples, suppress_health_check=[HealthCheck.too_slow])
    @given(wrong_scenarios())
    def check(doc) -> None:
        text = yaml.safe_dump(doc, sort_keys=False, allow_unicode=True)
        try:
            sc = load_scenario_text(text, "<fuzz>")
        except ScenarioError as exc:
            lines = str(exc).splitlines()
            assert lines
            for line in lines:
                assert LINE.match(line), line
        else:
            assert isinstance(sc, Scenario)

    check()


# -- random fault schedules -----------------------------------------------------------------

BUS_KIND_PARAMS: dict[str, st.SearchStrategy[dict[str, Any]]] = {
    "bus_drop": st.fixed_dictionaries({"percent": st.floats(1, 100)}),
    "bus_delay": st.fixed_dictionaries({"delay_ms": st.floats(0.1, 20)}),
    "bus_duplicate": st.just({}),
    "bus_reorder": st.just({}),
    "bus_corrupt": st.fixed_dictionaries({"byte": st.integers(0, 7), "xor": st.integers(1, 255)}),
    "bus_stale_counter": st.just({}),
    "bus_wrong_dlc": st.fixed_dictionaries({"dlc": st.integers(0, 8)}),
    "bus_flood": st.fixed_dictionaries({"rate_hz": st.floats(100, 20_000)}),
    "bus_silence": st.just({}),
    "encoder_glitch": st.fixed_dictionaries({"counts": st.integers(1, 100_000)}),
    "torque_offset": st.fixed_dictionaries({"offset_nmm": st.floats(1, 1400)}),
    "torque_stuck": st.just({}),
    "dsp_reset": st.just({}),
    "plate_remove": st.just({}),
}


@st.composite
def schedules(draw: st.DrawFn) -> list[dict[str, Any]]:
    out = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(sorted(BUS_KIND_PARAMS)))
        entry = {"kind": kind, "at_cycle": draw(st.integers(0, 150)), **draw(BUS_KIND_PARAMS[kind])}
        if kind.startswith("bus_") and kind not in ("bus_flood", "bus_silence"):
            entry["direction"] = draw(st.sampled_from(["to_host", "to_dsp", "both"]))
        if kind != "dsp_reset" and draw(st.booleans()):
            entry["duration_s"] = draw(st.floats(0.001, 0.1))
        out.append(entry)
    return out


class WatchedEmulator(InProcessEmulator):
    """The in-process emulator, kept where the test can read the DSP's own state."""

    last: WatchedEmulator | None = None

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        WatchedEmulator.last = self


MOTORS_OFF = (DspState.BOOT, DspState.READY, DspState.FAULT)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@examples(25)
def test_random_fault_schedules_end_in_a_report_with_the_motors_off(
    monkeypatch, max_examples: int
) -> None:
    """Whatever the faults, the DSP itself ends with its motors off, and the report says
    so whenever the host could see it (a bus fault may hide the DSP's last status: then
    the report must not claim more than the host saw)."""

    @settings(FUZZ, max_examples=max_examples)
    @given(schedules())
    def check(faults) -> None:
        monkeypatch.setattr(runner_module, "InProcessEmulator", WatchedEmulator)
        WatchedEmulator.last = None
        doc = copy.deepcopy(BASE)
        doc["faults"] = faults
        doc["expect"] = {}
        doc["duration_s"] = 0.25
        sc = load_scenario_text(yaml.safe_dump(doc), "<fuzz>")
        rep = run_scenario(sc, RunOptions(recording=False, handle_sigint=False)).report
        internal = [e for e in rep.events if e.text.startswith("internal error")]
        assert not internal, internal
        assert len(rep.injected_faults) == len(faults)
        assert WatchedEmulator.last is not None
        dsp_state = WatchedEmulator.last.dsp.state
        assert dsp_state in MOTORS_OFF, (dsp_state, rep.stop)
        stop = rep.stop
        assert stop.motors_disabled is (stop.dsp_state in {s.name for s in MOTORS_OFF})
        if stop.motors_disabled or not any(f["kind"].startswith("bus_") for f in faults):
            assert stop.motors_disabled is True and stop.dsp_state == dsp_state.name

    check()

"""Bad input (issue 10, items 6-11): exit 2 and one message naming file, line and key
(or the option), never a traceback, never a half-written run folder."""

from __future__ import annotations

import threading
import typing
from pathlib import Path
from typing import Any

import pytest
from budgets import examples
from click.testing import CliRunner, Result
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from hil_bench.cli import main
from hil_bench.core.declared import describe
from hil_bench.core.yamlsource import MAX_BYTES, MAX_DEPTH, MAX_NODES
from hil_bench.output.paths import make_run_dir
from hil_bench.run.firmware_emulator import main as emulator_main
from hil_bench.scenario.schema import Scenario, ScenarioError, load_scenario_text

ROOT = Path(__file__).resolve().parents[2]
BASE = (ROOT / "scenarios" / "glass_plate_contact.yaml").read_text()
#: A scenario short enough that a run that wrongly starts costs little.
TINY = """\
name: tiny
description: a hold, a few cycles
duration_s: 0.02
reference:
  abduction: [{hold_deg: 0}]
  flexion: [{hold_deg: 10}]
"""


def _bomb(levels: int) -> str:
    """An alias bomb: 9 ** levels values from a few hundred bytes."""
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels + 1):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return "\n".join(lines)


def _invoke(cli: Any, args: list[str]) -> Result:
    return CliRunner().invoke(cli, args, catch_exceptions=True)


def _refused(res: Result, *fragments: str) -> str:
    """Exit 2, no exception escaped, every fragment in the output; returns the output."""
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    for f in fragments:
        assert f in res.output, res.output
    return res.output


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    f = tmp_path / "tiny.yaml"
    f.write_text(TINY)
    return f


# -- 6: YAML resource attacks ----------------------------------------------------------


def test_alias_bomb_in_a_file_is_refused_with_file_and_line(tmp_path: Path) -> None:
    # bus.args takes any value, so the expanded bomb used to pass validation (exit 0)
    text = TINY + "bus:\n  args:\n" + "\n".join("    " + ln for ln in _bomb(6).splitlines())
    assert len(_bomb(6)) < 1000 and MAX_NODES < 9**6
    f = tmp_path / "bomb.yaml"
    f.write_text(text)
    out = _refused(_invoke(main, ["validate", str(f)]), f"{f}:", "alias")
    assert len(out.strip().splitlines()) == 1


def test_deep_nesting_is_refused_not_a_recursion_error(tmp_path: Path) -> None:
    f = tmp_path / "deep.yaml"
    f.write_text(TINY + "bus:\n  args:\n    x: " + "[" * 900 + "]" * 900 + "\n")
    _refused(_invoke(main, ["validate", str(f)]), f"{f}:9:", "nested more than")
    g = tmp_path / "deep2.yaml"
    g.write_text("{a: " * 900 + "}" * 900)
    _refused(_invoke(main, ["validate", str(g)]), f"{g}:1:", "nested more than")


def test_nesting_within_the_bound_is_accepted() -> None:
    depth = MAX_DEPTH - 3  # the scenario and bus.args levels around it
    text = TINY + "bus:\n  args:\n    x: " + "[" * depth + "]" * depth + "\n"
    assert load_scenario_text(text).bus is not None


@pytest.mark.parametrize(
    "value",
    ["[" * 900 + "]" * 900, "[&a [1,1,1,1,1,1,1,1,1], " + _bomb(6).replace("\n", ", ") + "]"],
    ids=["nesting", "alias-bomb"],
)
def test_set_values_are_bounded_like_files(tiny: Path, value: str) -> None:
    flow = value.replace("l0: ", "").replace(": &", " &") if "&l0" in value else value
    for i in range(1, 7):
        flow = flow.replace(f"l{i} &l{i}", f"&l{i}")
    out = _refused(_invoke(main, ["validate", str(tiny), "--set", f"bus.args.x={flow}"]))
    assert "--set bus.args.x" in out


def test_an_int_of_thousands_of_digits_names_line_and_key(tiny: Path) -> None:
    tiny.write_text(TINY + "seed: " + "9" * 5000 + "\n")
    out = _refused(_invoke(main, ["validate", str(tiny)]), f"{tiny}:7: seed:")
    assert len(out.strip().splitlines()) == 1


def test_an_oversized_file_is_refused(tiny: Path) -> None:
    tiny.write_text(TINY + ("# padding\n" * (MAX_BYTES // 10 + 1)))
    _refused(_invoke(main, ["validate", str(tiny)]), str(tiny), "larger than")


def test_plant_files_of_the_emulator_are_bounded(tmp_path: Path) -> None:
    f = tmp_path / "plant.yaml"
    f.write_text("plate:\n  stiffness_nmm_per_deg: " + "[" * 900 + "]" * 900 + "\n")
    _refused(_invoke(emulator_main, [*NO_BUS, "--plant", str(f)]), f"{f}:2:", "nested more than")


def test_pytest_collection_of_a_bomb_is_bounded(pytester: pytest.Pytester) -> None:
    d = pytester.mkdir("scenarios")
    (d / "bomb.yaml").write_text(TINY + "bus:\n  args:\n    x: " + "[" * 900 + "]" * 900)
    res = pytester.runpytest_inprocess(str(d))
    res.assert_outcomes(errors=1)
    res.stdout.fnmatch_lines(["*bomb.yaml:9*nested more than*"])


# -- 7: numbers the schema accepts but the run cannot handle ---------------------------

NUMBERS = [
    ("faults=[{kind: host_stall, at_s: 0.1, duration_s: .inf}]", "faults.0.duration_s"),
    ("faults=[{kind: host_stall, at_s: 0.1, duration_s: 1e300}]", "faults.0.duration_s"),
    ("faults=[{kind: host_stall, at_cycle: 1000000000000, duration_s: 0.1}]", "at_cycle"),
    (
        "reference.abduction=[{sine_amplitude_deg: 1, sine_frequency_hz: 1, phase_deg: .nan}]",
        "reference.abduction.0.phase_deg",
    ),
    ("host.enable_timeout_ms=.inf", "host.enable_timeout_ms"),
    ("host.stop_timeout_ms=.inf", "host.stop_timeout_ms"),
    ("host.torque_window_after_switch_s=.inf", "host.torque_window_after_switch_s"),
    (
        "reference.flexion=[{from_deg: 0, to_deg: 10, duration_s: 1e-320}]",
        "reference.flexion.0.duration_s",
    ),
    ("expect.safe_stop_ms=.inf", "expect.safe_stop_ms"),
    ("expect.tracking={joint2_torque_rmse_nmm: .inf}", "expect.tracking.joint2_torque_rmse_nmm"),
    ("expect.timing={p99_compute_us: .inf}", "expect.timing.p99_compute_us"),
    ("bus={bitrate: 100000000000}", "bus.bitrate"),
]


@pytest.mark.parametrize(("override", "key"), NUMBERS, ids=[k for _, k in NUMBERS])
def test_numbers_the_run_cannot_handle_are_refused(override: str, key: str) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(BASE, "base.yaml", [override])
    assert f"{key}:" in str(info.value)


def _numeric(ann: Any) -> bool:
    if ann is float or ann is int:
        return True
    return any(_numeric(a) for a in typing.get_args(ann))


def _models(ann: Any) -> list[type[BaseModel]]:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return [ann]
    return [m for a in typing.get_args(ann) for m in _models(a)]


def _bounds(metadata: list[Any]) -> tuple[bool, bool]:
    lo = any(
        getattr(m, "ge", None) is not None or getattr(m, "gt", None) is not None for m in metadata
    )
    hi = any(
        getattr(m, "le", None) is not None or getattr(m, "lt", None) is not None for m in metadata
    )
    return lo, hi


def _item_metadata(ann: Any) -> list[Any]:
    out: list[Any] = []
    for a in typing.get_args(ann):
        out += list(getattr(a, "metadata", [])) + _item_metadata(a)
    return out


def _unbounded(model: type[BaseModel], seen: set[type[BaseModel]]) -> list[str]:
    if model in seen:
        return []
    seen.add(model)
    out: list[str] = []
    for name, field in model.model_fields.items():
        for sub in _models(field.annotation):
            out += _unbounded(sub, seen)
        if not _numeric(field.annotation):
            continue
        lo, hi = _bounds(field.metadata)
        if not field.metadata:  # bounds on the items, e.g. tuple[Annotated[float, Field()], ...]
            lo, hi = _bounds(_item_metadata(field.annotation))
        if not (lo and hi and field.description):
            out.append(f"{model.__name__}.{name}")
    return out


def test_every_number_of_every_declared_model_is_bounded_with_a_reason() -> None:
    assert _unbounded(Scenario, set()) == []


FLOAT_KEYS = [r["key"] for r in describe(Scenario) if isinstance(r["default"], float)]


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_no_float_anywhere_takes_nan_or_infinity(value: str) -> None:
    assert len(FLOAT_KEYS) > 50  # controller, plant, dsp, host: every float with a default
    for key in FLOAT_KEYS:
        with pytest.raises(ScenarioError) as info:
            load_scenario_text(BASE, "base.yaml", [f"{key}={value}"])
        assert key in str(info.value)


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0", "1e9"])
def test_run_duration_must_be_finite_and_bounded(tiny: Path, tmp_path: Path, value: str) -> None:
    out = tmp_path / "runs"
    _refused(
        _invoke(main, ["run", str(tiny), "--duration", value, "--out", str(out)]), "--duration"
    )
    assert not out.exists()


@pytest.mark.parametrize(
    "args",
    [
        ["soak", "{f}", "--minutes", "nan"],
        ["soak", "{f}", "--minutes", "inf"],
        ["soak", "{f}", "--runs", "1", "--max-rss-growth-mb", "nan"],
        ["sweep", "{f}", "--grid", "seed=1,2", "--tau", "nan", "--out", "{o}"],
        ["sweep", "{f}", "--grid", "seed=1,2", "--band-pct", "nan", "--out", "{o}"],
    ],
    ids=lambda a: " ".join(a[2:4] if a[2].startswith("--") else a[4:6]),
)
def test_float_options_must_be_finite(tiny: Path, tmp_path: Path, args: list[str]) -> None:
    argv = [a.format(f=tiny, o=tmp_path / "o") for a in args]
    option = next(
        a for a in argv if a in ("--minutes", "--max-rss-growth-mb", "--tau", "--band-pct")
    )
    _refused(_invoke(main, argv), option)
    assert not (tmp_path / "o").exists()


#: An interface python-can does not have: an option not checked before the bus opens fails
#: there (exit 1) instead of starting an emulator that runs until it is stopped.
NO_BUS = ["--interface", "no_such_interface"]


def test_emulator_options_are_bounded() -> None:
    _refused(_invoke(emulator_main, [*NO_BUS, "--watchdog-ms", "nan"]), "--watchdog-ms")
    _refused(_invoke(emulator_main, [*NO_BUS, "--initial", "nan", "0"]), "--initial")


# -- 8: output paths, checked before the run --------------------------------------------


def test_run_out_naming_a_file(tiny: Path, tmp_path: Path) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    _refused(_invoke(main, ["run", str(tiny), "--out", str(f)]), "--out", "is a file")
    assert f.read_text() == "x"


def test_run_out_in_an_unwritable_place(tiny: Path) -> None:
    # /proc/self is a folder nobody, root included, can create files in
    _refused(_invoke(main, ["run", str(tiny), "--out", "/proc/self/runs"]), "--out")


def test_run_junit_naming_a_folder_is_refused_before_the_run(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "runs"
    _refused(
        _invoke(main, ["run", str(tiny), "--out", str(out), "--junit", str(tmp_path)]),
        "--junit",
        "is a folder",
    )
    assert not out.exists()  # nothing ran


@pytest.mark.parametrize("command", ["sweep", "compare"])
def test_sweep_and_compare_out_naming_a_file(tiny: Path, tmp_path: Path, command: str) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    extra = ["--grid", "seed=1,2"] if command == "sweep" else []
    _refused(_invoke(main, [command, str(tiny), *extra, "--out", str(f)]), "--out", "is a file")
    assert f.read_text() == "x"


def test_soak_json_naming_a_folder_is_refused_before_the_soak(tiny: Path, tmp_path: Path) -> None:
    res = _invoke(main, ["soak", str(tiny), "--runs", "1", "--json", str(tmp_path)])
    out = _refused(res, "--json", "is a folder")
    assert "runs," not in out  # the soak did not run


def test_replay_scenario_naming_a_folder(tiny: Path, tmp_path: Path) -> None:
    log = tmp_path / "traffic.log"
    log.write_text("")
    _refused(
        _invoke(main, ["replay", str(log), "--scenario", str(tiny.parent), "--out", str(tmp_path)]),
        "--scenario",
        "is a folder",
    )


def test_soak_file_naming_a_folder(tiny: Path) -> None:
    _refused(_invoke(main, ["soak", str(tiny.parent), "--runs", "1"]), "is a folder")


# -- 10: run folders are created atomically and uniquely ---------------------------------


def test_run_folders_made_at_the_same_instant_are_distinct(tmp_path: Path) -> None:
    n = 16
    barrier = threading.Barrier(n)
    made: list[Path] = []

    def make() -> None:
        barrier.wait()
        made.append(make_run_dir(tmp_path, "20260101-000000-same"))

    threads = [threading.Thread(target=make) for _ in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(made)) == n
    assert all(d.is_dir() and not any(d.iterdir()) for d in made)


def test_two_scenarios_with_one_name_in_one_pytest_session_keep_both_runs(
    pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch
) -> None:
    import datetime as real_dt

    import hil_bench.pytest_plugin as plugin

    class FrozenDatetime(real_dt.datetime):
        @classmethod
        def now(cls, tz: Any = None) -> FrozenDatetime:
            return cls(2026, 1, 1, 12, 0, 0)

    class FrozenModule:
        datetime = FrozenDatetime

    monkeypatch.setattr(plugin, "_dt", FrozenModule)  # both runs in "the same second"
    d = pytester.mkdir("scenarios")
    (d / "a.yaml").write_text(TINY)
    (d / "b.yaml").write_text(TINY.replace("hold_deg: 10", "hold_deg: 12"))
    out = pytester.path / "out"
    res = pytester.runpytest_inprocess(str(d), "--hil-out", str(out))
    res.assert_outcomes(passed=2)
    runs = sorted(p.name for p in out.iterdir())
    assert runs == ["20260101-120000-tiny", "20260101-120000-tiny-2"]
    assert all((out / r / "report.json").is_file() for r in runs)


# -- 11: smaller ------------------------------------------------------------------------


def test_emulator_seed_must_be_a_valid_seed() -> None:
    _refused(_invoke(emulator_main, [*NO_BUS, "--seed", "-1"]), "--seed")


def test_emulator_initial_angles_must_be_in_the_joint_range() -> None:
    _refused(
        _invoke(emulator_main, [*NO_BUS, "--initial", "999", "999"]), "--initial", "abduction_deg"
    )


@pytest.mark.parametrize("cli", [main, emulator_main], ids=["hil-bench", "firmware-emulator"])
def test_negative_bitrate_is_refused(cli: Any, tiny: Path) -> None:
    args = ["run", str(tiny), "--interface", "virtual"] if cli is main else NO_BUS
    _refused(_invoke(cli, [*args, "--bitrate", "-500000"]), "--bitrate")


def test_connect_not_a_url_is_refused_before_the_run(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "runs"
    res = _invoke(main, ["run", str(tiny), "--out", str(out), "--connect", "not a url"])
    _refused(res, "--connect", "rerun+http://")
    assert not out.exists() or not any(out.iterdir())


def test_validate_on_a_folder_without_scenarios_is_exit_2(tmp_path: Path) -> None:
    _refused(_invoke(main, ["validate", str(tmp_path)]), "no scenario files", str(tmp_path))


@pytest.mark.parametrize(("key", "shown"), [("1", "1"), ("~", "None"), ("true", "1")])
def test_integer_and_null_keys_are_reported_on_their_own_line(
    tiny: Path, key: str, shown: str
) -> None:
    tiny.write_text(TINY + "host:\n  enable_timeout_ms: 100\n\n  " + key + ": 2\n")
    line = len(TINY.splitlines()) + 4
    _refused(_invoke(main, ["validate", str(tiny)]), f"{tiny}:{line}: host.{shown}:")


# -- a small hostile fuzzer over --set ---------------------------------------------------

KEYS = [r["key"] for r in describe(Scenario)] + ["faults", "reference.flexion", "expect", "bus"]
HOSTILE = st.sampled_from(
    [
        ".nan",
        ".inf",
        "-.inf",
        "1e308",
        "-1e308",
        "1e-320",
        "9" * 5000,
        "[" * 200 + "]" * 200,
        "{a: {b: {c: {d: 1}}}}",
        "~",
        "''",
        "[]",
        "{}",
        "!!binary aGk=",
        "2026-01-01",
        "0x7fffffff",
        "[*x]",
        "&a [*a]",
        "{? [1]: 2}",
        "\t",
        "'\\x00'",
        "-0",
        "1_000",
    ]
)


@examples(150)
def test_fuzz_validate_never_raises(tiny: Path, max_examples: int) -> None:
    @settings(max_examples=max_examples, deadline=None)
    @given(key=st.sampled_from(KEYS), value=HOSTILE | st.text(max_size=30))
    def check(key: str, value: str) -> None:
        res = _invoke(main, ["validate", str(tiny), "--set", f"{key}={value}"])
        assert res.exception is None or isinstance(res.exception, SystemExit), (
            key,
            value,
            res.exception,
        )
        assert res.exit_code in (0, 2), res.output
        assert "Traceback" not in res.output

    check()


# -- 9: a write failure of any artifact is recorded; the evidence is incomplete ----------

ENOSPC = OSError(28, "No space left on device")


class FullDiskWriter:
    """A traffic-log writer on a full disk (python-can's, or the log's own candump one):
    every write and the final flush fail."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def on_message_received(self, *args: Any) -> None:
        raise OSError(28, "No space left on device")

    on_wire = on_message_received

    def stop(self) -> None:
        raise OSError(28, "No space left on device")


def _full_disk(monkeypatch: pytest.MonkeyPatch) -> None:
    import can

    from hil_bench.bus import trafficlog

    monkeypatch.setattr(can, "Logger", FullDiskWriter)
    monkeypatch.setattr(trafficlog, "CandumpWriter", FullDiskWriter)


def _tiny_run(tmp_path: Path) -> Any:
    from hil_bench.run.runner import RunOptions, run_scenario

    sc = load_scenario_text(TINY, "tiny.yaml")
    return run_scenario(sc, RunOptions(out_dir=tmp_path / "run", handle_sigint=False))


def _no_stray_files(run_dir: Path) -> None:
    assert sorted(p.name for p in run_dir.iterdir() if p.name.startswith(".")) == []


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_traffic_log_on_a_full_disk_is_recorded_not_a_thread_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, suffix: str
) -> None:
    import can

    from hil_bench.bus.trafficlog import TrafficLog

    crashed: list[Any] = []
    monkeypatch.setattr(threading, "excepthook", crashed.append)
    _full_disk(monkeypatch)
    log = TrafficLog(tmp_path / f"traffic{suffix}", epoch_s=0.0)
    for i in range(3):
        log.add(can.Message(arbitration_id=0x100 + i, data=b"\x01"), is_rx=True, t_s=i * 1e-3)
    log.close()
    assert crashed == []
    assert isinstance(log.error, OSError) and log.error.errno == 28


def test_a_run_whose_traffic_log_fails_is_incomplete_not_passed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json

    from hil_bench.output.report import verdict

    _full_disk(monkeypatch)
    result = _tiny_run(tmp_path)
    on_disk = json.loads((tmp_path / "run" / "report.json").read_text())
    assert on_disk["passed"] is False
    assert any(e.startswith("traffic.log") for e in on_disk["artifact_errors"])
    assert on_disk["evidence_complete"] is False
    assert result.report.passed is False
    assert any(e.startswith("traffic.log") for e in result.report.artifact_errors)
    assert verdict(result.report) == "INCOMPLETE"
    assert result.report.stop.motors_disabled is True
    _no_stray_files(tmp_path / "run")


def test_a_truncated_recording_is_incomplete_not_passed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from hil_bench.output.trace import RerunTrace, rrd_problem

    close = RerunTrace.close

    def close_then_lose_the_tail(self: RerunTrace) -> None:  # the file system lost the end
        close(self)
        if self.path is not None and self.path.exists():
            size = self.path.stat().st_size
            with self.path.open("r+b") as f:
                f.truncate(size // 2)

    ok = _tiny_run(tmp_path / "ok")
    assert ok.passed and rrd_problem(tmp_path / "ok" / "run" / "trace.rrd") is None
    monkeypatch.setattr(RerunTrace, "close", close_then_lose_the_tail)
    bad = _tiny_run(tmp_path / "bad")
    assert bad.report.passed is False
    assert bad.report.recording_error and "trace.rrd" in bad.report.recording_error
    assert any("truncated" in e for e in bad.report.artifact_errors)


def test_a_report_that_cannot_be_written_leaves_no_temp_file_and_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hil_bench.output.report as report_module

    def full_disk(*args: Any, **kwargs: Any) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report_module.json, "dump", full_disk)
    result = _tiny_run(tmp_path)  # does not raise
    assert result.report.passed is False
    assert any(e.startswith("report.json") for e in result.report.artifact_errors)
    assert result.report.stop.motors_disabled is True
    assert not (tmp_path / "run" / "report.json").exists()
    _no_stray_files(tmp_path / "run")


def test_cli_says_on_stderr_what_was_not_written(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hil_bench.output.report as report_module

    def full_disk(*args: Any, **kwargs: Any) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(report_module.json, "dump", full_disk)
    junit = tmp_path / "junit.xml"
    real_write_bytes = Path.write_bytes

    def write_bytes(self: Path, data: bytes) -> int:
        if self == junit:
            raise OSError(28, "No space left on device")
        return real_write_bytes(self, data)

    monkeypatch.setattr(Path, "write_bytes", write_bytes)
    res = _invoke(main, ["run", str(tiny), "--out", str(tmp_path / "runs"), "--junit", str(junit)])
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code == 1
    assert "Traceback" not in res.output
    assert "INCOMPLETE" in res.stdout
    assert "report.json" in res.output and "NOT WRITTEN" in res.stderr
    assert f"--junit {junit}: NOT WRITTEN" in res.stderr


HOSTILE_OPTION = st.sampled_from(
    ["nan", "inf", "-inf", "-1", "0", "1e309", "99999999999999999999", "", " ", "0x10", "1e-320"]
) | st.text(
    # a command line holds neither NUL nor lone surrogates outside \udc80-\udcff
    st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
    max_size=12,
)


@examples(150)
def test_fuzz_emulator_options_never_raise(max_examples: int) -> None:
    @settings(max_examples=max_examples, deadline=None)
    @given(
        option=st.sampled_from(
            [
                "--seed",
                "--period-us",
                "--watchdog-ms",
                "--bitrate",
                "--mode",
                "--plant",
                "--channel",
            ]
        ),
        value=HOSTILE_OPTION,
    )
    def check(option: str, value: str) -> None:
        # with an interface python-can lacks, every invocation ends in exit 2: a bad option
        # or the bus that cannot be opened, never a traceback and never a running emulator
        res = _invoke(emulator_main, [*NO_BUS, option, value])
        assert res.exception is None or isinstance(res.exception, SystemExit), (option, value)
        assert res.exit_code == 2, res.output
        assert "Traceback" not in res.output

    check()


YAMLISH = st.text(alphabet="abc:-[]{}&*!|>'\"#?,.~0123456789e \n\t", max_size=200)


@examples(200)
def test_fuzz_scenario_files_never_raise(tmp_path: Path, max_examples: int) -> None:
    @settings(max_examples=max_examples, deadline=None)
    @given(text=YAMLISH | st.builds(lambda t: TINY + t, YAMLISH))
    def check(text: str) -> None:
        f = tmp_path / "fuzz.yaml"
        f.write_text(text)
        res = _invoke(main, ["validate", str(f)])
        assert res.exception is None or isinstance(res.exception, SystemExit), (text, res.exception)
        assert res.exit_code in (0, 2), res.output
        assert "Traceback" not in res.output

    check()


def test_sweep_resume_from_a_hostile_results_file(tiny: Path, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "results.jsonl").write_text(
        '[1]\n{"index": 0}\n"text"\n' + "[" * 100_000 + "\n" + '{"index": 1, "verdict": 3}\n'
    )
    res = _invoke(
        main,
        [
            "sweep",
            str(tiny),
            "--grid",
            "seed=1,2",
            "--workers",
            "1",
            "--out",
            str(out),
            "--resume",
            "-q",
        ],
    )
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert "Traceback" not in res.output
    assert "2 of 2 runs" in res.output, res.output


@pytest.mark.parametrize("args", [["--bitrate", "0"], ["--period-us", "0"], ["--period-us", "-1"]])
def test_dbc_options_are_ranged_not_a_division_by_zero(args: list[str]) -> None:
    _refused(_invoke(main, ["dbc", *args]), args[0])


def test_list_of_a_folder_without_valid_scenarios_is_exit_2(tiny: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    _refused(_invoke(main, ["list", str(empty)]), "no scenarios in")
    tiny.write_text(TINY.replace("duration_s: 0.02", "duration_s: .nan"))
    _refused(_invoke(main, ["list", str(tiny.parent)]), "INVALID", "duration_s")


def test_sweep_outputs_that_cannot_be_written_say_so(
    tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hil_bench.output.report as report_module

    def full_disk(*args: Any, **kwargs: Any) -> None:
        raise OSError(28, "No space left on device", str(tmp_path / "sweep" / "sweep.json"))

    monkeypatch.setattr(report_module, "write_json", full_disk)
    out = tmp_path / "sweep"
    res = _invoke(
        main, ["sweep", str(tiny), "--grid", "seed=1,2", "--workers", "1", "--out", str(out), "-q"]
    )
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code == 1
    assert "Traceback" not in res.output
    assert "sweep.json: NOT WRITTEN: No space left on device" in res.stderr

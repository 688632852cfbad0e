"""The traffic log: standard formats, decodable with cantools, consistent with the report."""

from __future__ import annotations

import json
from pathlib import Path

import can
import cantools
import pytest
from click.testing import CliRunner

from hil_bench.bus.codec import DBC_PATH, Receiver, contract
from hil_bench.cli import main
from hil_bench.output.report import Report
from hil_bench.run.runner import RunOptions, run_scenario
from hil_bench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "glass_plate_contact.yaml"


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    rep = run_scenario(load_scenario(PAPER), RunOptions(out_dir=out, handle_sigint=False)).report
    return out, rep


def test_candump_log_decodes_with_cantools_and_matches_the_report(paper_run):
    out, rep = paper_run
    db = cantools.database.load_file(str(DBC_PATH))
    host_ids = contract().sent_by("HOST")
    sent = received = 0
    decoded = 0
    for msg in can.LogReader(str(out / "traffic.log")):
        if msg.arbitration_id in host_ids:
            sent += 1
            assert not msg.is_rx
        else:
            received += 1
            assert msg.is_rx
        db.decode_message(msg.arbitration_id, msg.data)
        decoded += 1
    assert sent == rep.frames.sent
    assert received == rep.frames.received
    assert decoded == sent + received


@pytest.mark.slow
def test_cantools_decode_command_reads_the_log(paper_run):
    out, _ = paper_run
    import subprocess
    import sys

    text = (out / "traffic.log").read_text().splitlines()[:400]
    proc = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DBC_PATH)],
        input="\n".join(text) + "\n",
        capture_output=True,
        text=True,
        check=True,
    )
    assert "ACTUATOR_CMD(" in proc.stdout and "ENCODERS(" in proc.stdout
    assert "Torque1:" in proc.stdout


def test_every_logged_frame_passes_the_e2e_check(paper_run):
    out, _ = paper_run
    host, dsp = Receiver("HOST", max_counter_gap=1), Receiver("FINGER_DSP")
    host_ids = contract().sent_by("HOST")
    for msg in can.LogReader(str(out / "traffic.log")):
        rx = (dsp if msg.arbitration_id in host_ids else host).receive(msg)
        assert rx.frame is not None, rx


@pytest.mark.parametrize("fmt", ["asc", "blf"])
def test_other_log_formats(tmp_path, fmt):
    res = CliRunner().invoke(
        main,
        [
            "run",
            str(PAPER),
            "--duration",
            "0.2",
            "--out",
            str(tmp_path),
            "-q",
            "--traffic-log",
            fmt,
        ],
    )
    assert res.exit_code == 0, res.output
    (log,) = tmp_path.glob(f"*/traffic.{fmt}")
    assert sum(1 for _ in can.LogReader(str(log))) > 400


def test_replay_reproduces_the_run_and_its_commands(paper_run, tmp_path):
    out, rep = paper_run
    res = CliRunner().invoke(
        main, ["replay", str(out / "traffic.log"), "--scenario", str(PAPER), "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    (replayed,) = tmp_path.glob("*/report.json")
    rep2 = Report.from_json(json.loads(replayed.read_text()))
    assert rep2.metrics == rep.metrics
    assert rep2.switch.events == rep.switch.events
    assert rep2.replay is not None
    assert rep2.replay.compared == rep2.replay.recorded > 2900
    assert rep2.replay.max_difference_nmm == 0.0
    assert (replayed.parent / "trace.rrd").stat().st_size > 0


def test_replay_with_other_gains_shows_the_command_difference(paper_run, tmp_path):
    out, _ = paper_run
    res = CliRunner().invoke(
        main,
        [
            "replay",
            str(out / "traffic.log"),
            "--scenario",
            str(PAPER),
            "--set",
            "controller.gains.kp_nmm_per_deg=100",
            "--out",
            str(tmp_path),
        ],
    )
    (replayed,) = tmp_path.glob("*/report.json")
    assert json.loads(replayed.read_text())["replay"]["max_difference_nmm"] > 1.0
    assert "max difference" in res.output


def test_replay_of_a_missing_or_bad_log_is_exit_2(tmp_path):
    res = CliRunner().invoke(
        main,
        ["replay", str(tmp_path / "nope.log"), "--scenario", str(PAPER), "--out", str(tmp_path)],
    )
    assert res.exit_code == 2 and "no such file" in res.output
    bad = tmp_path / "bad.log"
    bad.write_text("this is not candump\n")
    res = CliRunner().invoke(
        main, ["replay", str(bad), "--scenario", str(PAPER), "--out", str(tmp_path)]
    )
    assert res.exit_code == 2 and "Traceback" not in res.output


def test_a_bad_log_is_closed_at_once(tmp_path):
    """The reader of a log that fails to parse is closed before the error is raised (it
    used to stay open until garbage collection, a ResourceWarning in a later test)."""
    import psutil

    from hil_bench.bus.replay import ReplayBus, ReplayError

    bad = tmp_path / "bad.log"
    bad.write_text("this is not candump\n")
    with pytest.raises(ReplayError) as excinfo:
        ReplayBus(bad)
    assert "not a readable CAN log" in str(excinfo.value)
    assert str(bad) not in [f.path for f in psutil.Process().open_files()]
